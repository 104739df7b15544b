# Trap: an L-shaped pocket (two walls at a right angle) open towards the start.
name: L pocket
start: [0.0, 0.0]
goal: [10.0, 0.0]
robot_radius: 0.2
planner:               # scale-consistent default gains: z = k_s g0^(4 - m)
  kind: modified
  g0: 1.0
  step: 0.1
  route: false           # the trap for the APF and its escape to get out of (with the route
                         # on, the route goes round it: benchmarks/route_campaign.py)
obstacles:
  - {type: polyline, points: [[3.0, 2.0], [6.0, 2.0], [6.0, -2.5]]}
