# Route suite (issue 23): a 3 m corridor with two blind branches to the north, the goal north of
# its far end, up the only real branch.
name: corridor with blind branches
start: [0.0, 0.0]
goal: [22.5, 9.0]
robot_radius: 0.3
planner:
  kind: modified
  g0: 1.0
  step: 0.1
obstacles:
  - type: polyline
    r: 0.1
    points: [[-1.5, 1.5], [5, 1.5], [5, 6.5], [8, 6.5], [8, 1.5], [13, 1.5], [13, 6.5], [16, 6.5],
             [16, 1.5], [21, 1.5], [21, 10]]
  - {type: polyline, points: [[-1.5, 1.5], [-1.5, -1.5], [24, -1.5], [24, 10]], r: 0.1}
