# The paper's robot (Tables 1 and 3) with Table 2 re-derived consistently (docs/model.md).
# null = derived from the other values:
#   yaw_inertia         J   = b l m            = 0.0594 kg m^2 (paper 0.0593)
#   equivalent_inertia  Jeq = J + m lr^2        = 0.0872 kg m^2 (paper 0.0739, needs lr = 0.1015 m)
#   drive_gain          N Km / (Ra Rw)          = 4.35 N/V     (paper Cu2 = 819.6)
#   drive_damping       N^2 (Km Kb/Ra + bm)/Rw^2 = 36.4 N s/m   (paper CVx = 1409.1)
wheelbase: 0.254          # l [m], Table 1
track: 0.1651             # b [m], Table 1
cg_height: 0.0762         # H [m], Table 1 (half height, taken as CG height)
wheel_radius: 0.03175     # Rw [m], Table 1
bumper_width: 0.127       # [m], Table 1
mass: 1.4175              # m [kg], Table 1
distance_ratio: 0.5512    # Cl = lr/l, Table 2 -> lr = 0.140 m
yaw_inertia: null
equivalent_inertia: null
armature_resistance: 1.9        # Ra [ohm], Table 3
armature_inductance: 1.064e-4   # La [H], Table 3
torque_constant: 0.068          # Km [N m/A], Table 3
back_emf_constant: 0.068        # Kb [V s/rad], Table 3
motor_damping: 3.397e-5         # bm [N m s/rad], Table 3
motor_inertia: 0.002            # Jm [kg m^2], Table 3 (only with reflect_motor_inertia)
reflect_motor_inertia: false    # true adds Jm N^2/Rw^2 = 29.5 kg to the drive's inertia
gear_teeth_wheel: 81            # Nw, Table 3
gear_teeth_motor: 21            # Nm, Table 3
drive_gain: null
drive_damping: null
steer_gain: 1.0                 # ca, eq. 6
steer_time_constant: 0.01       # tau_a [s], eq. 6
max_steer_deg: 30.0             # assumed
max_steer_rate_command: 5.0     # |u1| [rad/s], assumed
max_drive_voltage: 12.0         # |u2| [V], assumed
rolling_resistance: 0.015       # c_rr, assumed
front_cornering_stiffness: 35.0 # [N/rad] front axle, assumed
rear_cornering_stiffness: 17.5  # [N/rad] each rear wheel (nominal Cs), assumed
