#!/usr/bin/env bash
# How the shipped tracking-law gains and the observer's time constant were chosen: an
# `ackermann tune` study (100 trials of Optuna's TPE, seed 0) over 64 training robots drawn
# from the asymmetry ranges of asymmetry_attribution.py, on both maps and both plants, with the
# typical sensors, the Kalman estimator and the disturbance observer; evaluated at the end on
# 200 held-out robots (seed 1). About 7 minutes on 2 cores. The tuned groups land in
# results/tune/defaults/{controller,compensation}/tuned.yaml; the shipped values are these,
# rounded (docs/controller.md): trial 86, kp 7.806, kd 5.608, k_steer 4.867, tau 0.437; held
# out at 2.90 mm against 6.10 mm with the untuned gains (kp 1.44, kd 2.4, k_steer 10, tau 3 s).
# kp's best lies near its bound: with the ranges widened to kp in [0.5, 30], kd in [1, 20],
# k_steer in [2, 30] the same study's best (trial 89: kp 10.35, kd 6.94, k_steer 3.98,
# tau 1.37) holds out at 2.86 mm, 1.3% better, and the optimum is flat from kp 6 to 20
# (docs/img/tune.png). The shipped gains are the lower-bandwidth pair: the same error at
# less bandwidth (ω_n 2.8 against 3.2 rad/s). The study behind the shipped values ran as
# --trials 50 and then `ackermann tune --resume RUN_DIR --trials 100`; a study run straight to
# 100 trials may pick another point of the same flat optimum.
set -euo pipefail
POPULATION=(
  'obstacles=choice(shapes,dense)' 'plant=choice(kinematic,dynamic)'
  'asymmetry.steer_misalignment_deg=interval(-2,2)'
  'asymmetry.steer_dead_time=interval(0,0.08)'
  'asymmetry.steer_time_constant_right=interval(0.01,0.1)'
  'asymmetry.steer_gain_right=interval(0.7,1.0)'
  'asymmetry.drive_torque_right=interval(0.8,1.2)'
  'asymmetry.rear_stiffness_right=interval(0.6,1.0)'
)
ackermann tune \
  --search controller.kp='tag(log,interval(0.5,8))' \
  --search controller.kd='tag(log,interval(1,10))' \
  --search controller.k_steer='tag(log,interval(3,30))' \
  --search compensation.observer_time_constant='tag(log,interval(0.1,5))' \
  "${POPULATION[@]}" sensors=typical estimator=kalman compensation=observer \
  --robots 64 --trials 100 --holdout 200 "hydra.run.dir=${1:-results/tune/defaults}"

# Integral action's k_i for those gains (compensation=integral, the same robots; 20 trials):
# best 3.50 (trial 12), held out at 3.45 mm against 5.09 mm with the 0.3 chosen for the
# paper-era gains; shipped as 3.5 in every compensation preset.
ackermann tune \
  --search compensation.integral_gain='tag(log,interval(0.1,10))' \
  "${POPULATION[@]}" sensors=typical estimator=kalman compensation=integral \
  --robots 64 --trials 20 --holdout 200 "hydra.run.dir=${2:-results/tune/integral}"
