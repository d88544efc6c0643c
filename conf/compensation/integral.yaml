# Integral action: the tracking law's acceleration demand gets k_i times the integral of the
# position error, integrated in the robot's frame (PID on the linearized double integrator,
# stable for k_i < kp kd = 3.46). Gains picked on the shapes map (docs/residual.md).
kind: integral
integral_gain: 0.6      # k_i [1/s^3]
integral_limit: 0.3     # [m s] clamp on each integral (anti-windup)
observer_time_constant: 1.0
