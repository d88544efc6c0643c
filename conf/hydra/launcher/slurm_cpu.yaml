# A Slurm array on CPU nodes (submitit's Slurm launcher with the options a cluster user sets):
#   ackermann sweep --batch ... hydra/launcher=slurm_cpu hydra.launcher.partition=cpu \
#       hydra.launcher.account=myproject
# Every key is submitit's (hydra.launcher.*); README: On a Slurm cluster.
defaults:
  - submitit_slurm
  - _self_
partition: null          # the partition (queue); null: the cluster's default
account: null            # the account charged; null: your default
qos: null                # the quality of service; null: the partition's default
cpus_per_task: 8         # the cores of one task (set NUMBA_NUM_THREADS to match if Slurm
                         # does not bind them)
mem_gb: 8                # the memory of one task [GB]: 1024-robot shards of the slip plant
                         # use about 1 GB
timeout_min: 60          # the wall time of one task [min]
array_parallelism: 50    # tasks running at once
setup: []                # shell lines each task runs first, e.g. ["source ~/venvs/ackermann/bin/activate"]
