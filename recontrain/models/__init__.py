"""The networks (PointConv, PointSDF, VoxelCNN, grasp nets) and the grasp prior."""
