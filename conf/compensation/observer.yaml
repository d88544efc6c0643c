# Disturbance observer: the residual measured over the last period (state now minus the
# nominal model's prediction from the state before), low-pass filtered, cancelled through the
# same map as the residual network's prediction. Causal, nothing to train.
kind: observer
integral_gain: 3.5            # k_i [1/s^3], used by the kinds with integral action
integral_limit: 0.3
observer_time_constant: 0.44  # [s] low-pass, tuned with the tracking law's gains
                              # (benchmarks/tune_defaults.sh)
