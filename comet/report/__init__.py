"""Scores, plots and the pictures the paper shows."""
