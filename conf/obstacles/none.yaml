# An empty floor: the reference is a straight run to the goal, a turn-around and back.
start: [0.0, 0.0]
goal: [8.0, 5.0]
obstacles: []
