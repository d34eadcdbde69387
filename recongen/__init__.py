"""Data-generation science for recon-grasp: meshes, cameras and noise, views, SDF labels, grasps, stores."""

__version__ = "0.1.0"
