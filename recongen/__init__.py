"""Data-generation science for recon-grasp, one sub-package per concept: meshes (sources, repair, the
catalog), sensors (cameras, Kinect noise, placements), views (depth, clouds, SDF labels), grasps (the
heuristic planner and the pybullet simulator) and store (shards, records, MCAP logs); beside them the robot
models, the URDF reader and the reconstruction volume."""

from recongen.blas_kernels import pin_blas_kernels

pin_blas_kernels()  # before any module of the package loads numpy

__version__ = "0.1.0"
