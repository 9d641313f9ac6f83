"""The UniZero-style training pipeline (SPEC §7): collector, replay buffer, targets,
learner, evaluator, checkpoints and the training loop."""
