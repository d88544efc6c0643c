#!/usr/bin/env bash
# hydra/launcher=ray_cluster on a one-node Ray cluster, with one job's worker killed.
# Needs an environment with the ray extra (pip install -e '.[ray]', its own: README, Ray):
#   RAY_ENV=/path/to/venv bash benchmarks/ray_cluster_trial.sh
# Starts `ray start --head` (an auth token generated if Ray asks for one), runs a 3-job
# sweep on it, kills job 0's worker with kill -9 once it holds its lock, and prints the exit
# code and summary; then `ray stop`.
set -u
env_dir=${RAY_ENV:?set RAY_ENV to a virtual environment with the ray extra}
work=$(mktemp -d)
export ACKERMANN_RESULTS=$work/results
"$env_dir/bin/ray" start --head --num-cpus 2 --include-dashboard false >"$work/ray.log" 2>&1 ||
  { "$env_dir/bin/ray" get-auth-token --generate >/dev/null 2>&1 &&
    "$env_dir/bin/ray" start --head --num-cpus 2 --include-dashboard false >"$work/ray.log" 2>&1; } ||
  { echo "ray start failed: $work/ray.log"; exit 1; }
trap '"$env_dir/bin/ray" stop >/dev/null 2>&1' EXIT
sweep=$work/sweep
"$env_dir/bin/ackermann" sweep friction=0.2,0.4,0.6 scenario=turn_test sim.duration=600 \
  output.figures=false "hydra.sweep.dir=$sweep" hydra/launcher=ray_cluster >"$work/sweep.log" 2>&1 &
pid_sweep=$!
for _ in $(seq 1 2400); do  # up to 2 minutes for job 0 to start (a cold cache compiles)
  grep -qs '^pid ' "$sweep/0/.lock" && break
  sleep 0.05
done
worker=$(awk '{print $2}' "$sweep/0/.lock")
kill -9 "$worker" && echo "killed job 0's worker (pid $worker)"
wait "$pid_sweep"
echo "sweep exit code: $?"
grep -v 'HYDRA\]' "$work/sweep.log" | tail -3
cut -d, -f1,2,3 "$sweep/summary.csv"
