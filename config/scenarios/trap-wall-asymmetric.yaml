# Trap: a wall across the start-goal line, longer on one side. The line still meets the wall at
# right angles, so the equilibrium in front of it remains.
name: wall across the line, asymmetric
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
  - {type: segment, a: [5.0, -2.0], b: [5.0, 4.5]}
