# Dead-time predictor over an identified dead time: a bank of delay hypotheses 0 .. max_dead_time
# (every `resolution` s), each scored online by how well the nominal servo model, driven by the
# command history so delayed, predicts the measured steering angle's change over `window`
# (squared errors forgotten with `forgetting_time`); the best one is predicted over.
kind: identified
dead_time: null          # [s] (known only)
max_dead_time: 0.1       # [s] the longest delay hypothesis
resolution: 0.005        # [s] hypotheses 0, 0.005, 0.01, ... (finer than sim.dt = 0.01 s)
forgetting_time: 2.0     # [s] time constant of the scores' exponential forgetting
window: 0.1              # [s] the span over which steering-angle changes are compared
