# Fourteen circular obstacles O1-O14 packed between start and goal, as in the paper's Fig. 11a;
# the gaps between them (>= 1.1 m) leave passages for the robot and its clearance.
start: [0.0, 0.0]
goal: [10.0, 6.0]
obstacles:
  - {name: O1, type: circle, center: [1.6, 0.2], radius: 0.3}
  - {name: O2, type: circle, center: [1.9, 2.0], radius: 0.35}
  - {name: O3, type: circle, center: [3.3, 1.1], radius: 0.3}
  - {name: O4, type: circle, center: [3.4, 3.2], radius: 0.35}
  - {name: O5, type: circle, center: [4.9, 0.5], radius: 0.3}
  - {name: O6, type: circle, center: [5.0, 2.3], radius: 0.35}
  - {name: O7, type: circle, center: [4.8, 4.4], radius: 0.3}
  - {name: O8, type: circle, center: [6.5, 3.4], radius: 0.35}
  - {name: O9, type: circle, center: [6.6, 1.4], radius: 0.3}
  - {name: O10, type: circle, center: [6.4, 5.5], radius: 0.3}
  - {name: O11, type: circle, center: [8.0, 4.5], radius: 0.35}
  - {name: O12, type: circle, center: [8.1, 2.5], radius: 0.3}
  - {name: O13, type: circle, center: [9.0, 6.6], radius: 0.3}
  - {name: O14, type: circle, center: [9.6, 3.6], radius: 0.35}
