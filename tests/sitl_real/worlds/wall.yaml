# Fidelity mission "wall": a wall across the way, longer to the west (negative y) so the way
# round is to the east; the goal 14 m north behind it. PX4's frame starts at the origin.
name: wall across the way
start: [0.0, 0.0]
goal: [14.0, 0.0]
robot_radius: 0.5
planner: {g0: 3.0, step: 0.2, goal_tolerance: 0.3}
obstacles:
  - {type: segment, a: [7.0, -5.0], b: [7.0, 2.5], r: 0.1}
