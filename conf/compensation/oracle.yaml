# The exact one-step residual (true plant minus nominal model, from the true state): what a
# perfect residual network would predict. Not realizable on a robot; a reference and a check.
kind: oracle
integral_gain: 3.5            # k_i [1/s^3], used by the kinds with integral action
integral_limit: 0.3
observer_time_constant: 0.44
