"""Heuristic-planner grasps of the Allegro hand in pybullet: settings, planner, simulator."""
