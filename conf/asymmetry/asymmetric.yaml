# A real robot's imperfections (paper section 2.3.2; magnitudes from docs/model.md's feasibility
# study, chosen so the effect is visible without saturating the steering).
# Left branch = u1 > 0 (steering toward delta > 0, a left turn).
steer_time_constant_left: 0.01   # [s] tau_1 (eq. 7), nominal
steer_time_constant_right: 0.05  # [s] tau_2: slower servo when steering right
steer_gain_left: 1.0             # ca_1
steer_gain_right: 0.85           # ca_2: weaker steering to the right
steer_dead_time: 0.05            # [s] servo dead time (5 samples)
steer_misalignment_deg: 1.5      # [deg] wheel angle offset (pulls left)
drive_torque_left: 1.0           # left rear wheel share of nominal torque
drive_torque_right: 0.9          # right rear wheel gets 10% less
rear_stiffness_left: 1.0         # Cs_left / nominal
rear_stiffness_right: 0.8        # Cs_right / nominal
