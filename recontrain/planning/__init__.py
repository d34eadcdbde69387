"""Grasp synthesis with the learned SDF: kinematics, the optimiser, planners, trials."""
