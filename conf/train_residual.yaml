# Primary config of `ackermann train-residual`: the residual network of the paper's section
# 2.3.2, trained on the plant chosen here under the nominal tracking law. Override any key:
#   ackermann train-residual features=paper train.lr=0.003 network.hidden=[32,16]
defaults:
  - train_residual_schema
  - robot: derived
  - plant: kinematic            # kinematic | dynamic
  - asymmetry: asymmetric       # the plant the network learns (train one per plant)
  - sim: table4                 # T = 0.01 s: the residual is per control period
  - surface: flat
  - planner: potential_field    # times the random courses of the training data
  - controller: feedback_linearization   # the nominal law that drives the data runs
  - sensors: ideal           # ideal | typical (measurement noise the controller sees)
  - override hydra/job_logging: ackermann  # <run dir>/<command>.log: what the run printed
  - _self_

# paper: the paper's 13 (x_ref, y_ref, dx_ref, dy_ref, ddx_ref, ddy_ref, e_x, e_y, de_x, de_y,
# psi, v_x, delta); extended: those + u1, u2, omega_delta and the steering commands of the
# last 6 periods (the servo's dead time) and u2 of the last; or a list of names (docs/residual.md)
features: extended

data:
  trajectories: 40        # random courses (split 70/30 by course, not by sample)
  samples: 10000          # about this many samples in all (strided in time)
  frictions: [0.4, 0.6, 0.8, 0.9]   # mu drawn per course (Table 5)
  max_obstacles: 3        # circles and rectangles near each course's straight line
  min_distance: 4.0       # [m] start to goal
  max_distance: 9.0       # [m]
  min_speed: 0.6          # [m/s] the course's peak reference speed, drawn in this range
  max_speed: 1.0          # [m/s]
  initial_offset: 0.15    # [m] random offset of the robot's start from the path
  initial_heading_offset: 0.2   # [rad]
  seed: 0
  # a population: each course's robot draws these asymmetry keys uniformly from [low, high]
  # (steer_dead_time at any value; the others from the asymmetry group). null: one robot.
  # e.g. data.asymmetry_ranges='{steer_misalignment_deg: [-2, 2], steer_dead_time: [0, 0.08]}'
  asymmetry_ranges: null
  # the target: 1 = the one-step residual (paper eq. 12); H > 1 = the mean per-period residual
  # of the next H periods, which holds 1/H of one measurement's noise (sensors=typical)
  target_horizon: 1
  path: null              # a dataset.npz to train on instead of simulating
  cache: true             # reuse a simulated dataset with the same settings (results/residual/datasets)

network:
  hidden: [16, 8]         # paper: 13 -> 16 -> 8 -> 4
  activation: tanh        # tanh | relu

train:
  epochs: 100
  batch_size: 32
  lr: 0.001               # Adam (the paper gives no learning rate)
  weight_decay: 0.0
  test_fraction: 0.3      # trajectories held out for the test metrics and Fig. 8
  validation_fraction: 0.15   # of the training trajectories: validation loss (grid search)
  seed: 0

# a copy of residual.pt where `simulate residual=on` finds it for this plant and asymmetry
output: ${oc.env:ACKERMANN_RESULTS,results}/residual/${hydra:runtime.choices.plant}-${hydra:runtime.choices.asymmetry}.pt

hydra:
  run:
    dir: ${oc.env:ACKERMANN_RESULTS,results}/train-residual/${now:%Y-%m-%d_%H-%M-%S-%f}
  sweep:
    dir: ${oc.env:ACKERMANN_RESULTS,results}/sweeps/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    name: train-residual
    chdir: false
