# A goal 6 m north inside a closed 4 x 4 m room: no way in. The daemon knows the room only from
# the stub's sensor; it must say the goal is unreachable and hold, never circle the room.
name: closed room
start: [0.0, 0.0]
goal: [6.0, 0.0]
robot_radius: 0.3
obstacles:
  - {type: polyline, points: [[4, -2], [8, -2], [8, 2], [4, 2], [4, -2]], r: 0.1}
