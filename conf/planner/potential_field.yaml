# Reference trajectory (core/planner.py): navigation potential + Dubins turn-around, smoothed
# and timed within the robot's limits. Lengths in m, speeds in m/s, accelerations in m/s^2.
clearance: 0.35                 # least distance from the path to any obstacle; (0, 10]
influence: 0.6                  # repulsion acts within this distance beyond the clearance;
                                # (0, 10]
repulsion: 0.25                 # weight of the repulsive cost
grid: 0.05                      # cell size of the potential; [0.001, clearance / 2]
turn_radius: 1.0                # Dubins turn-around at the goal; [0.01, 100]
smoothing: 0.25                 # initial Gaussian smoothing width; (0, 10]
max_curvature: 1.6              # [1/m], steering ~22 deg of the 30 deg limit
max_speed: 1.0                  # peak reference speed (paper Fig. 10c: ~1 m/s)
max_lateral_acceleration: 0.5   # [0.001, 100] (so is max_acceleration)
max_acceleration: 0.4
start_speed: 0.5                # reference speed at t = 0 (Table 4: V_x0)
friction_share: 0.5     # traction-aware: share of mu g the reference may use (laterally, and
                        # tangentially on the driven axle)
max_jerk: 5.0                   # [m/s^3] bound on the rate of the reference's acceleration
                                # (null: none, the acceleration steps)
