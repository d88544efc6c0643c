# @package _global_
# Double lane change (ISO 3888-1, lengths scaled to the robot): the tracker (controller group)
# drives the cone track at the entry speed, to the left first and mirrored to the right.
# Cones hit, pass/fail, largest error, lateral acceleration and yaw rate per side.
scenario:
  kind: double_lane_change
  entry_speed: 1.0      # [m/s] reference speed, and the robot's at the start
  scale: 0.1            # the standard's lengths times this (0.1: a 12.5-m track)
  approach: 2.0         # [m] straight ahead before the first cones
  cone_spacing: 2.5     # [m] between cones along a gated section (before scale)
  cone_radius: 0.005    # [m] each cone's footprint circle
sim:
  duration: 16.0
