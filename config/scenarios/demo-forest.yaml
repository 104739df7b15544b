# The demo world, at drone scale: a row of trees (discs spanning every altitude) and a fence with
# a gap, between the take-off point and a goal 30 m north. The vehicle (radius 0.5 m) learns of
# each obstacle only when the simulated sensor sees it (10 m range). `make demo` flies it.
name: demo forest
start: [0.0, 0.0]
goal: [30.0, 2.0]
robot_radius: 0.5
planner:
  kind: modified
  k_s: 1.1
  m: 2.0
  g0: 3.0          # influence distance: about the stopping distance at 2 m/s plus the margins
  step: 0.2
  goal_tolerance: 0.3
  escape: true
obstacles:
  - {type: sphere, c: [8.0, 0.3], r: 1.0}
  - {type: sphere, c: [10.0, 5.0], r: 0.8}
  - {type: sphere, c: [11.0, -4.5], r: 0.8}
  # a fence across the route with the way round it to the east
  - {type: polyline, points: [[18.0, -8.0], [18.0, 3.5]], r: 0.15}
  - {type: sphere, c: [24.0, 4.5], r: 1.2}
