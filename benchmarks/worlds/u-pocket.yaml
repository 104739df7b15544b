# A U pocket open towards the start, the goal 12 m north behind its bottom: the planner walks
# in, finds the bottom, and must leave it (the escape) to go round.
name: U pocket
start: [0.0, 0.0]
goal: [12.0, 0.0]
robot_radius: 0.5
obstacles:
  - {type: polyline, points: [[4.0, 3.0], [8.0, 3.0], [8.0, -3.0], [4.0, -3.0]]}
