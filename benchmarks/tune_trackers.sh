#!/usr/bin/env bash
# How the path trackers' shipped keys were chosen: for each of pure pursuit, Stanley and LQR
# an `ackermann tune` study (60 trials of Optuna's TPE, seed 0) of its own keys, its angle
# loop and its speed-keeping, over 64 training robots drawn from the asymmetry ranges of
# asymmetry_attribution.py on both maps and both plants, with the typical sensors and the
# Kalman estimator, no compensation: the population and sensors of tune_defaults.sh, which
# chose the flatness law's gains; evaluated at the end on 200 held-out robots (seed 1). About
# 5 minutes a tracker on 2 cores. Each tuned group lands in
# results/tune/trackers/<tracker>/controller/tuned.yaml; the presets conf/controller/<tracker>.yaml
# ship its values rounded (docs/controller.md quotes the held-out numbers).
set -euo pipefail
OUT=${1:-results/tune/trackers}
POPULATION=(
  'obstacles=choice(shapes,dense)' 'plant=choice(kinematic,dynamic)'
  'asymmetry.steer_misalignment_deg=interval(-2,2)'
  'asymmetry.steer_dead_time=interval(0,0.08)'
  'asymmetry.steer_time_constant_right=interval(0.01,0.1)'
  'asymmetry.steer_gain_right=interval(0.7,1.0)'
  'asymmetry.drive_torque_right=interval(0.8,1.2)'
  'asymmetry.rear_stiffness_right=interval(0.6,1.0)'
)
SPEED=(
  --search controller.params.k_speed='tag(log,interval(0.5,10))'
  --search controller.params.k_along='tag(log,interval(0.2,5))'
)
COMMON=("${POPULATION[@]}" sensors=typical estimator=kalman --robots 64 --trials 60 --holdout 200)
ackermann tune controller=pure_pursuit \
  --search controller.params.lookahead_time='tag(log,interval(0.1,1.5))' \
  --search controller.params.lookahead_min='tag(log,interval(0.05,0.5))' \
  --search controller.k_steer='tag(log,interval(3,30))' \
  "${SPEED[@]}" "${COMMON[@]}" "hydra.run.dir=$OUT/pure_pursuit"
ackermann tune controller=stanley \
  --search controller.params.gain='tag(log,interval(0.5,10))' \
  --search controller.params.softening='tag(log,interval(0.05,2))' \
  --search controller.k_steer='tag(log,interval(3,30))' \
  "${SPEED[@]}" "${COMMON[@]}" "hydra.run.dir=$OUT/stanley"
ackermann tune controller=lqr \
  --search controller.params.q_lateral='tag(log,interval(100,100000))' \
  --search controller.params.q_heading='tag(log,interval(0.1,1000))' \
  --search controller.params.r_rate='tag(log,interval(0.01,10))' \
  "${SPEED[@]}" "${COMMON[@]}" "hydra.run.dir=$OUT/lqr"
