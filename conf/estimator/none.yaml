# No state estimator: the controller reads the measurement as it comes (the default).
# The process-noise keys are those of kalman (used only there).
kind: none
position_process_std: 0.2      # [m/s]
heading_process_std: 0.5       # [rad/s]
speed_process_std: 0.1         # [m/s^2]
steer_process_std: 0.3         # [rad/s]
steer_rate_process_std: 100.0  # [rad/s^2]
