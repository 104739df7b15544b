# Route suite (issue 23): nested U pockets open to the west, the start in the inner one, the goal
# east of the outer one's bottom: out of both the way it came in, then round.
name: nested U pockets
start: [7.5, 0.0]
goal: [16.0, 0.0]
robot_radius: 0.3
planner:
  kind: modified
  g0: 1.0
  step: 0.1
obstacles:
  - {type: polyline, points: [[4, 3], [9, 3], [9, -3], [4, -3]], r: 0.1}
  - {type: polyline, points: [[1, 6], [12, 6], [12, -6], [1, -6]], r: 0.1}
