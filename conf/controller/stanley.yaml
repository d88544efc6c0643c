# Stanley (core/trackers/stanley.py, docs/controller.md): the front axle's heading and
# cross-track errors; the speed keeps the reference's schedule. Tuned:
# benchmarks/tune_trackers.sh (docs/controller.md).
defaults:
  - feedback_linearization
  - _self_
k_steer: 8.7      # [1/s] the angle loop toward Stanley's wheel angle
tracker: stanley
params:
  gain: 3.4             # [1/s] k: the cross-track error's gain
  softening: 0.4        # [m/s] k_soft: gentler at low speed
  k_speed: 5.6          # [1/s] speed loop
  k_along: 4.7          # [1/s] along-track error -> speed (the reference's schedule)
  search_time: 2.0      # [s] the nearest-point search's window
