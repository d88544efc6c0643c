# Four obstacles of different geometry, O1-O4, laid out as in the paper's Fig. 10a: each
# sits on the straight line from start to goal, so the course weaves around them to the goal
# and back home.
# Shapes: circle (center, radius), rectangle (center, size [w, h], angle_deg),
# polygon (vertices [[x, y], ...], either winding), ellipse (center, axes = semi-axes [a, b],
# angle_deg). Lengths in metres.
start: [0.0, 0.0]
goal: [10.0, 7.0]
obstacles:
  - {name: O1, type: circle, center: [2.4, 1.8], radius: 0.6}
  - {name: O2, type: rectangle, center: [4.6, 3.1], size: [0.7, 1.5], angle_deg: 35}
  - {name: O3, type: polygon, vertices: [[6.3, 4.1], [7.0, 3.6], [7.6, 4.3], [7.3, 5.1], [6.5, 5.0]]}
  - {name: O4, type: ellipse, center: [8.5, 6.0], axes: [0.75, 0.4], angle_deg: 60}
