# Integral action: the tracking law's acceleration demand gets k_i times the integral of the
# position error, integrated in the robot's frame (PID on the linearized double integrator,
# stable for k_i < kp kd = 43.7). k_i tuned with the law's gains on training robots, not the
# evaluation's (benchmarks/tune_defaults.sh; controller=paper_fl needs k_i < 3.46: 0.3).
kind: integral
integral_gain: 3.5      # k_i [1/s^3]
integral_limit: 0.3     # [m s] clamp on each integral (anti-windup)
observer_time_constant: 0.44
