# The idealized robot: left and right behave as exact mirror images.
# null = the robot's nominal value (robot.steer_time_constant, robot.steer_gain).
steer_time_constant_left: null
steer_time_constant_right: null
steer_gain_left: null
steer_gain_right: null
steer_dead_time: 0.0
steer_misalignment_deg: 0.0
drive_torque_left: 1.0
drive_torque_right: 1.0
rear_stiffness_left: 1.0
rear_stiffness_right: 1.0
