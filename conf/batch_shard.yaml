# One shard of `ackermann sweep --batch`: an ordinary Hydra job (any launcher runs it) whose
# points, and their groups' resolved configs, are in the sweep directory's batch.json (written
# by the sweep's pre-flight). Not run by hand.
defaults:
  - override hydra/job_logging: ackermann  # <shard dir>/batch.log: what the shard printed
  - _self_

shard: 0

hydra:
  sweep:
    dir: ${oc.env:ACKERMANN_RESULTS,results}/sweeps/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    name: batch
    chdir: false
