# Pure pursuit (core/trackers/pure_pursuit.py, docs/controller.md): the rear axle on the arc
# through a look-ahead point of the path; the speed keeps the reference's schedule. Tuned:
# benchmarks/tune_trackers.sh (docs/controller.md).
defaults:
  - feedback_linearization
  - _self_
k_steer: 10.2     # [1/s] the angle loop toward the pursuit's wheel angle
tracker: pure_pursuit
params:
  lookahead_time: 0.41  # [s] look-ahead distance per unit speed
  lookahead_min: 0.2    # [m] the look-ahead distance at standstill
  k_speed: 9.9          # [1/s] speed loop
  k_along: 2.4          # [1/s] along-track error -> speed (the reference's schedule)
  search_time: 2.0      # [s] the nearest-point search's window
