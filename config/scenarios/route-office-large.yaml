# Route suite (issue 23): the office at 1.5 times the size (30 x 18 m), doors of 3 m (2.8 m
# between the walls' surfaces), so a vehicle of radius 0.3 m with a 0.3 m margin flies through.
name: office 30 x 18
start: [3.0, 3.0]
goal: [25.5, 13.5]
robot_radius: 0.3
planner:
  kind: modified
  g0: 1.0
  step: 0.1
obstacles:
  - {type: polyline, points: [[0, 0], [30, 0], [30, 18], [0, 18], [0, 0]], r: 0.1}
  - {type: segment, a: [0, 9], b: [12, 9], r: 0.1}
  - {type: segment, a: [15, 9], b: [30, 9], r: 0.1}
  - {type: segment, a: [10.5, 0], b: [10.5, 6], r: 0.1}
  - {type: segment, a: [10.5, 12], b: [10.5, 18], r: 0.1}
  - {type: segment, a: [21, 9], b: [21, 15], r: 0.1}
