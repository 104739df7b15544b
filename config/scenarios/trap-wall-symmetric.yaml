# Trap: a wall across the start-goal line, symmetric about it. Attraction and repulsion cancel
# on the line in front of the wall; only the escape gets round it.
name: wall across the line, symmetric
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
  - {type: segment, a: [5.0, -3.0], b: [5.0, 3.0]}
