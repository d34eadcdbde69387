"""Learning science for recon-grasp: PointConv, PointSDF, VoxelCNN, grasp nets, the grasp prior, datasets over
shards and training; metrics and grasp synthesis arrive with their issues."""
