"""Visual odometry: the robot's motion between camera frames, from the ground it drives on."""
