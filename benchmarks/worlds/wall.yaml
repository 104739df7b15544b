# A wall across the way to a goal 12 m north, longer on the west: the way round is to the east.
name: wall across the way
start: [0.0, 0.0]
goal: [12.0, 0.0]
robot_radius: 0.5
obstacles:
  - {type: segment, a: [6.0, -4.0], b: [6.0, 1.5]}
