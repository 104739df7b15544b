# Fidelity mission "U pocket": a U open towards the start, the goal 14 m north behind its bottom:
# the planner walks into the pocket, escapes and goes round. PX4's frame starts at the origin.
name: U pocket
start: [0.0, 0.0]
goal: [14.0, 0.0]
robot_radius: 0.5
planner: {g0: 3.0, step: 0.2, goal_tolerance: 0.3}
obstacles:
  - {type: polyline, points: [[5.0, 3.0], [9.0, 3.0], [9.0, -3.0], [5.0, -3.0]], r: 0.1}
