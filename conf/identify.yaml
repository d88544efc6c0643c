# Primary config of `ackermann identify LOG`: the asymmetry parameters of the chosen plant,
# fitted to a robot's log (docs/identify.md). Override any key:
#   ackermann identify robot.csv plant=dynamic identify.fit=[steer_misalignment_deg,steer_dead_time]
defaults:
  - identify_schema
  - robot: derived            # the robot's nominal parameters (Tables 1-3): not fitted
  - plant: kinematic          # kinematic | dynamic: the model fitted
  - asymmetry: symmetric      # the fit's start, and the value of every key not fitted
  - override hydra/job_logging: ackermann  # <run dir>/<command>.log: what the run printed
  - _self_

friction: 0.8   # mu: fitted only where identify.fit names friction

identify:
  log: ???            # the log (the command's LOG argument)
  name: identified    # writes asymmetry/<name>.yaml: simulate hydra.searchpath=[file://RUN_DIR] asymmetry=<name>
  fit: null           # the parameters fitted; null: all of the plant's (docs/identify.md)
  segment: 2.0        # [s] multiple-shooting segment length
  max_dead_time: 0.1  # [s] the longest steering dead time considered
  max_scored: 60000   # samples scored at most (a longer log is scored at a stride)
  starts: 4           # the start grid's best rows (dead time x lags) refined; the best goes on
  reweight: 1         # fits after the first, each channel weighted by its residuals' rms
  max_iterations: 100 # Levenberg-Marquardt steps a fit may try

hydra:
  run:
    dir: ${oc.env:ACKERMANN_RESULTS,results}/identify/${now:%Y-%m-%d_%H-%M-%S-%f}
  sweep:
    dir: ${oc.env:ACKERMANN_RESULTS,results}/sweeps/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    name: identify
    chdir: false
