# Primary config of `ackermann simulate`. Override any key on the command line:
#   ackermann simulate obstacles=dense plant=dynamic asymmetry=asymmetric friction=0.2
defaults:
  - simulate_schema          # types and ranges (ackermann/conf/schema.py)
  - robot: derived           # Tables 1-3, Table 2 re-derived consistently (docs/model.md)
  - plant: kinematic         # kinematic | dynamic
  - asymmetry: symmetric     # symmetric | asymmetric
  - sim: table4              # T = 0.01 s and the initial state of Table 4
  - surface: flat            # flat | table5 (unevenness growing with mu, Fig. 12)
  - obstacles: shapes        # shapes (Fig. 10) | dense (Fig. 11) | none; or your own map file
  - planner: potential_field # reference trajectory
  - controller: feedback_linearization
  - sensors: ideal           # ideal | typical (measurement noise the controller sees)
  - scenario: closed_loop    # closed_loop (out to the goal and home) | turn_test
  - residual: "off"          # off | on (the trained residual network corrects the commands)
  - compensation: none       # none | integral | observer | observer_integral | oracle
  - predictor: none          # none | known | identified (the law steers the state at arrival)
  - estimator: none          # none | kalman (what the controller makes of the measurement)
  - override hydra/job_logging: ackermann  # <run dir>/<command>.log: what the run printed
  - _self_

friction: 0.8   # mu, tire-ground adhesion limit (Table 5: 0.1 very smooth ... 0.9 extremely uneven)
seed: 0         # recorded with every run; used by the stochastic parts (surface, sweeps)
output:         # the optional files of a run (metrics.csv, run.json and the config always)
  figures: true     # the Fig. 10/11 panels or the turn test's figure (PNG and SVG)
  timeseries: true  # timeseries.csv, one row per step (animate needs it)

hydra:
  run:
    dir: ${oc.env:ACKERMANN_RESULTS,results}/simulate/${now:%Y-%m-%d_%H-%M-%S-%f}
  sweep:
    dir: ${oc.env:ACKERMANN_RESULTS,results}/sweeps/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    name: simulate
    chdir: false
