"""Learning science for recon-grasp: encoders, PointSDF, VoxelCNN, grasp nets, metrics and synthesis.

Models and training arrive with their issue; this package holds no code paths until then.
"""
