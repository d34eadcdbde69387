"""Orchestration for recon-grasp: typed pipeline config, run directories, shards, locks, executors, stages."""
