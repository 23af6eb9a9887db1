"""Corruptions of image sequences: image-space (imagecorruptions), geometry-aware, compound; generation."""
