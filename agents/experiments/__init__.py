"""Experiments end to end: train and evaluate, the results matrix, sweeps on Ray Tune and the
learned circuit strategies."""
