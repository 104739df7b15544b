# A 3-D scenario in local NED (z down): fly 10 m north at 5 m altitude past a balloon (sphere)
# on the line, a building footprint (a 2-D polygon spans every altitude) and a mast (a 3-D segment).
name: 3-D flight past a sphere, a building and a mast
start: [0.0, 0.0, -5.0]
goal: [12.0, 0.0, -5.0]
robot_radius: 0.3
planner:
  kind: modified
  g0: 1.5
  step: 0.1
obstacles:
  - {type: sphere, c: [4.0, 0.0, -5.0], r: 1.0}
  - {type: polygon, points: [[7.0, 1.0], [9.0, 1.0], [9.0, 3.0], [7.0, 3.0]]}
  - {type: segment, a: [9.5, -0.8, 0.0], b: [9.5, -0.8, -12.0], r: 0.2}
