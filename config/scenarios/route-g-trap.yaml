# Route suite (issue 23): a G-shaped trap; the start in its lower pocket, the goal east of it: up
# past the bar's tip, then out through the G's mouth.
name: G trap
start: [2.0, -2.5]
goal: [12.0, -2.5]
robot_radius: 0.3
planner:
  kind: modified
  g0: 1.0
  step: 0.1
obstacles:
  - {type: polyline, points: [[6, 3], [6, 5], [0, 5], [0, -5], [6, -5], [6, 0], [3, 0]], r: 0.1}
