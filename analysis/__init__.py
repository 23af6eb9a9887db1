"""Consumers: loading runs, evaluation with evo, statistics, figures and provenance."""
