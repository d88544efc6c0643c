# @package _global_
# The excitation for `ackermann identify` (docs/identify.md): a steering-angle sequence of
# steps left and right and a chirp at each drive voltage, u1 from a proportional loop on the
# measured angle; repeated to fill sim.duration. Record it with sensors=typical (or play it
# on the real robot) and identify from its timeseries.csv.
scenario:
  kind: identification
  drive_voltages: [3.0, 6.0, 9.0]  # u2 [V] of the parts (~0.35, 0.71, 1.07 m/s on the derived robot)
  settle_time: 1.0          # [s] straight at the start of each part
  step_angles_deg: [5.0, 12.0]   # [deg] steps to the left and back, to the right and back
  steer_rate: 4.0           # [rad/s] the steps' ramp rate (<= robot.max_steer_rate_command)
  hold_time: 0.8            # [s] each step's hold
  chirp_amplitude_deg: 8.0  # [deg]
  chirp_start_hz: 0.2       # [Hz]
  chirp_end_hz: 2.0         # [Hz]
  chirp_time: 6.0           # [s]
  angle_gain: 5.0           # [1/s] u1 = reference rate + angle_gain (reference - measured angle)
  drive_dither_volts: 0.3   # [V] u2 alternates this above and below the part's voltage (the drive's strength)
  drive_dither_hold: 0.1    # [s] each level of the dither
sim:
  duration: 60.0
