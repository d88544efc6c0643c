# @package _global_
# Equal-magnitude open-loop left and right turns (paper section 2.2's symmetry statement).
scenario:
  kind: turn_test
  drive_voltage: 4.0        # u2 [V] held
  steer_rate_command: 1.0   # |u1| [rad/s] during the steer-in (left +, right -)
  steer_duration: 0.3       # [s], then u1 = 0 holds the steering angle
  fit_start: 5.0            # [s] turn radius fitted to the path after this time
sim:
  duration: 20.0
