# Paper eq. 1 with slip angle beta = atan(Cl tan delta); no lateral tire slip. Longitudinal
# Euler-Lagrange dynamics M(delta) V_x' + C(delta, delta') V_x = F; rear drive forces capped
# by adhesion mu F_z.
kind: kinematic
