"""Consumers, by kind: ``core`` (evo evaluation, provenance), ``archive`` (the paper reproduction), ``live`` (the live study), ``site``."""
