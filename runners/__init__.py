"""Producers: corruption generation, tracker adapters, run execution and the run archive."""
