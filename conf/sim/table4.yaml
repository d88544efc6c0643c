# Simulation settings and initial conditions, paper Table 4.
dt: 0.01          # T [s]
duration: 20.0    # [s]
substeps: null    # RK4 sub-steps per T; null = chosen from the model's stiffness
# the initial pose: null = the course's start and heading (the map's start, start_heading;
# the origin for the turn test). Table 4 gives 0, 0, 0: where the shipped maps start
x0: null          # [m]
y0: null          # [m]
psi0: null        # [rad]
v_x0: 0.5         # [m/s]
delta0: 0.0       # [rad]
