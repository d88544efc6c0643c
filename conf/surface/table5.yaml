# Uneven ground tied to Table 5 (mu 0.1 "very smooth" ... 0.9 "extremely uneven"): random
# lateral-force and yaw-moment disturbances of rms 0.45 mu [m/s^2] and 2.0 mu [rad/s^2] from
# 10 cm bumps, drawn from `seed`; acts on plant=dynamic (tires that can slide).
lateral_per_friction: 0.45   # [m/s^2 per unit mu]
yaw_per_friction: 2.0        # [rad/s^2 per unit mu]
correlation_length: 0.1      # [m]
