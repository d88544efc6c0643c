# Measurement noise of a typical small robot's sensors (one standard deviation a sample,
# white, drawn from the run's seed; where each comes from: core/measurement.py,
# docs/controller.md). The plant runs on the true state; the tracking law, integral action,
# the disturbance observer and the residual network read these measurements.
position_std: 0.01    # [m] lidar scan matching / UWB fused with odometry: 1-3 cm
heading_std: 0.005    # [rad] IMU-fused yaw, about 0.3 deg
speed_std: 0.01       # [m/s] wheel-encoder speed over one 10 ms period, and wheel slip
steer_std: 0.003      # [rad] servo potentiometer through a 10-bit ADC
steer_rate_std: 0.4   # [rad/s] that angle differenced over one period
yaw_rate_std: 0.002   # [rad/s] the slip plant's gyro (MEMS, 0.1 deg/s over 50 Hz), which the
                      # sideslip law reads
