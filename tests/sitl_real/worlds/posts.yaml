# Two posts on and near the straight line to a goal 12 m north, kept for acceptance of the real
# ArduCopter flights: the daemon (radius 0.5 m, margin 0.5 m) knows them only from a Zenoh feed.
name: posts
start: [0.0, 0.0]
goal: [12.0, 0.0]
robot_radius: 0.5
obstacles:
  - {type: sphere, c: [5.0, 0.3], r: 0.8}
  - {type: sphere, c: [9.0, -1.8], r: 0.6}
