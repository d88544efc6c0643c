# Tire slip: lumped front axle, separate rear wheels (own stiffness, drive share, load with
# lateral load transfer), friction circle |F| <= mu F_z per tire; blends to the kinematic
# model below 0.25 m/s where the slip model is stiff.
kind: dynamic
