# No dead-time predictor: the tracking law steers the state as measured.
kind: none
dead_time: null          # [s] known: predicted over; null: the robot's asymmetry.steer_dead_time
max_dead_time: 0.1       # [s] identified: the longest delay hypothesis
resolution: 0.005        # [s] identified: hypotheses 0, 0.005, 0.01, ... (finer than sim.dt)
forgetting_time: 2.0     # [s] identified: time constant of the scores' exponential forgetting
window: 0.1              # [s] identified: the span over which steering-angle changes are compared
