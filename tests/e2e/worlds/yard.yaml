# An open yard with one post well off the line to a goal 4 m north: the sensor feed always has
# something to report, and the planner has nothing in its way.
name: yard
start: [0.0, 0.0]
goal: [4.0, 0.0]
robot_radius: 0.3
obstacles:
  - {type: sphere, c: [2.0, 3.5], r: 0.5}
