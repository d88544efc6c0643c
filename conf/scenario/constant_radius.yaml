# @package _global_
# Constant radius (after ISO 4138): the tracker (controller group) holds the CG on a circle,
# counter-clockwise and mirrored clockwise, while the speed ramps; the understeer gradient
# and the steering offset from the steering angle against the lateral acceleration.
scenario:
  kind: constant_radius
  radius: 1.0                     # [m] of the CG's circle
  start_speed: 0.3                # [m/s] at t = 0 (the robot starts at it)
  end_speed: 1.1                  # [m/s] at the run's end, ramped linearly
  settle_time: 5.0                # [s] the start's transient, left out of the fit
  fit_lateral_acceleration: 1.0   # [m/s^2] the fit's upper end (the tires' linear range)
sim:
  duration: 40.0
