"""Controllers of the paper."""
