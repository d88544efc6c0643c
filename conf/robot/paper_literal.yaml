# The paper's Table 2 numbers taken literally where they contradict Tables 1 and 3
# (docs/model.md). Runs, but is not a consistent robot:
#   Jeq = 0.0739 with Cl = 0.5512 (no single lr gives both);
#   V_x' = (Cu2 u2 - CVx V_x)/m with Cu2 = 819.6, CVx = 1409.1 (section 2.5): a 1 ms
#   mechanical time constant (sub-stepped automatically) and 7 m/s top speed at 12 V.
defaults:
  - derived
  - _self_
equivalent_inertia: 0.0739
drive_gain: 819.6
drive_damping: 1409.1
