# No classical compensation: the tracking law alone.
kind: none
integral_gain: 3.5            # k_i [1/s^3], used by the kinds with integral action
integral_limit: 0.3
observer_time_constant: 0.44
