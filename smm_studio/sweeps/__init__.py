"""Sweeps: many runs from one command on Ray Tune, every trial an ordinary run folder under runs/sweeps/<name>/."""
