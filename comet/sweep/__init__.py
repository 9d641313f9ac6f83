"""Sweeps: a grid of tasks x algorithms x seeds as ordinary run directories, resumed
run by run across invocations (``comet sweep``)."""
