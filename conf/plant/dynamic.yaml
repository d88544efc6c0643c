# Tire slip: lumped front axle, separate rear wheels (own stiffness, drive share, load with
# lateral load transfer), friction circle |F| <= mu F_z per tire; the slip model at every
# speed, with a floor under the slip angles' speed (docs/model.md).
kind: dynamic
