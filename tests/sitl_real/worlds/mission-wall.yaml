# The operator's mission (tests/sitl_real/test_mission.py): waypoints at (5, 0), (10, 0),
# (10, 10) north-east of the origin, and this wall across the leg from the second to the third,
# known only to the Zenoh feed (the mission planner knew nothing of it). The goal is the last
# waypoint, where the mission lands.
name: mission wall
start: [0.0, 0.0]
goal: [10.0, 10.0]
robot_radius: 0.5
planner: {g0: 3.0, step: 0.2, goal_tolerance: 0.3}
obstacles:
  - {type: segment, a: [7.0, 5.0], b: [14.0, 5.0], r: 0.1}
