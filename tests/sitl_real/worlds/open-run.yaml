# An open run 30 m north, nothing in the way: room for the pilot to take the vehicle mid-way
# and give it back (tests/sitl_real/test_authority.py). PX4's frame starts at the origin.
name: open run
start: [0.0, 0.0]
goal: [30.0, 0.0]
robot_radius: 0.5
obstacles: []
