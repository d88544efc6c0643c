# @package _global_
# Sine with dwell (after FMVSS 126 / UN R140): open loop at a held drive voltage; a 0.7-Hz
# steering sine held for 500 ms at its second peak; left-first and mirrored right-first. Yaw
# rate ratios after the completion of steer, lateral displacement, per side and their index.
scenario:
  kind: sine_with_dwell
  drive_voltage: 6.0        # u2 [V] held (~0.7 m/s on the derived robot)
  settle_time: 2.0          # [s] straight ahead before the beginning of steer (BOS)
  amplitude_deg: 15.0       # [deg] nominal steering amplitude A
  frequency: 0.7            # [Hz] of the sine
  dwell: 0.5                # [s] held at -A
  ratio_time_early: 1.0     # [s] after the completion of steer (COS): first yaw-rate ratio
  ratio_time_late: 1.75     # [s] after COS: second yaw-rate ratio
  displacement_time: 1.07   # [s] after BOS: lateral displacement
sim:
  duration: 7.0
