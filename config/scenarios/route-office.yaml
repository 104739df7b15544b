# Route suite (issue 23): the issue's office of two rows of rooms. Outer box 20 x 12 m; inner
# walls y = 6 (x 0..8 and 10..20), x = 7 (y 0..4 and 8..12), x = 14 (y 6..10); walls 0.2 m thick.
# The APF alone walks the walls for 105 m; the shortest way is about 18 m.
name: office
start: [2.0, 2.0]
goal: [17.0, 9.0]
robot_radius: 0.3
planner:
  kind: modified
  g0: 1.0
  step: 0.1
obstacles:
  - {type: polyline, points: [[0, 0], [20, 0], [20, 12], [0, 12], [0, 0]], r: 0.1}
  - {type: segment, a: [0, 6], b: [8, 6], r: 0.1}
  - {type: segment, a: [10, 6], b: [20, 6], r: 0.1}
  - {type: segment, a: [7, 0], b: [7, 4], r: 0.1}
  - {type: segment, a: [7, 8], b: [7, 12], r: 0.1}
  - {type: segment, a: [14, 6], b: [14, 10], r: 0.1}
