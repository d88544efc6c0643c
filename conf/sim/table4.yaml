# Simulation settings and initial conditions, paper Table 4.
dt: 0.01          # T [s]
duration: 20.0    # [s]
substeps: null    # RK4 sub-steps per T; null = chosen from the model's stiffness
x0: 0.0           # [m]
y0: 0.0           # [m]
psi0: 0.0         # [rad]
v_x0: 0.5         # [m/s]
delta0: 0.0       # [rad]
