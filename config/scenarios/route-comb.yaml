# Route suite (issue 23): a comb of 4 m pockets open to the north on a 16 m back wall; the start
# in a pocket, the goal south of the back: out of the pocket, round the comb's end, back.
name: comb of pockets
start: [6.0, 2.0]
goal: [6.0, -4.0]
robot_radius: 0.3
planner:
  kind: modified
  g0: 1.0
  step: 0.1
obstacles:
  - {type: segment, a: [0, 0], b: [16, 0], r: 0.1}
  - {type: segment, a: [0, 0], b: [0, 5], r: 0.1}
  - {type: segment, a: [4, 0], b: [4, 5], r: 0.1}
  - {type: segment, a: [8, 0], b: [8, 5], r: 0.1}
  - {type: segment, a: [12, 0], b: [12, 5], r: 0.1}
  - {type: segment, a: [16, 0], b: [16, 5], r: 0.1}
