# No residual network (the nominal tracking law alone). `residual=on` switches it in.
enabled: false
# residual.pt written by `ackermann train-residual` (which also copies it here by default):
# one per plant fidelity and asymmetry, so each plant runs with its own network
path: ${oc.env:ACKERMANN_RESULTS,results}/residual/${hydra:runtime.choices.plant}-${hydra:runtime.choices.asymmetry}.pt
steer_gain: 1.0               # share of the predicted heading residual cancelled by steering
drive_gain: 1.0               # share of the predicted speed residual cancelled by the drive
max_steer_correction: 0.1     # [rad] bound on the wheel-angle correction
max_voltage_correction: 3.0   # [V] bound on the drive-voltage correction
filter_time_constant: 3.0     # [s] low-pass on the prediction: its persistent part is corrected
                              # (also applies to compensation=oracle; docs/residual.md)
