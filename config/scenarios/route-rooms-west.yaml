# Route suite (issue 23): the grid of 7 m rooms with 2.8 m doors, the doors placed so that the
# only way meanders: east, north, back west, north, then east along the top row.
name: grid of rooms, meander
start: [3.5, 3.5]
goal: [17.5, 17.5]
robot_radius: 0.3
planner:
  kind: modified
  g0: 1.0
  step: 0.1
obstacles:
  - {type: polyline, points: [[0, 0], [21, 0], [21, 21], [0, 21], [0, 0]], r: 0.1}
  # x = 7: doors at y 2.1..4.9, 9.1..11.9, 16.1..18.9
  - {type: segment, a: [7, 0], b: [7, 2.1], r: 0.1}
  - {type: segment, a: [7, 4.9], b: [7, 9.1], r: 0.1}
  - {type: segment, a: [7, 11.9], b: [7, 16.1], r: 0.1}
  - {type: segment, a: [7, 18.9], b: [7, 21], r: 0.1}
  # x = 14: a door at y 16.1..18.9 only
  - {type: segment, a: [14, 0], b: [14, 16.1], r: 0.1}
  - {type: segment, a: [14, 18.9], b: [14, 21], r: 0.1}
  # y = 7: a door at x 9.1..11.9
  - {type: segment, a: [0, 7], b: [9.1, 7], r: 0.1}
  - {type: segment, a: [11.9, 7], b: [21, 7], r: 0.1}
  # y = 14: a door at x 2.1..4.9
  - {type: segment, a: [0, 14], b: [2.1, 14], r: 0.1}
  - {type: segment, a: [4.9, 14], b: [21, 14], r: 0.1}
