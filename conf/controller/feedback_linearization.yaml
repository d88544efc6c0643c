# Tracking law (core/controller.py, docs/controller.md): flatness feedforward + feedback
# linearization at the CG, designed on the nominal symmetric model.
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
law: sideslip           # sideslip: the CG's sideslip dynamics (beta', docs/controller.md);
                        # paper: the paper's quasi-static inversion (controller=paper_fl)
