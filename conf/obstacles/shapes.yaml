# Four obstacles of different geometry, O1-O4, laid out as in the paper's Fig. 10a: each
# reaches out from one arena wall or the other, so the course weaves between them to the goal
# and back home.
# Shapes: circle (center, radius), rectangle (center, size [w, h], angle_deg),
# polygon (vertices [[x, y], ...], either winding), ellipse (center, axes = semi-axes [a, b],
# angle_deg). Lengths in metres.
start: [0.0, 0.0]
goal: [12.3, 0.8]
bounds: [-1.0, -1.2, 14.4, 3.2]   # arena walls [x_min, y_min, x_max, y_max]
obstacles:
  - {name: O1, type: circle, center: [2.2, -0.3], radius: 0.9}
  - {name: O2, type: rectangle, center: [5.0, 2.0], size: [0.8, 2.6], angle_deg: 10}
  - {name: O3, type: polygon, vertices: [[7.1, -1.2], [8.2, -1.2], [8.5, 0.3], [7.9, 1.2], [7.0, 0.6]]}
  - {name: O4, type: ellipse, center: [10.2, 2.3], axes: [0.5, 1.1], angle_deg: 15}
