"""Scenario texts and summary keys shared by the test modules (error messages name their lines).

:func:`leader` and :func:`follower` write the TOML of one robot each, so a test's scenario
states only what differs from the paper's straight-line leader; :data:`ONE_FOLLOWER` is the
base most tests edit.
"""

_LEADER = """\
duration = {duration}
[leader]
start = [0.0, 0.0]
goal = {goal}
gains = {{ x = {x}, y = {y} }}
"""

_FOLLOWER = """
[[followers]]
name = "{name}"
{leader}distance = {distance}
bearing = {bearing}
gains = {{ x = {x}, y = {y} }}
"""


def leader(duration=15.0, goal=(1.5, 0.5), x=(2.0, 1.0), y=(9.0, 6.0)) -> str:
    """The ``duration`` line and a ``[leader]`` table on a rest-to-rest line from the origin."""
    return _LEADER.format(duration=duration, goal=list(goal), x=list(x), y=list(y))


def follower(
    name="f1", leader=None, distance=0.52, bearing=0.2276, x=(3.0, 2.0), y=(8.0, 5.0)
) -> str:
    """One ``[[followers]]`` table (a ``leader`` line only when ``leader`` is given)."""
    parent = "" if leader is None else f'leader = "{leader}"\n'
    return _FOLLOWER.format(
        name=name, leader=parent, distance=distance, bearing=bearing, x=list(x), y=list(y)
    )


#: The leader on the paper's straight line and one follower at Table 2's follower-1 slot.
ONE_FOLLOWER = leader() + follower()
#: Appended to a scenario: the torque-driven plant (further [plant] keys may follow).
DYNAMIC = '\n[plant]\nmodel = "dynamic"\n'

#: Keys of every robot's summary in ``flatlab simulate --json`` (the documented contract).
ROBOT_KEYS = frozenset(
    {
        "name",
        "role",
        "final_pose",
        "final_tracking_error",
        "max_tracking_error",
        "rms_tracking_error",
    }
)
#: Keys a follower's summary adds.
FOLLOWER_KEYS = frozenset({"final_distance_error", "final_bearing_error"})
