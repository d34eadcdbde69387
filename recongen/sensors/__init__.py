"""The cameras, the Kinect noise model and the camera placements beside the robot."""
