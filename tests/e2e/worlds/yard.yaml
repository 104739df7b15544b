# A yard with one post on the line to a goal 4 m north, passed before the stub is killed and again
# by the restarted vehicle: the sensor feed always has something to report, and the restarted
# flight has something to miss.
name: yard
start: [0.0, 0.0]
goal: [4.0, 0.0]
robot_radius: 0.3
obstacles:
  - {type: sphere, c: [1.5, 0.3], r: 0.4}
