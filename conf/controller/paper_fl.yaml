# The tracking law as reconstructed from the paper (section 2.6), for the reproduction:
# flatness feedforward + feedback linearization at the CG, the sideslip inverted
# quasi-statically (beta' neglected) and a steering-angle loop (docs/controller.md).
kp: 1.44          # [1/s^2] position gain (omega_n = 1.2 rad/s)
kd: 2.4           # [1/s] velocity gain (zeta = 1)
k_steer: 10.0     # [1/s] steering-angle loop
min_speed: 0.1    # [m/s] floor under V where the law divides by it
steer_use: 0.9    # share of the steering limit the law may ask for
max_acceleration: 1.5   # [m/s^2] bound on the demanded acceleration |p''_des|
creep_distance: 0.3     # [m] farther than this from the reference point, keep rolling
traction_aware: true    # the law and the reference's speed profile respect mu (false: the
                        # ablation; docs/controller.md)
friction_share: 0.8     # share of the adhesion mu g the law may ask of the tires
law: paper              # the paper's quasi-static sideslip inversion (docs/controller.md)
model: nominal          # the model the law inverts: nominal (the symmetric robot, the paper's
                        # design) or known (the robot's configured or identified asymmetry:
                        # misalignment, steering branches, drive split; docs/controller.md)
tracker: flatness        # the tracker slot (core/trackers): flatness | pure_pursuit | stanley | lqr
params: {}              # the tracker's own keys (none for flatness)
