# Trap: the concave side of a curved wall (an arc of radius 2.5 about (4, 0)) facing the start.
name: concave curved wall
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
  - type: polyline
    points: [[4.6470, -2.4148], [4.8551, -2.3492], [5.0565, -2.2658], [5.2500, -2.1651], [5.4339, -2.0479], [5.6070, -1.9151], [5.7678, -1.7678], [5.9151, -1.6070], [6.0479, -1.4339], [6.1651, -1.2500], [6.2658, -1.0565], [6.3492, -0.8551], [6.4148, -0.6470], [6.4620, -0.4341], [6.4905, -0.2179], [6.5000, 0.0000], [6.4905, 0.2179], [6.4620, 0.4341], [6.4148, 0.6470], [6.3492, 0.8551], [6.2658, 1.0565], [6.1651, 1.2500], [6.0479, 1.4339], [5.9151, 1.6070], [5.7678, 1.7678], [5.6070, 1.9151], [5.4339, 2.0479], [5.2500, 2.1651], [5.0565, 2.2658], [4.8551, 2.3492], [4.6470, 2.4148]]
