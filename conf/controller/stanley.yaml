# Stanley (core/trackers/stanley.py, docs/controller.md): the front axle's heading and
# cross-track errors; the speed keeps the reference's schedule.
defaults:
  - feedback_linearization
  - _self_
k_steer: 10.0     # [1/s] the angle loop toward Stanley's wheel angle
tracker: stanley
params:
  gain: 2.0             # [1/s] k: the cross-track error's gain
  softening: 0.3        # [m/s] k_soft: gentler at low speed
  k_speed: 3.0          # [1/s] speed loop
  k_along: 1.5          # [1/s] along-track error -> speed (the reference's schedule)
  search_time: 2.0      # [s] the nearest-point search's window
