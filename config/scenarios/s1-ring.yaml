# S1 of the paper: 10 point obstacles on a ring of radius 0.18 centred on the goal.
# The ring's points are about g0 apart: a narrow-passage problem whose outcome flips with the
# ring's phase (docs/algorithm.md); the tests report it as a rate over phases. Paper's gains.
name: S1 ring of points around the goal
start: [0.0, 0.0]
goal: [10.0, 10.0]
robot_radius: 0.0
planner:
  kind: modified
  z: 100.0
  k_s: 1.1
  m: 2.0
  g0: 0.11
  step: 0.1
obstacles:
  - {type: point, p: [10.180000, 10.000000]}
  - {type: point, p: [10.145623, 10.105801]}
  - {type: point, p: [10.055623, 10.171190]}
  - {type: point, p: [9.944377, 10.171190]}
  - {type: point, p: [9.854377, 10.105801]}
  - {type: point, p: [9.820000, 10.000000]}
  - {type: point, p: [9.854377, 9.894199]}
  - {type: point, p: [9.944377, 9.828810]}
  - {type: point, p: [10.055623, 9.828810]}
  - {type: point, p: [10.145623, 9.894199]}
