"""Datasets of environment frames (random-policy collections for encoder pretraining)."""
