# Integral action: the tracking law's acceleration demand gets k_i times the integral of the
# position error, integrated in the robot's frame (PID on the linearized double integrator,
# stable for k_i < kp kd = 3.46). Gains chosen on random courses, not the evaluation maps
# (benchmarks/tune_compensation.py, docs/residual.md).
kind: integral
integral_gain: 0.3      # k_i [1/s^3]
integral_limit: 0.3     # [m s] clamp on each integral (anti-windup)
observer_time_constant: 3.0
