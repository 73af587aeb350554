"""Baselines to compare BCIRL against (single-reward MaxEnt IRL lives in ``bcirl``)."""
