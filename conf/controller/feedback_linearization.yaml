# Tracking law (core/controller.py, docs/controller.md): flatness feedforward + feedback
# linearization at the CG, designed on the nominal symmetric model.
kp: 7.8           # [1/s^2] position gain (omega_n = 2.8 rad/s); kp, kd, k_steer tuned:
                  # benchmarks/tune_defaults.sh (docs/controller.md)
kd: 5.6           # [1/s] velocity gain (zeta = 1.0)
k_steer: 4.9      # [1/s] steering-angle loop around the intended angle
min_speed: 0.1    # [m/s] floor under V where the law divides by it
steer_use: 0.9    # share of the steering limit the law may ask for
max_acceleration: 1.5   # [m/s^2] bound on the demanded acceleration |p''_des|
creep_distance: 0.3     # [m] farther than this from the reference point, keep rolling
traction_aware: true    # the law and the reference's speed profile respect mu (false: the
                        # ablation; docs/controller.md)
friction_share: 0.8     # share of the adhesion mu g the law may ask of the tires
law: sideslip           # sideslip: the CG's sideslip dynamics (beta', docs/controller.md);
                        # paper: the paper's quasi-static inversion (controller=paper_fl)
model: nominal          # the model the law inverts: nominal (the symmetric robot, the paper's
                        # design) or known (the robot's configured or identified asymmetry:
                        # misalignment, steering branches, drive split; docs/controller.md)
tracker: flatness        # the tracker slot (core/trackers): flatness | pure_pursuit | stanley | lqr
params: {}              # the tracker's own keys (none for flatness)
