"""Scenario texts shared by the CLI and hostile-input tests (error messages name their lines)."""

#: The leader on the paper's straight line and one follower at Table 2's follower-1 slot.
ONE_FOLLOWER = """\
duration = 15.0
[leader]
start = [0.0, 0.0]
goal = [1.5, 0.5]
gains = { x = [2.0, 1.0], y = [9.0, 6.0] }

[[followers]]
name = "f1"
distance = 0.52
bearing = 0.2276
gains = { x = [3.0, 2.0], y = [8.0, 5.0] }
"""
