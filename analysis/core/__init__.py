"""What every page shares: the evaluation convention, evo evaluation, statistics, figure provenance, parameter check."""
