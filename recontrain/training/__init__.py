"""Training: the loop, losses, schedules, checkpoints, DDP and best-epoch selection."""
