# LQR (core/trackers/lqr.py, docs/controller.md) on the linearised path-error model with the
# servo, its gains from the discrete Riccati equation at each of 12 speeds up to max_speed.
# Tuned: benchmarks/tune_trackers.sh (docs/controller.md).
defaults:
  - feedback_linearization
  - _self_
k_steer: 10.0     # [1/s] bounds the approach to the steering limit
tracker: lqr
params:
  q_lateral: 23000.0     # [1/m^2] the lateral offset's weight
  q_heading: 15.0       # [1/rad^2] the heading error's weight
  q_steer: 0.0          # [1/rad^2] the wheels' angle beyond the curvature's feedforward
  q_rate: 0.0           # [s^2/rad^2] the servo's rate
  r_rate: 5.7           # [s^2/rad^2] the steering-rate command's weight
  max_speed: 2.0        # [m/s] the fastest speed designed for
  k_speed: 4.3          # [1/s] speed loop
  k_along: 3.8          # [1/s] along-track error -> speed (the reference's schedule)
  search_time: 2.0      # [s] the nearest-point search's window
