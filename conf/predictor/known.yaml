# Dead-time predictor over a known dead time: the tracking law's steering command comes from
# the state predicted, on the nominal model, at the moment the command reaches the servo (from
# the commands already sent), and the reference then; the drive, undelayed, from the state now.
kind: known
dead_time: null          # [s] null: the robot's own asymmetry.steer_dead_time; or give a value
max_dead_time: 0.1       # [s] (identified only)
resolution: 0.005        # [s] (identified only)
forgetting_time: 2.0     # [s] (identified only)
window: 0.1              # [s] (identified only)
