# S5 of the paper: the segment x = 4, 4 <= y <= 7. The start-goal diagonal meets its end (4, 4)
# exactly: both planners stall there by symmetry (docs/algorithm.md); the escape gets round it.
name: S5 wall end on the diagonal
start: [0.0, 0.0]
goal: [10.0, 10.0]
robot_radius: 0.0
planner:
  kind: modified
  z: 100.0
  k_s: 1.1
  m: 2.0
  g0: 0.3
  step: 0.1
obstacles:
  - {type: segment, a: [4.0, 4.0], b: [4.0, 7.0]}
