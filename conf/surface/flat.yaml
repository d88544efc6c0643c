# A flat floor: friction mu is the only property of the ground (adhesion limit).
lateral_per_friction: 0.0
yaw_per_friction: 0.0
correlation_length: 0.1
