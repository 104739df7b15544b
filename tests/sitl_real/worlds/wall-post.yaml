# Issue 22's mission for PX4's keep-out at the shipped defaults: a wall across the way (x = 7,
# y from -3 to 3) and a post beyond it, the goal 15 m north at 5 m. PX4's frame starts at the
# origin.
name: wall and post
start: [0.0, 0.0]
goal: [15.0, 0.5]
robot_radius: 0.5
obstacles:
  - {type: segment, a: [7.0, -3.0], b: [7.0, 3.0], r: 0.1}
  - {type: sphere, c: [11.0, -1.0], r: 0.6}
