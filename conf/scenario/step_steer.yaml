# @package _global_
# Step steer (after ISO 7401): open loop at a held drive voltage, straight ahead, then a
# steering step; left and mirrored right. Yaw-rate response time, rise time, overshoot,
# settling and steady values per side, with each metric's left/right asymmetry index.
scenario:
  kind: step_steer
  drive_voltage: 4.0        # u2 [V] held (~0.48 m/s on the derived robot)
  settle_time: 2.0          # [s] straight ahead before the step
  steer_angle_deg: 10.0     # [deg] the nominal steering step
  steer_rate_command: 4.0   # |u1| [rad/s] of the step's ramp (<= robot.max_steer_rate_command)
  steady_window: 1.0        # [s] at the end: the steady yaw rate's mean
sim:
  duration: 6.0
