"""Learning science for recon-grasp, one sub-package per concept: models (PointConv, PointSDF, VoxelCNN, the
grasp nets and the grasp prior), data (datasets over a run's shards, the encoder's geometry cache), training
(the loop, losses, schedules, checkpoints, DDP, best-epoch selection), evaluation (MISE, the Occupancy
Networks metrics, the grasp classifiers' scores, the report) and planning (kinematics, grasp synthesis, the
planners and their trials)."""

import recongen  # noqa: F401  (pins OpenBLAS's kernels before numpy loads)
