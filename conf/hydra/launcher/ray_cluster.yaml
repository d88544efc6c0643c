# Jobs on a Ray cluster that is already running (Ray's Hydra launcher, the `ray` extra in its
# own environment):
#   ray start --head                          # on the head node (then `ray start
#                                             #   --address=HEAD:6379` on each other node)
#   ackermann sweep ... hydra/launcher=ray_cluster
#   ackermann sweep ... hydra/launcher=ray_cluster hydra.launcher.ray.init.address=HEAD:6379
# Every key is the launcher's (hydra.launcher.ray.*); README: Ray.
defaults:
  - ray
  - _self_
ray:
  init:
    address: auto             # the cluster this machine belongs to ("auto"), or HEAD:6379
    object_store_memory: null # a cluster's object store is its own: the launcher's default
                              # (75 MB, for the local instance it starts) must not be sent
  remote:
    num_cpus: 1               # cores a job asks of the cluster; a batch shard's threads use
                              # NUMBA_NUM_THREADS of them (set both alike)
