# Fourteen circular obstacles O1-O14 packed across an arena, as in the paper's Fig. 11a:
# columns of three and two circles in turn, so the course threads the gaps (0.9 m and wider)
# between them, out to the goal and home.
start: [0.0, 0.0]
goal: [16.5, 0.0]
bounds: [-1.0, -2.5, 18.4, 2.5]   # arena walls [x_min, y_min, x_max, y_max]
obstacles:
  - {name: O1, type: circle, center: [2.0, -1.6], radius: 0.35}
  - {name: O2, type: circle, center: [2.0, 0.0], radius: 0.35}
  - {name: O3, type: circle, center: [2.0, 1.6], radius: 0.35}
  - {name: O4, type: circle, center: [4.5, -0.8], radius: 0.35}
  - {name: O5, type: circle, center: [4.5, 0.8], radius: 0.35}
  - {name: O6, type: circle, center: [7.0, -1.6], radius: 0.35}
  - {name: O7, type: circle, center: [7.0, 0.0], radius: 0.35}
  - {name: O8, type: circle, center: [7.0, 1.6], radius: 0.35}
  - {name: O9, type: circle, center: [9.5, -0.8], radius: 0.35}
  - {name: O10, type: circle, center: [9.5, 0.8], radius: 0.35}
  - {name: O11, type: circle, center: [12.0, -1.6], radius: 0.35}
  - {name: O12, type: circle, center: [12.0, 0.0], radius: 0.35}
  - {name: O13, type: circle, center: [12.0, 1.6], radius: 0.35}
  - {name: O14, type: circle, center: [14.5, 0.0], radius: 0.35}
