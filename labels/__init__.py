"""Heuristic pseudo-labelers for the LMTraj auxiliary questions (vectorised, per-profile thresholds)."""
