"""Baseline and learned agents for needle_gym."""
