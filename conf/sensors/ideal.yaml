# The controller measures the true state (the paper's assumption, and the default).
# Noise on each measured channel: zero-mean Gaussian, independent between channels and
# samples, drawn from the run's seed (core/measurement.py, docs/controller.md).
position_std: 0.0     # [m] on x and y
heading_std: 0.0      # [rad] on psi
speed_std: 0.0        # [m/s] on v_x
steer_std: 0.0        # [rad] on the wheel angle delta
steer_rate_std: 0.0   # [rad/s] on the servo rate omega_delta
yaw_rate_std: 0.0    # [rad/s] on the slip plant's yaw rate (the gyro)
