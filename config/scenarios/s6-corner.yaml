# S6 of the paper: the segments y = 4, 4 <= x <= 6 and x = 4, 3 <= y <= 4 (a corner).
name: S6 corner
start: [0.0, 0.0]
goal: [10.0, 10.0]
robot_radius: 0.0
planner:
  kind: modified
  z: 100.0
  k_s: 1.1
  m: 2.0
  g0: 0.2
  step: 0.03
obstacles:
  - {type: segment, a: [4.0, 4.0], b: [6.0, 4.0]}
  - {type: segment, a: [4.0, 3.0], b: [4.0, 4.0]}
