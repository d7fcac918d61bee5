"""The analytical reduced model of the robot (paper §3-4): parameters, kinematics, dynamics."""
