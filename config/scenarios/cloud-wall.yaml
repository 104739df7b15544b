# A scanned wall: a point cloud (cloud-wall.npy, 50 points per metre along x = 5, -1.5 <= y <= 3.5)
# across the start-goal line. The geometry groups the cloud into primitives, so the field does not
# depend on the scan density.
name: scanned wall across the line
start: [0.0, 0.0]
goal: [10.0, 0.0]
robot_radius: 0.2
planner:
  kind: modified
  g0: 1.0
  step: 0.1
obstacles:
  - {type: cloud, file: cloud-wall.npy}
