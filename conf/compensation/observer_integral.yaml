# Disturbance observer and integral action together.
kind: observer_integral
integral_gain: 3.5
integral_limit: 0.3
observer_time_constant: 0.44
