# Route suite (issue 23): a square spiral of 3 m corridors, from its centre to the outside.
name: spiral
start: [0.0, 0.0]
goal: [11.0, 0.0]
robot_radius: 0.3
planner:
  kind: modified
  g0: 1.0
  step: 0.1
obstacles:
  - type: polyline
    r: 0.1
    points: [[-2, 2], [2, 2], [2, -2], [-5, -2], [-5, 5], [5, 5], [5, -5], [-8, -5], [-8, 8],
             [8, 8], [8, -8]]
