"""Report site: the plan, Quarto detection and staging, and the offline nbconvert renderer."""
