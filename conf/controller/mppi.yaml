# MPPI (core/trackers/mppi.py, docs/controller.md): sampling model-predictive steering over
# the nominal kinematic model (with the servo's lag); the speed keeps the reference's schedule.
defaults:
  - feedback_linearization
  - _self_
k_steer: 10.0     # [1/s] (MPPI sends its rate command; the angle loop's gain is not used)
tracker: mppi
params:
  horizon: 40           # [periods] the rollouts' length
  samples: 64           # rollouts per control step
  temperature: 1.0      # lambda: lower keeps only the best rollouts
  noise: 1.0            # [rad/s] the steering-rate samples' standard deviation
  q_lateral: 10000.0    # [1/m^2] the lateral distance's weight per period
  q_heading: 10.0       # [1/rad^2] the heading error's weight per period
  r_rate: 0.01          # [s^2/rad^2] the command's weight per period
  seed: 0               # the samples' stream
  k_speed: 3.0          # [1/s] speed loop
  k_along: 1.5          # [1/s] along-track error -> speed (the reference's schedule)
  search_time: 2.0      # [s] the nearest-point search's window
