# @package _global_
# The paper's main experiment (sections 3.1-3.2): out to the goal around the obstacles of the
# chosen map (obstacles=shapes|dense|none) and home again, tracking the planned reference.
scenario:
  kind: closed_loop
  steady_start: 5.0      # [s] rms_error_steady counts from here to arrival home
  goal_tolerance: 0.3    # [m] goal_reached: the CG came this close to the goal
  home_tolerance: 0.3    # [m] returned_home: the CG ends this close to the start
  initial_offset: 0.0    # [m] random start offset (from `seed`) within a disk this wide
  initial_heading_offset: 0.0  # [rad] random heading offset within +-this
  stop_at_collision: true  # the run ends at first contact (false: drives through, counting)
sim:
  duration: 100.0        # [s] the course takes ~50 s; the robot then rests at home
