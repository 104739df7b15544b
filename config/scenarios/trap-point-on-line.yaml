# Trap: one point obstacle (inflated by r) exactly on the start-goal line: its repulsion is
# along the line, so nothing turns the planner aside.
name: point on the line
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
  - {type: point, p: [5.0, 0.0], r: 0.3}
