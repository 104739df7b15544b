# Two rooms and a door (issue 23's global route on a real autopilot): the goal lies in the second
# room, behind the dividing wall; the only way is the 4.5 m door at its north-east end, 5 m off
# the straight line. The APF alone walks the wall to the door; the route flies to it. The
# autopilot's frame starts at the origin.
name: two rooms and a door
start: [0.0, 0.0]
goal: [13.0, -4.0]
robot_radius: 0.5
planner: {g0: 3.0, step: 0.2, goal_tolerance: 0.3}
obstacles:
  - type: polyline
    points: [[-3.0, -7.0], [16.0, -7.0], [16.0, 9.0], [-3.0, 9.0], [-3.0, -7.0]]
    r: 0.1
  - {type: segment, a: [7.0, -7.0], b: [7.0, 3.0], r: 0.1}
  - {type: segment, a: [7.0, 7.5], b: [7.0, 9.0], r: 0.1}
