# A post on the straight line to a goal 8 m north: the daemon knows it only from the stub's sensor.
name: post
start: [0.0, 0.0]
goal: [8.0, 0.0]
robot_radius: 0.3
obstacles:
  - {type: sphere, c: [4.0, 0.2], r: 0.6}
