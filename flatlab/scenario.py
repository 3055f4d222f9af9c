"""Scenario files: loading and validating leader-follower formation scenarios.

A scenario describes one closed-loop experiment: the leader's rest-to-rest
manoeuvre, the followers (each keeping a distance and bearing to the robot it
follows), the formation geometry, the robot parameters and controller options.
It is written in TOML (read with the standard library's :mod:`tomllib`) or
built directly in Python; either way the result is a tree of frozen, validated
dataclasses rooted at :class:`Scenario`.

Every problem is reported as a :class:`ScenarioError` whose message is one line
naming the file, the key path (``followers[1].distance``; array indices count
from 0) and what is accepted, for example::

    examples/x.toml: followers[1].distance: must be a number in (0, inf) m, got -0.5

The file format is documented key by key in ``docs/scenario.md``.

Examples
--------
>>> sc = loads_scenario('''
... duration = 15.0
... [leader]
... start = [0.0, 0.0]
... goal = [1.5, 0.5]
... gains = { x = [2.0, 1.0], y = [9.0, 6.0] }
... [[followers]]
... name = "f1"
... distance = 0.52
... bearing = 0.2276
... gains = { x = [3.0, 2.0], y = [8.0, 5.0] }
... ''')
>>> sc.robot_names
('leader', 'f1')
>>> sc.followers[0].leader
'leader'
"""

from __future__ import annotations

import difflib
import math
import numbers
import re
import tomllib
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import KW_ONLY, dataclass, field, fields, replace
from os import PathLike
from typing import Any, Literal, NoReturn

from flatlab.params import PERTURBABLE, RobotParams
from flatlab.robust import DISTRIBUTIONS, Uncertainty

from .errors import ScenarioError, join_key
from .laws import FOLLOWER_LAWS

__all__ = [
    "ScenarioError",
    "GainSpec",
    "LeaderSpec",
    "LEADER_PATHS",
    "FollowerSpec",
    "FormationSpec",
    "ControllerSpec",
    "PlantSpec",
    "UncertaintySpec",
    "NoiseSpec",
    "SensorsSpec",
    "EstimatorSpec",
    "MonteCarloSpec",
    "Scenario",
    "follower_key",
    "start_offset",
    "load_scenario",
    "loads_scenario",
    "parse_scenario",
    "BEARING_FRAMES",
    "REFERENCES",
]

#: Accepted values of ``[formation] bearing_frame``.
BEARING_FRAMES: tuple[str, ...] = ("leader", "follower")
#: Accepted values of ``[formation] reference``.
REFERENCES: tuple[str, ...] = ("planned", "measured")
#: RK4 step / control period when a scenario gives no ``dt`` (flatlab.simulate.DEFAULT_DT).
_DEFAULT_DT = 0.01
#: Its default for ``bearing_frame = "follower"`` on the kinematic plant (FOLLOWER_FRAME_DT).
_FOLLOWER_FRAME_DT = 0.002
#: Accepted values of ``[plant] model``, ``[plant] actuation`` and ``[controller] variant``
#: (``[uncertainty] distribution`` takes :data:`flatlab.robust.DISTRIBUTIONS`).
PLANT_MODELS: tuple[str, ...] = ("kinematic", "dynamic", "mujoco")
ACTUATIONS: tuple[str, ...] = ("computed_torque", "wheel_pi")
VARIANTS: tuple[str, ...] = ("pd", "pid")
#: ``[estimator] kind``: an extended Kalman filter, or the latest fix held (flatlab.sim.estimation).
ESTIMATORS: tuple[str, ...] = ("ekf", "none")

_PYTHON = "<python>"  # source of errors raised by dataclasses built in Python
_LEADER_ALIAS = "leader"  # a follower's ``leader`` key may always name the leader this way


#: Largest scenario file read, bytes: room for about 10,000 followers written out in full.
MAX_FILE_BYTES = 16 << 20
#: Deepest nesting of tables and arrays accepted (the schema needs 4: followers[i].gains.x[j]).
MAX_NESTING = 16
_BOM = b"\xef\xbb\xbf"


def _read_bounded(path: str | PathLike[str], source: str) -> bytes:
    """Read at most MAX_FILE_BYTES + 1 bytes of ``path`` (devices such as /dev/zero never end)."""
    try:
        with open(path, "rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise ScenarioError(source, "", "cannot read scenario file: no such file") from None
    except IsADirectoryError:
        raise ScenarioError(
            source, "", "cannot read scenario file: it is a directory, expected a .toml file"
        ) from None
    except OSError as err:
        reason = err.strerror or str(err)
        raise ScenarioError(source, "", f"cannot read scenario file: {reason}") from None
    if len(raw) > MAX_FILE_BYTES:
        raise ScenarioError(source, "", f"cannot read scenario file: larger than the limit of "
                            f"{MAX_FILE_BYTES >> 20} MiB (is it a TOML file?)")
    return raw


def _check_depth(data: Any, source: str) -> None:
    """Reject tables/arrays nested deeper than MAX_NESTING (iteratively: no recursion)."""
    stack = [(data, "", 0)]
    while stack:
        value, path, depth = stack.pop()
        if depth > MAX_NESTING:
            raise ScenarioError(source, path, f"nested {depth} levels deep; scenarios nest tables "
                                f"and arrays at most {MAX_NESTING} levels")
        if isinstance(value, Mapping):
            stack.extend((v, join_key(path, str(k)), depth + 1) for k, v in value.items())
        elif isinstance(value, list):
            stack.extend((v, f"{path}[{i}]", depth + 1) for i, v in enumerate(value))


# --------------------------------------------------------------------------- specs


#: The end of every spec's docstring: what its validation raises.
_RAISES = """

    Raises
    ------
    ScenarioError
        If a value is out of range; the message names the key and the accepted
        range.
    """


def _raises_scenario_error(cls: type) -> type:
    """Class decorator: end the spec's docstring with the :class:`ScenarioError` it raises."""
    if cls.__doc__:  # None under python -OO
        cls.__doc__ = cls.__doc__.rstrip() + _RAISES
    return cls


@dataclass(frozen=True)
class GainSpec:
    """Tracking gains ``[rho0, rho1]`` for each flat output.

    The flat-space error ``e`` of each output obeys ``e'' + rho1 e' + rho0 e = 0``;
    this is exponentially stable (both poles of ``s^2 + rho1 s + rho0`` in the open
    left half-plane, i.e. Hurwitz) exactly when ``rho0 > 0`` and ``rho1 > 0``.

    Parameters
    ----------
    x : tuple of 2 floats
        ``[rho0, rho1]`` for the flat output ``F1 = x``.
    y : tuple of 2 floats
        ``[rho0, rho1]`` for the flat output ``F2 = y``.

    Examples
    --------
    >>> GainSpec(x=[2, 1], y=[9, 6]).y
    (9.0, 6.0)
    >>> GainSpec(x=[2, 0], y=[9, 6])  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    flatlab.scenario.ScenarioError: <python>: x: [rho0, rho1] = [2.0, 0.0] is marginally stable ...
    """

    x: tuple[float, float]
    y: tuple[float, float]

    def __post_init__(self) -> None:
        for name in ("x", "y"):
            pair = _vector(getattr(self, name), name, ("rho0", "rho1"), ("1/s^2", "1/s"))
            _check_hurwitz(pair, name)
            object.__setattr__(self, name, pair)


#: ``[leader] path`` kinds and the keys each accepts besides name, path, gains, initial.
LEADER_PATHS: Mapping[str, tuple[str, ...]] = {
    "rest_to_rest": ("start", "goal", "start_heading", "goal_heading"),
    "waypoints": ("points", "times", "stop_at", "start_heading", "goal_heading"),
    "circle": ("center", "radius", "laps", "start_angle", "direction"),
    "lemniscate": ("center", "size", "laps"),
}
_LEADER_REQUIRED: Mapping[str, tuple[str, ...]] = {
    "rest_to_rest": ("start", "goal"),
    "waypoints": ("points",),
    "circle": ("center", "radius"),
    "lemniscate": ("center", "size"),
}
_LEADER_PATH_KEYS = ("start", "goal", "start_heading", "goal_heading", "points", "times",
                     "stop_at", "center", "radius", "laps", "start_angle", "direction", "size")


@dataclass(frozen=True)
class LeaderSpec:
    """The leader and its planned path (``path``: one of :data:`LEADER_PATHS`).

    All parameters but ``name`` are keyword-only. Each path kind takes its own
    keys (a key of another kind is an error); unset optional keys are ``None``
    and take the defaults listed.

    Parameters
    ----------
    name : str, default "leader"
        Robot name (non-empty, unique in the scenario).
    path : str, default "rest_to_rest"
        ``"rest_to_rest"`` (the paper's quintic), ``"waypoints"``, ``"circle"`` or
        ``"lemniscate"`` (:mod:`flatlab.paths`).
    gains : GainSpec
        Tracking gains.
    initial : tuple of 3 floats or None
        Actual start pose ``[x, y, theta]`` (m, m, rad, ``theta`` in [-pi, pi]);
        ``None`` starts the robot on its reference.
    start, goal : tuple of 2 floats
        rest_to_rest: start and goal positions ``[x, y]``, m (required).
    start_heading, goal_heading : float or None
        rest_to_rest and waypoints: headings (rad, in [-pi, pi]) at the rest ends. For
        rest_to_rest, without them the trajectory is the straight-line quintic
        of the paper's eq. (23); with either, a degree-7 polynomial that
        leaves/arrives along the given heading
        (:func:`flatlab.trajectory.rest_to_rest`).
    points : tuple of [x, y] pairs
        waypoints: at least 2, consecutive ones distinct (required).
    times : tuple of floats or None
        waypoints: arrival time of each point, s, strictly increasing from 0 to
        the scenario's duration (default: by arc length).
    stop_at : tuple of int or None
        waypoints: interior indices (1 .. n - 2) where the leader comes to rest.
    center : tuple of 2 floats
        circle, lemniscate: centre, m (required).
    radius : float
        circle: m, > 0 (required).
    size : float
        lemniscate: half-width along x, m, > 0 (required).
    laps : float or None
        circle, lemniscate: > 0, default 1.
    start_angle : float or None
        circle: where on the circle the leader starts, rad in [-pi, pi], default -pi/2
        (the bottom).
    direction : str or None
        circle: ``"ccw"`` (default) or ``"cw"``.
    """

    name: str = "leader"
    _: KW_ONLY
    gains: GainSpec
    path: str = "rest_to_rest"
    start: tuple[float, float] | None = None
    goal: tuple[float, float] | None = None
    initial: tuple[float, float, float] | None = None
    start_heading: float | None = None
    goal_heading: float | None = None
    points: tuple[tuple[float, float], ...] | None = None
    times: tuple[float, ...] | None = None
    stop_at: tuple[int, ...] | None = None
    center: tuple[float, float] | None = None
    radius: float | None = None
    size: float | None = None
    laps: float | None = None
    start_angle: float | None = None
    direction: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "name", _name(self.name, "name"))
        kind = _choice(self.path, "path", tuple(LEADER_PATHS))
        _instance(self.gains, GainSpec, "gains")
        object.__setattr__(self, "initial", _pose(self.initial, "initial"))
        allowed = LEADER_PATHS[kind]
        for key in _LEADER_PATH_KEYS:
            if getattr(self, key) is not None and key not in allowed:
                owners = [k for k, keys in LEADER_PATHS.items() if key in keys]
                _fail(key, f"is a key of path = {' / '.join(map(repr, owners))}, not of path = "
                           f"{kind!r} (its keys: {', '.join(allowed)})")
        for key in _LEADER_REQUIRED[kind]:
            if getattr(self, key) is None:
                _fail(key, f"missing required key for path = {kind!r} ({_LEADER_KEYS[key][1]})")
        from .limits import MAX_COORDINATE, MAX_LAPS

        for key in ("start", "goal", "center"):
            if getattr(self, key) is not None:
                object.__setattr__(self, key, _coordinate_pair(getattr(self, key), key))
        for key in ("start_heading", "goal_heading", "start_angle"):
            if getattr(self, key) is not None:
                object.__setattr__(self, key, _angle(getattr(self, key), key))
        for key, unit, hi in (("radius", "m", MAX_COORDINATE), ("size", "m", MAX_COORDINATE),
                              ("laps", "laps", MAX_LAPS)):
            if getattr(self, key) is not None:
                object.__setattr__(self, key, _real(getattr(self, key), key, lo=0.0, hi=hi,
                                                    hi_closed=True, unit=unit))
        if self.direction is not None:
            _choice(self.direction, "direction", ("ccw", "cw"))
        if self.points is not None:
            object.__setattr__(self, "points", _points(self.points, "points"))
        if self.times is not None:
            times = self.times
            if isinstance(times, (str, bytes, Mapping)) or not hasattr(times, "__len__"):
                _fail("times", f"must be an array of numbers in s, got {_describe(times)}")
            times = tuple(_real(v, f"times[{i}]", unit="s") for i, v in enumerate(times))
            n = len(self.points)
            if len(times) != n:
                _fail("times", f"must hold one time per point ({n}), got {len(times)}")
            if times[0] != 0.0:
                _fail("times", f"must start at 0 s, got {_fmt(times[0])}")
            for i in range(1, n):
                if times[i] <= times[i - 1]:
                    _fail(f"times[{i}]", f"must be greater than times[{i - 1}] = "
                                         f"{_fmt(times[i - 1])} s (strictly increasing), got "
                                         f"{_fmt(times[i])}")
            object.__setattr__(self, "times", times)
        if self.stop_at is not None:
            object.__setattr__(self, "stop_at", _stops(self.stop_at, len(self.points)))
        if kind == "rest_to_rest" and self.start == self.goal:
            _check_turn_in_place(self.start_heading, self.goal_heading)

    def trajectory(self, duration: float):
        """The planned path over ``duration`` s (a polynomial or a :mod:`flatlab.paths` path)."""
        from . import paths
        from .trajectory import rest_to_rest

        if self.path == "rest_to_rest":
            return rest_to_rest(self.start, self.goal, duration, heading0=self.start_heading,
                                headingf=self.goal_heading)
        if self.path == "waypoints":
            return paths.waypoints(self.points, duration, times=self.times,
                                   stop_at=self.stop_at or (), start_heading=self.start_heading,
                                   goal_heading=self.goal_heading)
        laps = 1.0 if self.laps is None else self.laps
        if self.path == "circle":
            return paths.circle(self.center, self.radius, duration, laps=laps,
                                start_angle=-math.pi / 2 if self.start_angle is None
                                else self.start_angle,
                                direction=self.direction or "ccw")
        return paths.lemniscate(self.center, self.size, duration, laps=laps)


def _check_turn_in_place(start_heading: float | None, goal_heading: float | None) -> None:
    """``start = goal``: the robot stays put, so it cannot turn to another ``goal_heading``."""
    if goal_heading is None:
        return
    start = 0.0 if start_heading is None else start_heading
    turn = math.remainder(goal_heading - start, 2 * math.pi)
    if abs(turn) > 1e-9:  # a heading set to the same direction, up to rounding, is kept
        _fail("goal_heading", f"start = goal: the robot does not move, and a unicycle at rest "
              f"cannot turn (the flat plan defines no heading change without motion), so "
              f"goal_heading must equal the start heading {_fmt(start)} rad (mod 2 pi), got "
              f"{_fmt(goal_heading)}; accepted: remove goal_heading, or a goal away from the "
              f"start")


def _points(value: Any, key: str) -> tuple[tuple[float, float], ...]:
    """At least 2 ``[x, y]`` waypoints, consecutive ones distinct."""
    if isinstance(value, (str, bytes, Mapping)) or not hasattr(value, "__len__"):
        _fail(key, f"must be an array of [x, y] points in m, got {_describe(value)}")
    pts = tuple(_coordinate_pair(p, f"{key}[{i}]") for i, p in enumerate(value))
    if len(pts) < 2:
        _fail(key, f"must hold at least 2 points [x, y], got {len(pts)}")
    for i in range(1, len(pts)):
        if math.hypot(pts[i][0] - pts[i - 1][0], pts[i][1] - pts[i - 1][1]) <= 1e-9:
            _fail(f"{key}[{i}]", f"repeats {key}[{i - 1}] = {list(pts[i])}: consecutive points "
                                 "must differ")
    return pts


def _stops(value: Any, n: int) -> tuple[int, ...]:
    """Interior waypoint indices ``1 .. n - 2``, distinct."""
    if isinstance(value, (str, bytes, Mapping)) or not hasattr(value, "__len__"):
        _fail("stop_at", f"must be an array of waypoint indices, got {_describe(value)}")
    out = []
    for i, s in enumerate(value):
        if isinstance(s, bool) or not isinstance(s, numbers.Integral):
            _fail(f"stop_at[{i}]", f"must be an integer index, got {_describe(s)}")
        if not 1 <= int(s) <= n - 2:
            _fail(f"stop_at[{i}]", f"must be an interior point index in [1, {n - 2}] (the ends "
                                   f"are always rest points), got {int(s)}")
        if int(s) in out:
            _fail(f"stop_at[{i}]", f"repeats index {int(s)}")
        out.append(int(s))
    return tuple(sorted(out))


@dataclass(frozen=True)
class FollowerSpec:
    """A follower keeping ``distance`` and ``bearing`` to the robot it follows.

    Its reference position is ``p_leader - distance * (cos(bearing + theta),
    sin(bearing + theta))``, with ``theta`` the heading named by
    :attr:`FormationSpec.bearing_frame`.

    Parameters
    ----------
    name : str
        Robot name (non-empty, unique, not ``"leader"``).
    leader : str
        Name of the robot this one follows (the leader or another follower);
        ``"leader"`` always means the leader robot.
    distance : float
        Desired separation ``l_ref``, m, in (0, inf).
    bearing : float
        Desired bearing ``phi_ref``, rad, in [-pi, pi] (a larger value is refused as
        probably degrees; see :data:`flatlab.limits.ANGLE_SLACK`).
    gains : GainSpec
        Tracking gains.
    initial : tuple of 3 floats or None, optional
        Actual start pose ``[x, y, theta]`` (m, m, rad, ``theta`` in [-pi, pi]); ``None``
        starts it on its reference.
    """

    name: str
    leader: str
    distance: float
    bearing: float
    gains: GainSpec
    initial: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        name = _name(self.name, "name")
        if name == _LEADER_ALIAS:
            _fail(
                "name",
                f'{name!r} is reserved for the leader robot (a follower\'s leader = "leader" '
                "always means the leader); choose another follower name",
            )
        object.__setattr__(self, "name", name)
        object.__setattr__(self, "leader", _name(self.leader, "leader"))
        object.__setattr__(self, "distance", _real(self.distance, "distance", lo=0.0, unit="m"))
        object.__setattr__(self, "bearing", _angle(self.bearing, "bearing"))
        _instance(self.gains, GainSpec, "gains")
        object.__setattr__(self, "initial", _pose(self.initial, "initial"))


@dataclass(frozen=True)
class FormationSpec:
    """Formation geometry options.

    Parameters
    ----------
    bearing_frame : {"leader", "follower"}, default "leader"
        Heading the bearing is measured from: the leader's (the standard
        ``l-phi`` geometry) or the follower's own (the paper's eq. (10) read
        literally).
    reference : {"planned", "measured"}, default "planned"
        Whether follower references are built from the planned flat trajectory
        of the robot they follow, or from its measured (simulated) state.
    follower_law : {"slot", "desai"}, default "slot"
        ``"slot"``: each follower tracks its slot reference with the tracking law;
        ``"desai"``: Desai, Ostrowski and Kumar's l-psi controller on the measured
        separation and bearing to the parent (:class:`flatlab.laws.DesaiLaw`).
    """

    bearing_frame: Literal["leader", "follower"] = "leader"
    reference: Literal["planned", "measured"] = "planned"
    follower_law: str = "slot"

    def __post_init__(self) -> None:
        _choice(self.bearing_frame, "bearing_frame", BEARING_FRAMES)
        _choice(self.reference, "reference", REFERENCES)
        _choice(self.follower_law, "follower_law", FOLLOWER_LAWS)


@_raises_scenario_error
@dataclass(frozen=True)
class ControllerSpec:
    """Controller options shared by all robots.

    Parameters
    ----------
    v_floor : float, default 0.01
        Smallest forward speed, m/s, in (0, inf), used where the flat-to-input
        map divides by ``v`` (it is singular at rest).
    omega_max : float, default 5.0
        Turn-rate limit, rad/s, in (0, inf]; ``inf`` means unlimited.
    saturate_wheels : bool, default False
        Clip commanded wheel speeds to ``RobotParams.wheel_speed_max``.
    rest_feedforward : bool, default False
        Below ``v_floor`` the flatness law keeps its reference's turn rate as
        feed-forward (:class:`flatlab.tracking.ControllerConfig`), on slots planned
        for it (:attr:`flatlab.formation.Formation.rest_feedforward`).
    variant : {"pd", "pid"}, default "pd"
        ``"pd"``: the paper's law, eq. (27); ``"pid"``: with integral action
        ``ki * integral(F_d - F) dt`` per flat output (dynamic plant only).
    integral : tuple of 2 float, default (1.0, 1.0)
        ``[ki_x, ki_y]``, 1/s^3, each in (0, inf); the scenario also requires
        ``ki < rho1 * rho0`` for every robot's gains (stable PID error).
        Used only by ``variant = "pid"``.
    integral_limit : float, default 2.0
        Clamp of each integrator state, m s, in (0, inf]; ``"pid"`` only.
    law : str, default "flatness"
        The tracking law of every robot, a name of :func:`flatlab.sim.parts.law_names`
        (``"flatness"``, ``"kanayama"``, ``"linearized"``, ``"dfl_qp"``).
    law_options : mapping, default {}
        The law's gains (``[controller.NAME]``, :func:`flatlab.laws.law_options`).
    desai_options : mapping, default {}
        The gains of ``follower_law = "desai"`` (``[controller.desai]``).
    """

    v_floor: float = 0.01
    omega_max: float = 5.0
    saturate_wheels: bool = False
    rest_feedforward: bool = False
    variant: Literal["pd", "pid"] = "pd"
    integral: tuple[float, float] = (1.0, 1.0)
    integral_limit: float = 2.0
    law: str = "flatness"
    law_options: Mapping[str, float] = field(default_factory=dict)
    desai_options: Mapping[str, float] = field(default_factory=dict)

    @property
    def feedforward(self) -> bool:
        """The law keeps its reference's turn rate at rest: the flatness law, not switched off."""
        return self.rest_feedforward and self.law == "flatness"

    def __post_init__(self) -> None:
        from .limits import MAX_V_FLOOR, MIN_SPEED

        v_floor = _real(self.v_floor, "v_floor", lo=0.0, unit="m/s")
        if not MIN_SPEED <= v_floor <= MAX_V_FLOOR:
            _fail("v_floor", f"must be a number in [{MIN_SPEED:g}, {MAX_V_FLOOR:g}] m/s (its "
                  f"square divides the turn rate near rest), got {_fmt(v_floor)}")
        object.__setattr__(self, "v_floor", v_floor)
        omega = _real(self.omega_max, "omega_max", lo=0.0, hi_closed=True, unit="rad/s")
        object.__setattr__(self, "omega_max", omega)
        _boolean(self.saturate_wheels, "saturate_wheels")
        _boolean(self.rest_feedforward, "rest_feedforward")
        _choice(self.variant, "variant", VARIANTS)
        ki = _vector(self.integral, "integral", ("ki_x", "ki_y"), ("1/s^3", "1/s^3"))
        for i, k in enumerate(ki):
            if k <= 0:
                _fail(f"integral[{i}]", f"must be a number in (0, inf) 1/s^3, got {_fmt(k)}")
        object.__setattr__(self, "integral", ki)
        lim = _real(self.integral_limit, "integral_limit", lo=0.0, hi_closed=True, unit="m s")
        object.__setattr__(self, "integral_limit", lim)
        _check_law_options(self)


@_raises_scenario_error
@dataclass(frozen=True)
class PlantSpec:
    """What is simulated (``[plant]``).

    ``model = "kinematic"`` is the unicycle with dynamic extension (the paper's
    setting). ``"dynamic"`` is the torque-driven model with friction, driven by
    ``actuation`` (``"computed_torque"`` or ``"wheel_pi"``) with the controller's
    nominal ``[robot]`` parameters while the simulated robot has
    ``[true_robot]`` (default: the same) perturbed by ``[uncertainty]``.
    ``delay`` (s) delays the torques; ``omega_bandwidth`` (rad/s) is the
    computed-torque turn-rate loop, ``wheel_pi = [kp, ki]`` the wheel PI gains.

    Parameters
    ----------
    model : {"kinematic", "dynamic"}, default "kinematic"
        The simulated plant.
    actuation : {"computed_torque", "wheel_pi"}, default "computed_torque"
        How the dynamic plant's torques are computed from ``(u_bar, omega)``.
    omega_bandwidth : float, default 20.0
        Bandwidth of the computed-torque turn-rate loop, rad/s, in (0, inf).
    wheel_pi : tuple of 2 float, default (0.5, 5.0)
        ``[kp, ki]`` of the wheel-speed PI loops, N m s/rad and N m/rad, each
        in [0, inf) (``actuation = "wheel_pi"``).
    delay : float, default 0.0
        Actuation delay, s, in [0, inf); non-zero needs the dynamic plant.
    mujoco : flatlab.sim.mujoco.MujocoOptions or None, default None
        The ``[plant.mujoco]`` table of ``model = "mujoco"`` (the MuJoCo plant of
        :mod:`flatlab.sim.mujoco`, driven like the dynamic plant); its defaults when
        the table is left out.
    """

    model: str = "kinematic"
    actuation: Literal["computed_torque", "wheel_pi"] = "computed_torque"
    omega_bandwidth: float = 20.0
    wheel_pi: tuple[float, float] = (0.5, 5.0)
    delay: float = 0.0
    mujoco: Any = None

    def __post_init__(self) -> None:
        if self.model not in PLANT_MODELS:  # a plug-in sampled plant, or a misspelt name
            try:
                from .sim.parts import lookup

                lookup("plant", self.model)
            except ValueError as exc:
                if not isinstance(self.model, str) or ":" not in self.model:
                    _choice(self.model, "model", PLANT_MODELS)
                _fail("model", str(exc))
        _choice(self.actuation, "actuation", ACTUATIONS)
        bw = _real(self.omega_bandwidth, "omega_bandwidth", lo=0.0, unit="rad/s")
        object.__setattr__(self, "omega_bandwidth", bw)
        pi = _vector_in(self.wheel_pi, "wheel_pi", ("kp", "ki"), ("N m s/rad", "N m/rad"))
        object.__setattr__(self, "wheel_pi", pi)
        delay = _real(self.delay, "delay", lo=-1e-300, unit="s", interval="[0, inf)")
        object.__setattr__(self, "delay", max(delay, 0.0))
        object.__setattr__(self, "mujoco", _mujoco_options(self.model, self.mujoco))


@_raises_scenario_error
@dataclass(frozen=True)
class UncertaintySpec(Uncertainty):
    """Relative errors of the true robot parameters (``[uncertainty]``), each in [0, 1).

    The scenario form of :class:`flatlab.robust.Uncertainty`: the same fields,
    defaults, ``active`` and ``sample``, so the scenario holds the object the
    robust simulation draws from; only the validation speaks the scenario's
    language (a :class:`ScenarioError` naming the key).

    ``distribution = "uniform"``: error uniform in ``[-spread, spread]``;
    ``"normal"``: standard deviation ``spread``. Drawn per robot and trial.

    Parameters
    ----------
    r, b, d, m, I, viscous, coulomb : float, default 0.0
        Spreads of the relative errors of wheel radius (drawn per wheel), half
        axle length, centre-of-mass offset, mass, yaw inertia, viscous and
        Coulomb friction: in [0, 1) for ``"uniform"``, [0, 1/3) for
        ``"normal"`` (draws are clipped at 3 standard deviations).
    distribution : {"uniform", "normal"}, default "uniform"
        Distribution of each relative error.
    """

    def __post_init__(self) -> None:
        _choice(self.distribution, "distribution", DISTRIBUTIONS)
        # Normal draws are clipped at 3 sigma: a spread below 1/3 keeps every parameter > 0.
        hi, shown = (1.0, "[0, 1)") if self.distribution == "uniform" else (1 / 3, "[0, 1/3)")
        for name in PERTURBABLE:
            x = _real(getattr(self, name), name, lo=-1e-300, hi=hi, unit="(relative)",
                      interval=f"{shown} for the {self.distribution} distribution")
            object.__setattr__(self, name, max(x, 0.0))
        super().__post_init__()


@_raises_scenario_error
@dataclass(frozen=True)
class NoiseSpec:
    """Measurement noise (``[noise]``): ``pose = [sx, sy, stheta]`` standard deviations.

    Parameters
    ----------
    pose : tuple of 3 float, default (0, 0, 0)
        Standard deviations of the Gaussian noise on the measured ``x``, ``y``
        (m) and ``theta`` (rad), each in [0, inf).
    """

    pose: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        pose = _vector_in(self.pose, "pose", ("x", "y", "theta"), ("m", "m", "rad"),
                          what="a standard deviation")
        object.__setattr__(self, "pose", pose)


@_raises_scenario_error
@dataclass(frozen=True)
class SensorsSpec:
    """The robots' sensors (``[sensors]``): pose fixes, wheel odometry and a gyro.

    Written as ``pose = { rate = 10.0, std = [0.02, 0.02, 0.02] }``,
    ``odometry = { std = 0.02 }``, ``gyro = { std = 0.01, bias = 0.0 }``; with them the
    law runs on what ``[estimator]`` makes of the readings (:mod:`flatlab.sim.estimation`).

    Parameters
    ----------
    pose_rate : float, default 10.0
        Pose fixes per second, Hz, in (0, 1/dt].
    pose_std : tuple of 3 float, default (0.02, 0.02, 0.02)
        Standard deviations of the fixes' noise, m, m, rad, each in [0, inf)
        ((0, inf) with the EKF).
    odometry_std : float, default 0.02
        Relative standard deviation of each wheel encoder's reading, in [0, 1).
    gyro_std : float, default 0.01
        Standard deviation of the gyro's noise, rad/s, in [0, inf).
    gyro_bias : float, default 0.0
        The gyro's constant bias, rad/s, finite (not estimated).
    """

    pose_rate: float = 10.0
    pose_std: tuple[float, float, float] = (0.02, 0.02, 0.02)
    odometry_std: float = 0.02
    gyro_std: float = 0.01
    gyro_bias: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "pose_rate", _real(self.pose_rate, "pose.rate", lo=0.0,
                                                    unit="Hz"))
        object.__setattr__(self, "pose_std", _vector_in(
            self.pose_std, "pose.std", ("x", "y", "theta"), ("m", "m", "rad"),
            what="a standard deviation"))
        object.__setattr__(self, "odometry_std", _real(
            self.odometry_std, "odometry.std", lo=-1e-300, hi=1.0, unit="(relative)",
            interval="[0, 1)"))
        object.__setattr__(self, "gyro_std", _real(self.gyro_std, "gyro.std", lo=-1e-300,
                                                   unit="rad/s", interval="[0, inf)"))
        object.__setattr__(self, "gyro_bias", _real(self.gyro_bias, "gyro.bias", unit="rad/s"))


@_raises_scenario_error
@dataclass(frozen=True)
class EstimatorSpec:
    """What the law runs on (``[estimator]``), from the readings of ``[sensors]``.

    Parameters
    ----------
    kind : {"ekf", "none"}, default "ekf"
        ``"ekf"``: an extended Kalman filter of each robot's pose fusing odometry and
        gyro with the fixes; ``"none"``: the latest fix as it is, held between fixes.
    initial_std : tuple of 3 float, default (0.02, 0.02, 0.02)
        Standard deviations of the filter's start estimate around the true start pose,
        m, m, rad, each in (0, inf) (``P0``; unused by ``"none"``).
    """

    kind: str = "ekf"
    initial_std: tuple[float, float, float] = (0.02, 0.02, 0.02)

    def __post_init__(self) -> None:
        if self.kind == "ukf":
            _fail("kind", "'ukf' is not available yet; accepted: 'ekf' or 'none'")
        _choice(self.kind, "kind", ESTIMATORS)
        object.__setattr__(self, "initial_std", _vector_in(
            self.initial_std, "initial_std", ("x", "y", "theta"), ("m", "m", "rad"),
            positive=True, what="a standard deviation"))


@_raises_scenario_error
@dataclass(frozen=True)
class MonteCarloSpec:
    """A Monte Carlo sweep (``[monte_carlo]``): ``trials`` >= 1, integer ``seed``.

    ``chunk_size`` trials run as one vectorised batch; ``tolerance =
    [distance m, bearing rad]`` decides whether a trial kept the formation.

    Parameters
    ----------
    trials : int, default 1
        Number of perturbed trials, >= 1.
    seed : int, default 0
        >= 0; trial ``i`` draws from ``numpy.random.default_rng([seed, i])``.
    chunk_size : int, default 500
        Trials per vectorised batch, >= 1 (the results do not depend on it).
    tolerance : tuple of 2 float, default (0.01, 0.02)
        ``[distance m, bearing rad]``, each in (0, inf): a trial keeps the
        formation when every follower's final errors are within them.
    """

    trials: int = 1
    seed: int = 0
    chunk_size: int = 500
    tolerance: tuple[float, float] = (0.01, 0.02)

    def __post_init__(self) -> None:
        for key, lo in (("trials", 1), ("seed", 0), ("chunk_size", 1)):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int):
                _fail(key, f"must be an integer >= {lo}, got {_describe(value)}")
            if value < lo:
                _fail(key, f"must be an integer >= {lo}, got {value}")
        tol = _vector_in(self.tolerance, "tolerance", ("distance", "bearing"), ("m", "rad"),
                         positive=True)
        object.__setattr__(self, "tolerance", tol)


@dataclass(frozen=True)
class Scenario:
    """A complete, validated formation scenario.

    Parameters
    ----------
    duration : float
        Simulated time, s, in (0, inf).
    dt : float or None
        Integration step, s, in (0, duration]; ``None`` lets the simulator choose.
    leader : LeaderSpec
        The leader robot.
    followers : tuple of FollowerSpec, default ()
        The followers, in file order. Each follows the leader or another
        follower; chains are allowed, cycles are not.
    formation : FormationSpec, default FormationSpec()
        Formation geometry options.
    robot : RobotParams, default RobotParams()
        Physical parameters (shared by all robots).
    controller : ControllerSpec, default ControllerSpec()
        Controller options.
    plant : PlantSpec, default PlantSpec()
        What is simulated (kinematic or dynamic plant, actuation, delay).
    true_robot : RobotParams or None, default None
        The simulated robots' parameters (dynamic plant only); ``None``: the
        same as ``robot``.
    uncertainty : UncertaintySpec, default UncertaintySpec()
        Per-robot, per-trial relative errors of the true parameters (dynamic
        plant only).
    noise : NoiseSpec, default NoiseSpec()
        Pose measurement noise (dynamic plant only).
    sensors : SensorsSpec or None, default None
        Pose fixes, odometry and gyro the law's estimate is made from (``[sensors]``;
        dynamic and MuJoCo plants).
    estimator : EstimatorSpec or None, default None
        What the law runs on (``[estimator]``; needs ``sensors``).
    monte_carlo : MonteCarloSpec or None, default None
        A Monte Carlo sweep over the perturbations (dynamic plant only).
    settle : float, default 0.0
        Time simulated after the leader arrives, s, in [0, inf): the run lasts
        ``duration + settle``.
    source : str, default "<python>"
        Where the scenario came from (file path or ``"<string>"``).
    name : str or None, default None
        Optional short title.
    description : str, default ""
        Optional free text.
    output_dt : float or None, default None
        Time between recorded samples, s, a whole multiple of ``dt``; ``None``:
        :func:`flatlab.limits.output_every`'s default.

    Examples
    --------
    >>> g = GainSpec(x=(2, 1), y=(9, 6))
    >>> sc = Scenario(15.0, None, LeaderSpec(start=(0, 0), goal=(1.5, 0.5), gains=g),
    ...               (FollowerSpec("a", "leader", 0.5, 0.0, g),
    ...                FollowerSpec("b", "a", 0.5, 0.0, g)))
    >>> sc.robot_names, sc.topological_order(), sc.parent_indices
    (('leader', 'a', 'b'), (0, 1), (0, 1))
    """

    duration: float
    dt: float | None
    leader: LeaderSpec
    followers: tuple[FollowerSpec, ...] = ()
    formation: FormationSpec = field(default_factory=FormationSpec)
    robot: RobotParams = field(default_factory=RobotParams)
    controller: ControllerSpec = field(default_factory=ControllerSpec)
    plant: PlantSpec = field(default_factory=PlantSpec)
    true_robot: RobotParams | None = None
    uncertainty: UncertaintySpec = field(default_factory=UncertaintySpec)
    noise: NoiseSpec = field(default_factory=NoiseSpec)
    sensors: SensorsSpec | None = None
    estimator: EstimatorSpec | None = None
    monte_carlo: MonteCarloSpec | None = None
    settle: float = 0.0
    source: str = _PYTHON
    name: str | None = None
    description: str = ""
    output_dt: float | None = None

    def __post_init__(self) -> None:
        with _located(self.source, ""):
            self._validate_fields()
            self._validate_graph()
            _check_output_dt(self)

    def _validate_fields(self) -> None:
        duration = _real(self.duration, "duration", lo=0.0, unit="s")
        object.__setattr__(self, "duration", duration)
        if self.dt is not None:
            interval = f"(0, duration] = (0, {duration!r}]"
            dt = _real(
                self.dt, "dt", lo=0.0, hi=duration, hi_closed=True, unit="s", interval=interval
            )
            object.__setattr__(self, "dt", dt)
        _instance(self.leader, LeaderSpec, "leader")
        if isinstance(self.followers, (str, bytes, Mapping)) or not isinstance(
            self.followers, Sequence
        ):
            _fail(
                "followers", f"must be a sequence of FollowerSpec, got {_describe(self.followers)}"
            )
        object.__setattr__(self, "followers", tuple(self.followers))
        for i, f in enumerate(self.followers):
            _instance(f, FollowerSpec, f"followers[{i}]")
        _instance(self.formation, FormationSpec, "formation")
        _instance(self.robot, RobotParams, "robot")
        _instance(self.controller, ControllerSpec, "controller")
        settle = _real(self.settle, "settle", lo=-1e-300, unit="s", interval="[0, inf)")
        object.__setattr__(self, "settle", max(settle, 0.0))
        self._validate_robustness()
        _validate_laws(self)
        self._validate_limits()
        if self.name is not None and not isinstance(self.name, str):
            _fail("name", f"must be a string, got {_describe(self.name)}")
        if not isinstance(self.description, str):
            _fail("description", f"must be a string, got {_describe(self.description)}")

    def _validate_robustness(self) -> None:
        dynamic_only = {
            "true_robot": self.true_robot is not None,
            "uncertainty": self.uncertainty.active,
            "noise.pose": any(self.noise.pose),
            "sensors": self.sensors is not None,
            "estimator": self.estimator is not None,
            "plant.delay": self.plant.delay > 0,
            "monte_carlo": self.monte_carlo is not None,
            "controller.variant": self.controller.variant != "pd",
        }
        if self.plant.model == "kinematic":
            for key, used in dynamic_only.items():
                if used:
                    _fail(key, 'needs the dynamic plant: set [plant] model = "dynamic" '
                          '(the kinematic plant has no torques, friction or sensors to perturb)')
        dt = _DEFAULT_DT if self.dt is None else self.dt
        self._validate_sensing(dt)
        if 0 < self.plant.delay < dt / 2:
            _fail("plant.delay", f"must be 0 or at least dt/2 = {_fmt(dt / 2)} s "
                  "(delays are whole control periods of dt)")
        if self.plant.model == "mujoco":
            _check_mujoco_step(self.plant.mujoco, dt)
            _check_mujoco_total(self, dt)
        if self.plant.model == "kinematic":
            defaults = PlantSpec()
            for key in ("actuation", "omega_bandwidth", "wheel_pi"):
                if getattr(self.plant, key) != getattr(defaults, key):
                    _fail(f"plant.{key}", 'applies only to the dynamic plant: set [plant] '
                          'model = "dynamic" or remove the key')
        if self.controller.variant == "pid":
            gains = [("leader.gains", self.leader.gains)] + [
                (follower_key(f, i, "gains"), f.gains) for i, f in enumerate(self.followers)]
            for path, g in gains:
                for i, (axis, pair) in enumerate((("x", g.x), ("y", g.y))):
                    ki = self.controller.integral[i]
                    if not pair[1] * pair[0] > ki:
                        _fail(f"controller.integral[{i}]",
                              f"ki = {_fmt(ki)} makes the PID error dynamics of {path}.{axis} "
                              f"unstable (Hurwitz needs ki < rho1 * rho0 = "
                              f"{_fmt(pair[1] * pair[0])})")

    def _validate_sensing(self, dt: float) -> None:
        """``[sensors]`` and ``[estimator]`` against each other, ``[noise]`` and ``dt``."""
        sensors, est = self.sensors, self.estimator
        if sensors is None and est is None:
            return
        if sensors is None:
            _fail("estimator", "needs the readings of [sensors] (pose fixes, odometry, gyro): "
                  "add a [sensors] table, e.g. pose = { rate = 10.0, std = [0.02, 0.02, "
                  "0.02] }")
        _instance(sensors, SensorsSpec, "sensors")
        if est is not None:
            _instance(est, EstimatorSpec, "estimator")
        if any(self.noise.pose):
            _fail("noise.pose", "with [sensors] the pose fixes' noise is sensors.pose.std: "
                  "remove [noise] (or set pose = [0, 0, 0])")
        if sensors.pose_rate * dt > 1.0 + 1e-9:
            _fail("sensors.pose.rate", f"must be a number in (0, 1/dt = {_fmt(1.0 / dt)}] Hz "
                  f"(at most one fix per control period of dt = {_fmt(dt)} s), got "
                  f"{_fmt(sensors.pose_rate)}")
        if est is not None and est.kind == "ekf":
            for i, sd in enumerate(sensors.pose_std):
                if sd == 0:
                    _fail(f"sensors.pose.std[{i}]", "must be a standard deviation in (0, inf) "
                          "for estimator kind = 'ekf' (the filter divides by the fixes' "
                          "covariance), got 0")

    def _validate_limits(self) -> None:
        """Magnitudes that would overflow, and gains the sampled loop cannot follow at ``dt``."""
        from .limits import (
            MAX_COORDINATE,
            MAX_DURATION,
            error_loop_radius,
            first_order_radius,
            max_stable_dt,
            max_stable_gain,
        )

        for key in ("duration", "settle"):
            if getattr(self, key) > MAX_DURATION:
                _fail(key, f"must be at most {MAX_DURATION:g} s (about 11.6 days), "
                      f"got {_fmt(getattr(self, key))}")
        points = [("leader.start", self.leader.start), ("leader.goal", self.leader.goal),
                  ("leader.initial", self.leader.initial)]
        points += [(f"followers[{i}].initial", f.initial) for i, f in enumerate(self.followers)]
        for key, value in points:
            for j, v in enumerate((value or ())[:2]):
                if abs(v) > MAX_COORDINATE:
                    _fail(f"{key}[{j}]", f"must be within +-{MAX_COORDINATE:g} m, got {_fmt(v)}")
        for i, f in enumerate(self.followers):
            if f.distance > MAX_COORDINATE:
                _fail(f"followers[{i}].distance",
                      f"must be in (0, {MAX_COORDINATE:g}] m, got {_fmt(f.distance)}")
        run = self.duration + self.settle
        if self.plant.delay >= run:
            _fail("plant.delay", f"must be shorter than the run (duration + settle = "
                  f"{_fmt(run)} s), got {_fmt(self.plant.delay)}")
        if self.plant.model == "kinematic":
            dt = _DEFAULT_DT if self.formation.bearing_frame == "leader" else _FOLLOWER_FRAME_DT
        else:
            dt = _DEFAULT_DT
        if self.dt is None and self.duration < dt:
            _fail("duration", f"{_fmt(self.duration)} s is shorter than one step of the default "
                  f"dt = {_fmt(dt)} s (no dt is given); accepted: duration >= {_fmt(dt)} s, or "
                  f"a dt in (0, duration]")
        dt = dt if self.dt is None else self.dt
        model = self.plant.model
        nd = round(self.plant.delay / dt) if self.plant.delay else 0
        how = ("RK4 with the law in every stage" if model == "kinematic" else
               "the law sampled every dt and held" + (f", {nd} steps late" if nd else ""))
        gains = [("leader.gains", self.leader.gains)] + [
            (follower_key(f, i, "gains"), f.gains) for i, f in enumerate(self.followers)]
        for path, g in gains:
            for axis, (rho0, rho1) in (("x", g.x), ("y", g.y)):
                radius = error_loop_radius(rho0, rho1, dt, model, nd)
                if radius <= 1.0:  # < 1 for any Hurwitz pair at a small enough dt; == 1 is rounding
                    continue
                fast = max(abs(complex(-rho1 / 2, 0) + s * complex(rho1 * rho1 / 4 - rho0) ** 0.5)
                           for s in (1, -1))
                if nd and error_loop_radius(rho0, rho1, dt, model, 0) <= 1.0:
                    ok, bad = 0, nd  # bisection on whole steps: stable at ok, not at bad
                    while bad - ok > 1:
                        mid = (ok + bad) // 2
                        stable = error_loop_radius(rho0, rho1, dt, model, mid) <= 1.0
                        ok, bad = (mid, bad) if stable else (ok, mid)
                    _fail("plant.delay", f"{_fmt(self.plant.delay)} s ({nd} steps of dt = "
                          f"{_fmt(dt)} s) makes the sampled error loop of {path}.{axis} "
                          f"([rho0, rho1] = [{_fmt(rho0)}, {_fmt(rho1)}]) unstable: growth "
                          f"factor {_growth(radius)} > 1 per step; accepted: a delay of at most "
                          f"{_fmt(ok * dt)} s ({ok} steps) for these gains, or slower gains")
                bound = max_stable_dt(rho0, rho1, model, self.plant.delay)
                dt_src = "dt" if self.dt is not None else "dt (default)"
                _fail(f"{path}.{axis}", f"[rho0, rho1] = [{_fmt(rho0)}, {_fmt(rho1)}] with "
                      f"{dt_src} = {_fmt(dt)} s is numerically unstable: fastest error pole "
                      f"|s| = {fast:.3g} rad/s, |s| dt = {fast * dt:.3g}, growth factor "
                      f"{_growth(radius)} > 1 per step ({how}); accepted: dt < {bound:.3g} s for "
                      f"these gains, or slower gains")
        _check_law_rates(self, dt, model)
        if model != "kinematic" and self.plant.actuation == "computed_torque":
            a = self.plant.omega_bandwidth * dt
            if first_order_radius(a, nd) > 1.0:
                _fail("plant.omega_bandwidth",
                      f"{_fmt(self.plant.omega_bandwidth)} rad/s with dt = {_fmt(dt)} s"
                      + (f" and a {nd}-step delay" if nd else "") +
                      f" makes the sampled turn-rate loop unstable; accepted: omega_bandwidth "
                      f"* dt < {max_stable_gain(nd):.3g}")

    def _validate_graph(self) -> None:
        owner = {self.leader.name: "leader"}
        for i, f in enumerate(self.followers):
            if f.name in owner:
                _fail(
                    f"followers[{i}].name",
                    f"duplicate robot name {f.name!r} (already used by {owner[f.name]}); "
                    "robot names must be unique",
                )
            owner[f.name] = f"followers[{i}]"
        # (a leader named "leader" needs no renaming; replace() would also drop what
        # [formation.shape] notes on its followers, and re-validate each of them)
        rename = self.leader.name != _LEADER_ALIAS
        resolved = tuple(
            replace(f, leader=self.leader.name) if rename and f.leader == _LEADER_ALIAS else f
            for f in self.followers
        )
        object.__setattr__(self, "followers", resolved)
        names = self.robot_names
        for i, f in enumerate(resolved):
            if f.leader not in owner:
                hint = _did_you_mean(f.leader, names)
                _fail(
                    f"followers[{i}].leader",
                    f"unknown robot {f.leader!r}{hint} (accepted: the name of the leader or of "
                    f"another follower: {', '.join(map(repr, names))})",
                )
        _check_acyclic(self.leader.name, resolved)

    @property
    def robot_names(self) -> tuple[str, ...]:
        """Names of all robots: the leader first, then the followers in file order."""
        return (self.leader.name, *(f.name for f in self.followers))

    @property
    def parent_indices(self) -> tuple[int, ...]:
        """For each follower, the robot index (into :attr:`robot_names`) it follows."""
        index = {n: k for k, n in enumerate(self.robot_names)}
        return tuple(index[f.leader] for f in self.followers)

    def topological_order(self) -> tuple[int, ...]:
        """Follower indices ordered so each follower comes after the robot it follows.

        File order is kept wherever it already satisfies the constraint.

        Returns
        -------
        tuple of int
            A permutation of ``range(len(self.followers))``.
        """
        parents = self.parent_indices
        order: list[int] = []
        placed: set[int] = set()
        for i in range(len(parents)):
            pending = []  # i and its not-yet-placed ancestors, nearest first
            j = i
            while j >= 0 and j not in placed:  # j = -1 is the leader
                pending.append(j)
                j = parents[j] - 1
            placed.update(pending)
            order.extend(reversed(pending))
        return tuple(order)


# --------------------------------------------------------------------------- loading


def load_scenario(path: str | PathLike[str]) -> Scenario:
    """Read and validate a scenario TOML file.

    Parameters
    ----------
    path : str or path-like
        The ``.toml`` file.

    Returns
    -------
    Scenario
        The validated scenario, with ``source`` set to ``str(path)``.

    Raises
    ------
    ScenarioError
        If the file cannot be read, is not valid UTF-8 TOML, or any value is invalid.
    """
    source = str(path)
    raw = _read_bounded(path, source)
    if raw.startswith(_BOM):  # written by some Windows editors; TOML itself has no BOM
        raw = raw[len(_BOM):]
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ScenarioError(
            source, "", f"not UTF-8 text (invalid byte at offset {err.start}); TOML files are UTF-8"
        ) from None
    return loads_scenario(text, source)


def loads_scenario(text: str, source: str = "<string>") -> Scenario:
    """Parse and validate a scenario from TOML text.

    Parameters
    ----------
    text : str
        TOML document.
    source : str, default "<string>"
        As in :func:`parse_scenario`.

    Returns
    -------
    Scenario
        Validated, as :func:`parse_scenario` returns it.

    Raises
    ------
    ScenarioError
        On malformed TOML (the message includes the line number) or invalid values.
    """
    if len(text) > MAX_FILE_BYTES:
        raise ScenarioError(source, "", f"the scenario text has {len(text)} characters, more than "
                            f"the limit of {MAX_FILE_BYTES} ({MAX_FILE_BYTES >> 20} MiB)")
    text = text.removeprefix("\ufeff")
    try:
        data = tomllib.loads(text)
    except RecursionError:
        raise ScenarioError(source, "", f"arrays or inline tables nested too deeply for the TOML "
                            f"parser; scenarios nest at most {MAX_NESTING} levels") from None
    except tomllib.TOMLDecodeError as err:
        msg = str(err)
        match = re.search(r"line (\d+)", msg)
        line = int(match.group(1)) if match else None
        raise ScenarioError(source, "", f"malformed TOML: {msg}", line=line) from None
    _check_depth(data, source)
    return parse_scenario(data, source)


def parse_scenario(data: Mapping[str, Any], source: str = "<string>") -> Scenario:
    """Validate a scenario given as nested mappings (e.g. the output of ``tomllib``).

    Parameters
    ----------
    data : Mapping
        Top-level table.
    source : str, default "<string>"
        Name used in error messages and stored as :attr:`Scenario.source`.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        Naming the key path of the first invalid value and what is accepted.
    """
    with _located(source, ""):
        top = _table(data, "", _TOP_KEYS)
        leader = _parse_leader(top["leader"], top.get("duration"))
        followers = _parse_followers(top.get("followers", []), leader.name)
        followers, formation = _with_shape(top, leader, followers)  # [formation.shape]
        formation = _parse_simple(formation, "formation", FormationSpec)
        controller = _parse_controller(top.get("controller", {}))
        robot = _parse_robot(top.get("robot", {}))
        plant = _parse_plant(top.get("plant", {}))
        # The real robot is the nominal [robot] with what [true_robot] changes.
        true_robot = (_parse_robot(top["true_robot"], "true_robot", base=robot)
                      if "true_robot" in top else None)
        uncertainty = _parse_simple(top.get("uncertainty", {}), "uncertainty", UncertaintySpec)
        noise = _parse_simple(top.get("noise", {}), "noise", NoiseSpec)
        sensors = _parse_sensors(top["sensors"]) if "sensors" in top else None
        estimator = (_parse_simple(top["estimator"], "estimator", EstimatorSpec)
                     if "estimator" in top else None)
        monte_carlo = (_parse_simple(top["monte_carlo"], "monte_carlo", MonteCarloSpec)
                       if "monte_carlo" in top else None)
    return Scenario(
        duration=top["duration"],
        dt=top.get("dt"),
        settle=top.get("settle", 0.0),
        leader=leader,
        followers=followers,
        formation=formation,
        robot=robot,
        controller=controller,
        plant=plant,
        true_robot=true_robot,
        uncertainty=uncertainty,
        noise=noise,
        sensors=sensors,
        estimator=estimator,
        monte_carlo=monte_carlo,
        source=source,
        name=top.get("name"),
        description=top.get("description", ""),
        output_dt=top.get("output_dt"),
    )


# --------------------------------------------------------------------------- table schemas
# Each schema maps a key to (required, description); the description is shown when
# the key is missing and lists what is accepted.

_Schema = Mapping[str, tuple[bool, str]]

_TOP_KEYS: _Schema = {
    "duration": (True, "simulated time, a number in (0, inf) s"),
    "dt": (False, "integration step, a number in (0, duration] s"),
    "output_dt": (False, "time between recorded samples, a whole multiple of dt in s"),
    "settle": (False, "time simulated after the leader arrives, a number in [0, inf) s"),
    "name": (False, "a string"),
    "description": (False, "a string"),
    "leader": (True, "the [leader] table"),
    "followers": (False, "an array of tables [[followers]]"),
    "formation": (False, "the [formation] table"),
    "controller": (False, "the [controller] table"),
    "robot": (False, "the [robot] table"),
    "plant": (False, "the [plant] table"),
    "true_robot": (False, "the [true_robot] table (same keys as [robot])"),
    "uncertainty": (False, "the [uncertainty] table"),
    "noise": (False, "the [noise] table"),
    "sensors": (False, "the [sensors] table (pose fixes, odometry, gyro)"),
    "estimator": (False, "the [estimator] table (what the law runs on)"),
    "monte_carlo": (False, "the [monte_carlo] table"),
}
_GAIN_TEXT = "a table { x = [rho0, rho1], y = [rho0, rho1] } with all gains > 0"
_POSE_TEXT = "an array of 3 numbers [x, y, theta] in m, m, rad, theta in [-pi, pi]"
_LEADER_KEYS: _Schema = {
    "name": (False, "a non-empty string"),
    "path": (False, "one of 'rest_to_rest' (default), 'waypoints', 'circle', 'lemniscate'"),
    "start": (False, "an array of 2 numbers [x, y] in m"),
    "goal": (False, "an array of 2 numbers [x, y] in m"),
    "gains": (True, _GAIN_TEXT),
    "initial": (False, _POSE_TEXT),
    "start_heading": (False, "a number in [-pi, pi] rad (heading when leaving start at rest)"),
    "goal_heading": (False, "a number in [-pi, pi] rad (heading when arriving at goal at rest)"),
    "points": (False, "an array of at least 2 points [x, y] in m"),
    "times": (False, "one time per point in s, strictly increasing from 0 to duration"),
    "stop_at": (False, "an array of interior point indices where the leader rests"),
    "center": (False, "an array of 2 numbers [x, y] in m"),
    "radius": (False, "a number in (0, inf) m"),
    "size": (False, "a number in (0, inf) m (half-width along x)"),
    "laps": (False, "a number in (0, inf)"),
    "start_angle": (False, "a number in [-pi, pi] rad (where on the circle the path starts)"),
    "direction": (False, "'ccw' or 'cw'"),
}
_FOLLOWER_KEYS: _Schema = {
    "name": (True, "a non-empty string, unique among the robots"),
    "leader": (False, "the name of the robot followed (default the leader)"),
    "distance": (True, "l_ref, a number in (0, inf) m"),
    "bearing": (True, "phi_ref, a number in [-pi, pi] rad"),
    "gains": (True, _GAIN_TEXT),
    "initial": (False, _POSE_TEXT),
}
_GAINS_KEYS: _Schema = {
    "x": (True, "[rho0, rho1] for the x output, both > 0"),
    "y": (True, "[rho0, rho1] for the y output, both > 0"),
}
_FORMATION_KEYS: _Schema = {
    "bearing_frame": (False, f"one of {', '.join(map(repr, BEARING_FRAMES))}"),
    "shape": (False, "the [formation.shape] table (generated followers)"),
    "reference": (False, f"one of {', '.join(map(repr, REFERENCES))}"),
    "follower_law": (False, f"one of {', '.join(map(repr, FOLLOWER_LAWS))}"),
}
_CONTROLLER_KEYS: _Schema = {
    "v_floor": (False, "a number in (0, inf) m/s"),
    "omega_max": (False, "a number in (0, inf] rad/s"),
    "saturate_wheels": (False, "a boolean"),
    "rest_feedforward": (False, "a boolean"),
    "variant": (False, f"one of {', '.join(map(repr, VARIANTS))}"),
    "integral": (False, "[ki_x, ki_y], numbers in (0, inf) 1/s^3"),
    "integral_limit": (False, "a number in (0, inf] m s"),
    "law": (False, "the tracking law, one of 'flatness', 'kanayama', 'linearized', 'dfl_qp', "
            "a plug-in's entry point (group flatlab.laws) or 'package.module:Class'"),
    **{name: (False, f"the [controller.{name}] table of that law's gains")
       for name in ("kanayama", "linearized", "dfl_qp", "desai")},
}
_PLANT_KEYS: _Schema = {
    "model": (False, f"one of {', '.join(map(repr, PLANT_MODELS))}, a plug-in's entry point "
              "(group flatlab.plants) or 'package.module:Class'"),
    "actuation": (False, f"one of {', '.join(map(repr, ACTUATIONS))}"),
    "omega_bandwidth": (False, "a number in (0, inf) rad/s"),
    "wheel_pi": (False, "[kp, ki], numbers in [0, inf)"),
    "delay": (False, "a number in [0, inf) s"),
    "mujoco": (False, "the [plant.mujoco] table (model = 'mujoco' only)"),
}
_UNCERTAINTY_KEYS: _Schema = {
    **{k: (False, "a relative spread in [0, 1)") for k in PERTURBABLE},
    "distribution": (False, f"one of {', '.join(map(repr, DISTRIBUTIONS))}"),
}
_NOISE_KEYS: _Schema = {"pose": (False, "[sx, sy, stheta] standard deviations in m, m, rad")}
_SENSORS_KEYS: _Schema = {
    "pose": (False, "a table { rate = Hz, std = [sx, sy, stheta] } of absolute pose fixes"),
    "odometry": (False, "a table { std = relative noise of the wheel encoders }"),
    "gyro": (False, "a table { std = rad/s, bias = rad/s }"),
}
_SENSOR_PARTS: dict[str, _Schema] = {
    "pose": {"rate": (False, "fixes per second, a number in (0, 1/dt] Hz"),
             "std": (False, "[sx, sy, stheta] standard deviations in m, m, rad")},
    "odometry": {"std": (False, "relative noise of each wheel reading, a number in [0, 1)")},
    "gyro": {"std": (False, "a standard deviation in [0, inf) rad/s"),
             "bias": (False, "a constant bias in rad/s")},
}
_ESTIMATOR_KEYS: _Schema = {
    "kind": (False, "'ekf' (default) or 'none'"),
    "initial_std": (False, "[sx, sy, stheta] of the filter's start estimate, each > 0"),
}
_MONTE_CARLO_KEYS: _Schema = {
    "trials": (False, "an integer >= 1"),
    "seed": (False, "an integer >= 0"),
    "chunk_size": (False, "an integer >= 1"),
    "tolerance": (False, "[distance m, bearing rad], numbers > 0"),
}
_ROBOT_TEXT: Mapping[str, str] = getattr(RobotParams, "_DESCRIPTIONS", {})
_ROBOT_KEYS: _Schema = {
    f.name: (False, _ROBOT_TEXT.get(f.name, "a number")) for f in fields(RobotParams)
}
_SIMPLE_SCHEMAS: dict[type, _Schema] = {
    FormationSpec: _FORMATION_KEYS,
    ControllerSpec: _CONTROLLER_KEYS,
    PlantSpec: _PLANT_KEYS,
    UncertaintySpec: _UNCERTAINTY_KEYS,
    NoiseSpec: _NOISE_KEYS,
    EstimatorSpec: _ESTIMATOR_KEYS,
    MonteCarloSpec: _MONTE_CARLO_KEYS,
}


def _parse_leader(data: Any, duration: Any = None) -> LeaderSpec:
    table = _table(data, "leader", _LEADER_KEYS)
    kwargs = dict(table)
    kwargs["gains"] = _parse_gains(table["gains"], "leader.gains")
    with _located(None, "leader"):
        spec = LeaderSpec(**kwargs)
        if _is_real(duration) and math.isfinite(duration) and duration > 0:
            if spec.times is not None and not math.isclose(spec.times[-1], duration,
                                                           rel_tol=1e-12, abs_tol=1e-12):
                _fail(f"times[{len(spec.times) - 1}]", f"must equal duration = "
                                                     f"{_fmt(float(duration))} s, got "
                                                     f"{_fmt(spec.times[-1])}")
            try:
                spec.trajectory(float(duration))
            except ValueError as err:  # what the planner itself rejects
                _fail(getattr(err, "key", "path"), f"cannot be planned: {err}")
        return spec


def _parse_followers(data: Any, leader_name: str) -> tuple[FollowerSpec, ...]:
    if isinstance(data, Mapping):
        _fail("followers", "must be an array of tables ([[followers]] sections), got a table")
    if not isinstance(data, list):
        _fail("followers", f"must be an array of tables ([[followers]]), got {_describe(data)}")
    followers = []
    for i, item in enumerate(data):
        path = f"followers[{i}]"
        table = _table(item, path, _FOLLOWER_KEYS)
        kwargs = {"leader": leader_name, **table}
        kwargs["gains"] = _parse_gains(table["gains"], f"{path}.gains")
        with _located(None, path):
            followers.append(FollowerSpec(**kwargs))
    return tuple(followers)


def _parse_gains(data: Any, path: str) -> GainSpec:
    table = _table(data, path, _GAINS_KEYS)
    with _located(None, path):
        return GainSpec(**table)


def _parse_simple(data: Any, path: str, cls: type) -> Any:
    table = _table(data, path, _SIMPLE_SCHEMAS[cls])
    with _located(None, path):
        return cls(**table)


def _parse_sensors(data: Any) -> SensorsSpec:
    """``[sensors]``: its three sub-tables flattened into :class:`SensorsSpec`."""
    table = _table(data, "sensors", _SENSORS_KEYS)
    fields = {}
    for part, schema in _SENSOR_PARTS.items():
        sub = _table(table.get(part, {}), f"sensors.{part}", schema)
        fields |= {f"{part}_{key}": value for key, value in sub.items()}
    with _located(None, "sensors"):
        return SensorsSpec(**fields)


def _parse_robot(data: Any, path: str = "robot", base: RobotParams | None = None) -> RobotParams:
    table = _table(data, path, _ROBOT_KEYS)
    for key, value in table.items():
        if not _is_real(value):
            desc = _ROBOT_KEYS[key][1]
            _fail(f"{path}.{key}", f"must be a number ({desc}), got {_describe(value)}")
        try:
            RobotParams(**{key: value})
        except ValueError as err:
            _fail(f"{path}.{key}", _robot_message(str(err)))
    return RobotParams(**table) if base is None else replace(base, **table)


def _robot_message(text: str) -> str:
    """Reword RobotParams' ``"RobotParams.r (wheel radius, m) must be ..."`` for a key path."""
    match = re.fullmatch(
        r"RobotParams\.\w+ \((?P<desc>[^)]*)\) must be (?P<rule>.*), got (?P<got>.*)", text
    )
    if match is None:
        return text
    return f"must be {match['rule']} ({match['desc']}), got {match['got']}"


# --------------------------------------------------------------------------- helpers


def _fail(key: str, message: str) -> NoReturn:
    raise ScenarioError(_PYTHON, key, message)


@contextmanager
def _located(source: str | None, prefix: str) -> Iterator[None]:
    """Re-raise ScenarioErrors from the block under ``prefix`` (and ``source`` if given)."""
    try:
        yield
    except ScenarioError as err:
        raise err.relocated(err.source if source is None else source, prefix) from None


def _describe(value: Any) -> str:
    """Describe a value the way a TOML author would recognise it."""
    if isinstance(value, bool):
        return f"boolean {str(value).lower()}"
    if isinstance(value, str):
        return f"string {value!r}"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        return repr(float(value))
    if isinstance(value, Mapping):
        return "a table"
    if isinstance(value, (list, tuple)):
        return f"an array of {len(value)} item{'s' if len(value) != 1 else ''}"
    if value is None:
        return "nothing (None)"
    return f"{type(value).__name__} {value!r}"


def _did_you_mean(word: str, options: Sequence[str]) -> str:
    """Return ``"; did you mean 'x'?"`` for the closest option, or ``""``."""
    match = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return f"; did you mean {match[0]!r}?" if match else ""


def _table(data: Any, path: str, schema: _Schema) -> Mapping[str, Any]:
    """Check that ``data`` is a table with no unknown and no missing keys."""
    if not isinstance(data, Mapping):
        where = f"[{path}]" if path else "a TOML document"
        _fail(path, f"must be a table ({where}), got {_describe(data)}")
    for key in data:
        if key not in schema:
            hint = _did_you_mean(str(key), tuple(schema))
            accepted = ", ".join(schema)
            _fail(join_key(path, str(key)), f"unknown key{hint} (accepted keys: {accepted})")
    for key, (required, text) in schema.items():
        if required and key not in data:
            _fail(join_key(path, key), f"missing required key ({text})")
    return data


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _fmt(x: float) -> str:
    return {math.inf: "inf", -math.inf: "-inf"}.get(x, f"{x:g}")


def _real(
    value: Any,
    key: str,
    *,
    lo: float = -math.inf,
    hi: float = math.inf,
    hi_closed: bool = False,
    unit: str,
    interval: str | None = None,
) -> float:
    """Return ``value`` as a float if it is a real number in ``(lo, hi)``.

    ``hi_closed`` also accepts ``hi`` itself (with ``hi = inf`` this is how ``inf``
    is allowed); ``interval`` overrides how the range is shown in messages.
    Booleans, strings and other non-finite values are rejected.
    """
    if interval is None and (lo != -math.inf or hi != math.inf):
        interval = f"({_fmt(lo)}, {_fmt(hi)}{']' if hi_closed else ')'}"
    accepted = f"number in {interval} {unit}" if interval else f"number in {unit}"
    if not _is_real(value):
        _fail(key, f"must be a {accepted}, got {_describe(value)}")
    x = float(value)
    if math.isnan(x) or (math.isinf(x) and not (hi_closed and x == hi)):
        _fail(key, f"must be a finite {accepted}, got {_fmt(x) if math.isinf(x) else 'nan'}")
    if not (lo < x < hi or (hi_closed and x == hi)):
        _fail(key, f"must be a {accepted}, got {_describe(value)}")
    return x


def _within(x: float, key: str, limit: float, unit: str, why: str) -> float:
    """``x`` if ``|x| <= limit``; else the error naming ``key`` and the range."""
    if abs(x) > limit:
        _fail(key, f"must be within +-{limit:g} {unit} ({why}), got {_fmt(x)}")
    return x


def _angle(value: Any, key: str) -> float:
    """A direction (a heading, a bearing, a place on a circle) in [-pi, pi] rad.

    Up to :data:`flatlab.limits.ANGLE_SLACK` beyond is accepted (pi written as 3.1416);
    a larger value is refused with a hint, since it is most often degrees typed by
    mistake. The value is kept as given (not wrapped).
    """
    from .limits import ANGLE_SLACK

    x = _real(value, key, unit="rad")
    if abs(x) > math.pi + ANGLE_SLACK:
        _fail(key, f"{_fmt(x)} is outside [-pi, pi] rad; {_radians_hint(x)}")
    return x


def _radians_hint(x: float) -> str:
    """What an angle ``x`` outside [-pi, pi] probably meant: degrees, or a direction to wrap."""
    from .limits import MAX_ANGLE

    wrapped = f"{_fmt(x)} rad wrapped into [-pi, pi] is {math.remainder(x, math.tau):.4f} rad"
    if abs(x) <= 360:
        return (f"angles are in radians ({_fmt(x)} degrees is {math.radians(x):.4f} rad; "
                f"{wrapped})")
    if abs(x) <= MAX_ANGLE:
        return f"angles are in radians ({wrapped})"
    return "angles are in radians; give the direction within [-pi, pi]"


def _coordinate_pair(value: Any, key: str) -> tuple[float, float]:
    """``[x, y]`` within +-MAX_COORDINATE m."""
    from .limits import MAX_COORDINATE

    xy = _vector(value, key, ("x", "y"), ("m", "m"))
    for j, v in enumerate(xy):
        _within(v, f"{key}[{j}]", MAX_COORDINATE, "m", "a coordinate")
    return xy


def _vector(value: Any, key: str, labels: Sequence[str], units: Sequence[str]) -> tuple[float, ...]:
    """Return an array of ``len(labels)`` finite numbers as a tuple of floats."""
    n = len(labels)
    unit = units[0] if len(set(units)) == 1 else ", ".join(units)
    accepted = f"an array of {n} numbers [{', '.join(labels)}] in {unit}"
    if isinstance(value, (str, bytes, Mapping)) or not hasattr(value, "__len__"):
        _fail(key, f"must be {accepted}, got {_describe(value)}")
    items = list(value)
    if len(items) != n:
        _fail(key, f"must be {accepted}, got {_describe(items)}")
    return tuple(
        _real(v, f"{key}[{i}]", unit=f"{units[i]} ({labels[i]})") for i, v in enumerate(items)
    )


def _vector_in(value: Any, key: str, labels: Sequence[str], units: Sequence[str], *,
               positive: bool = False, what: str = "a number") -> tuple[float, ...]:
    """:func:`_vector` with every entry in [0, inf), or (0, inf) when ``positive``."""
    vec = _vector(value, key, labels, units)
    for i, v in enumerate(vec):
        if v < 0 or (positive and v == 0):
            _fail(f"{key}[{i}]", f"must be {what} in {'(0' if positive else '[0'}, inf), "
                                 f"got {_fmt(v)}")
    return vec


def _pose(value: Any, key: str) -> tuple[float, float, float] | None:
    """``[x, y, theta]``: ``theta`` a heading in [-pi, pi] rad (:func:`_angle`)."""
    if value is None:
        return None
    pose = _vector(value, key, ("x", "y", "theta"), ("m", "m", "rad"))
    _angle(pose[2], f"{key}[2]")
    return pose


def _name(value: Any, key: str) -> str:
    """A robot name: non-empty, at most MAX_NAME characters, no control characters."""
    from .errors import control_characters
    from .limits import MAX_NAME

    if not isinstance(value, str) or not value.strip():
        _fail(key, f"must be a non-empty string, got {_describe(value)}")
    if len(value) > MAX_NAME:
        _fail(key, f"must be a name of at most {MAX_NAME} characters, got {len(value)} "
                   f"characters ({value[:20]!r}...)")
    bad = control_characters(value)
    if bad:
        _fail(key, f"must hold no control characters (newlines, tabs, NUL, ...), got "
                   f"{value!r} with {value[bad[0]]!r} at position {bad[0]}")
    return value


def _choice(value: Any, key: str, options: Sequence[str]) -> str:
    if not isinstance(value, str) or value not in options:
        hint = _did_you_mean(value, options) if isinstance(value, str) else ""
        _fail(
            key,
            f"must be one of {', '.join(map(repr, options))}, got {_describe(value)}{hint}",
        )
    return value


def _boolean(value: Any, key: str) -> bool:
    if not isinstance(value, bool):
        _fail(key, f"must be a boolean (true or false), got {_describe(value)}")
    return value


def _instance(value: Any, cls: type, key: str) -> None:
    if not isinstance(value, cls):
        _fail(key, f"must be a {cls.__name__}, got {_describe(value)}")


def _check_hurwitz(pair: tuple[float, ...], key: str) -> None:
    """Raise unless ``s^2 + rho1 s + rho0`` is Hurwitz (``rho0 > 0`` and ``rho1 > 0``)."""
    rho0, rho1 = pair
    if rho0 > 0 and rho1 > 0:
        return
    disc = complex(rho1 * rho1 - 4.0 * rho0) ** 0.5
    poles = ((-rho1 + disc) / 2.0, (-rho1 - disc) / 2.0)
    shown = ", ".join(_fmt_pole(p) for p in poles)
    if rho0 == 0 and rho1 == 0:
        verdict = "unstable (double pole at s = 0: the error grows linearly)"
    elif rho0 < 0 or rho1 < 0:
        verdict = f"unstable (a pole in the right half-plane: s = {shown})"
    elif rho1 == 0:
        verdict = f"marginally stable (poles on the imaginary axis: s = {shown})"
    else:
        verdict = "marginally stable (a pole at s = 0: a constant error never decays)"
    _fail(
        key,
        f"[rho0, rho1] = [{rho0!r}, {rho1!r}] is {verdict}; accepted: rho0 > 0 and rho1 > 0 "
        "(Hurwitz: both poles of s^2 + rho1 s + rho0 in the open left half-plane)",
    )


def _growth(radius: float) -> str:
    """A growth factor just above 1 with enough digits to show it is above 1."""
    return f"{radius:.6f}" if radius < 1.01 else f"{radius:.3g}"


def _fmt_pole(p: complex) -> str:
    re_, im = round(p.real, 3) + 0.0, round(p.imag, 3) + 0.0
    if im == 0:
        return f"{re_:g}"
    return f"{re_:g}{im:+g}j"


def _check_acyclic(leader_name: str, followers: Sequence[FollowerSpec]) -> None:
    """Raise if following the ``leader`` links from some follower never reaches the leader."""
    index = {f.name: i for i, f in enumerate(followers)}
    done: set[str] = set()
    for f in followers:
        chain: list[str] = []
        name = f.name
        while name != leader_name and name not in done and name not in chain:
            chain.append(name)
            name = followers[index[name]].leader
        if name in chain:
            cycle = chain[chain.index(name) :] + [name]
            first = min(index[n] for n in cycle)
            _fail(
                f"followers[{first}].leader",
                f"cyclic leader chain {' -> '.join(cycle)}; every chain of leader references "
                f"must end at the leader robot {leader_name!r}",
            )
        done.update(chain)


# --------------------------------------------------------------------------- [plant.mujoco]

_MUJOCO_KEYS: _Schema = {
    "timestep": (False, "MuJoCo's step, a number in (0, 0.01] s that divides dt"),
    "friction": (False, "[sliding, torsional, rolling] wheel-ground friction"),
    "caster": (False, "one of 'ball', 'slider'"),
    "collisions": (False, "a boolean: robots push each other"),
    "wheel_mass": (False, "mass of each wheel, a number in (0, inf) kg"),
}


def _parse_plant(data: Any) -> PlantSpec:
    """The ``[plant]`` table, with its ``[plant.mujoco]`` sub-table."""
    table = dict(_table(data, "plant", _PLANT_KEYS))
    if "mujoco" in table:
        if table.get("model") != "mujoco":
            _fail("plant.mujoco", "applies only to the MuJoCo plant: set [plant] model = "
                  "\"mujoco\" or remove the table")
        table["mujoco"] = _parse_mujoco(table["mujoco"])
    with _located(None, "plant"):
        return PlantSpec(**table)


def _parse_mujoco(data: Any):
    """``[plant.mujoco]`` as :class:`flatlab.sim.mujoco.MujocoOptions` (errors name the key)."""
    from .sim.mujoco import MujocoOptions

    table = _table(data, "plant.mujoco", _MUJOCO_KEYS)
    try:
        return MujocoOptions(**table)
    except ValueError as err:
        key, _, message = str(err).partition(": ")
        _fail(key, message)


def _mujoco_options(model: str, options: Any):
    """``PlantSpec.mujoco``: the options of the MuJoCo plant (defaults), ``None`` otherwise."""
    if model != "mujoco":
        if options is not None:
            _fail("mujoco", 'applies only to the MuJoCo plant: set [plant] model = "mujoco"')
        return None
    from .sim.mujoco import MujocoOptions, MujocoUnavailable, require_mujoco

    try:
        require_mujoco()
    except MujocoUnavailable as err:
        _fail("model", f"'mujoco': {err}")
    if options is None:
        return MujocoOptions()
    if not isinstance(options, MujocoOptions):
        _fail("mujoco", f"must be a MujocoOptions, got {_describe(options)}")
    return options


def _check_mujoco_step(options, dt: float) -> None:
    """MuJoCo's step must divide the control period ``dt``, in at most MAX_SUBSTEPS steps."""
    from .sim.mujoco import MAX_SUBSTEPS

    n = dt / options.timestep
    if n > MAX_SUBSTEPS * (1 + 1e-9):
        _fail("plant.mujoco.timestep", f"{_fmt(options.timestep)} s makes {n:.4g} MuJoCo steps "
              f"per control period dt = {_fmt(dt)} s, more than {MAX_SUBSTEPS}; accepted: a "
              f"timestep of at least dt / {MAX_SUBSTEPS} = {_fmt(dt / MAX_SUBSTEPS)} s, or a "
              f"smaller dt")
    if options.timestep > dt or abs(n - round(n)) > 1e-6 * n:
        _fail("plant.mujoco.timestep", f"must divide the control period dt = {_fmt(dt)} s into "
              f"whole MuJoCo steps (accepted: dt / n for an integer n >= 1, e.g. "
              f"{_fmt(dt / max(1, math.ceil(n)))} s), got {_fmt(options.timestep)}")


def _check_mujoco_total(sc, dt: float) -> None:
    """Refuse a MuJoCo run of more than ``MAX_MUJOCO_ROBOT_STEPS`` robot-steps in all.

    One MuJoCo model holds every robot of a run (and of a Monte Carlo chunk), so a step
    costs in proportion to the robots in it: the run's cost is robots x runs (the nominal
    run and each trial) x MuJoCo steps per robot (the settling, then ``round(dt /
    timestep)`` per control period of ``duration + settle``).
    """
    from .limits import MAX_MUJOCO_ROBOT_STEPS, MUJOCO_ROBOT_STEP_SECONDS
    from .sim.mujoco import SETTLE_TIME

    ts = sc.plant.mujoco.timestep
    robots = 1 + len(sc.followers)
    runs = 1 + (sc.monte_carlo.trials if sc.monte_carlo is not None else 0)
    per_period = max(1, round(dt / ts))
    settling = max(1, round(SETTLE_TIME / ts))
    periods = math.ceil((sc.duration + sc.settle) / dt - 1e-9)  # dt >= timestep >= 1e-5 s
    total = float(robots) * runs * (settling + float(periods) * per_period)
    if total <= MAX_MUJOCO_ROBOT_STEPS:
        return
    keys = "duration, plant.mujoco.timestep" + (", monte_carlo.trials" if runs > 1 else "")
    who = f"{robots} robots x {runs} runs (the nominal run and monte_carlo.trials)" if runs > 1 \
        else f"{robots} robots"
    room = MAX_MUJOCO_ROBOT_STEPS / (robots * runs) - settling  # steps per robot left to run
    longest = math.floor(room / per_period) * dt - sc.settle
    if longest > 0:
        fix = (f"a duration of at most {longest:.6g} s at this timestep and dt"
               + (f" (with settle = {_fmt(sc.settle)} s)" if sc.settle else "")
               + ", or a larger timestep" + (", fewer trials" if runs > 1 else "")
               + " or fewer robots")
    else:
        fix = ("no duration fits at this timestep: use a larger timestep"
               + (", fewer trials" if runs > 1 else "") + " or fewer robots")
    hours = MAX_MUJOCO_ROBOT_STEPS * MUJOCO_ROBOT_STEP_SECONDS / 3600
    _fail(keys, f"{who} x {_fmt(settling + float(periods) * per_period)} MuJoCo steps each "
          f"(duration + settle = {_fmt(sc.duration + sc.settle)} s at timestep = {_fmt(ts)} s) "
          f"make {total:.3g} robot-steps, more than {MAX_MUJOCO_ROBOT_STEPS:.3g} (about "
          f"{hours:.0f} hours at {MUJOCO_ROBOT_STEP_SECONDS * 1e6:g} us per robot-step); "
          f"accepted: {fix}")


# --------------------------------------------------------------------------- tracking laws


def _law_tables() -> tuple[str, ...]:
    """Names a ``[controller.NAME]`` gains table may have: the registered laws and desai."""
    from .sim.parts import law_names

    return (*law_names(), "desai")


def _parse_controller(data: Any) -> ControllerSpec:
    """``[controller]`` with the gains tables ``[controller.NAME]`` of its laws."""
    if not isinstance(data, Mapping):
        return _parse_simple(data, "controller", ControllerSpec)
    names = _law_tables()
    law = data.get("law")
    if isinstance(law, str) and law not in names:  # a plug-in's gains: [controller."pkg.mod:Cls"]
        names = (*names, law)
    for key, value in data.items():
        if key in names and not isinstance(value, Mapping):
            _fail(f"controller.{key}", f"must be a table ([controller.{key}]) of the law's "
                  f"gains, got {_describe(value)}")
    tables = {k: v for k, v in data.items() if k in names}
    rest = {k: v for k, v in data.items() if k not in tables}
    spec = _parse_simple(rest, "controller", ControllerSpec)
    for key in tables:
        if key not in ("desai", spec.law):
            _fail(f"controller.{key}", f"gains of law {key!r}, but controller.law is "
                  f"{spec.law!r}: set law = {key!r} or remove the table")
    with _located(None, "controller"):
        return replace(spec, law_options=dict(tables.get(spec.law, {})),
                       desai_options=dict(tables.get("desai", {})))


def _check_law_options(spec: ControllerSpec) -> None:
    """``controller.law`` is registered and takes the gains given (``controller.NAME.KEY``)."""
    from .laws import DesaiLaw, LawOptionError, read_options
    from .sim.parts import law_names, lookup

    try:
        law_class = lookup("law", spec.law)  # a registered law, or a plug-in loaded now
    except ValueError as exc:
        if not isinstance(spec.law, str) or ":" not in spec.law:
            _choice(spec.law, "law", law_names())  # a misspelt name: the list and a suggestion
        _fail("law", str(exc))
    for label, opts, cls in ((spec.law, spec.law_options, law_class),
                             ("desai", spec.desai_options, DesaiLaw)):
        if not isinstance(opts, Mapping):
            _fail(label, f"must be a table of the law's gains, got {_describe(opts)}")
        if not opts:
            continue
        accepted = getattr(cls, "OPTIONS", None)
        if not accepted:
            _fail(label, f"law {label!r} takes no gains table (remove [controller.{label}])")
        try:
            clean = read_options(label, opts, accepted)
        except LawOptionError as err:
            _fail(f"{label}.{err.key}", err.message)
        object.__setattr__(spec, "law_options" if label == spec.law else "desai_options",
                           clean)


#: Laws whose input is the flat-space ``delta``, to which ``variant = "pid"`` adds its term.
_FLAT_SPACE_LAWS = ("flatness", "dfl_qp")


#: How each baseline-law option sets a rate of its error loop (1/s): directly, times the
#: reference speed (1/m), or its square root times the speed (1/m^2).
_RATE_OPTIONS = {"kx": 0, "kv": 0, "a1": 0, "a2": 0, "ktheta": 1, "ky": 2, "g": 2}


def _check_law_rates(sc: Scenario, dt: float, model: str) -> None:
    """Each rate gain of the baseline laws, written or default, against the step ``dt``.

    Each of these gains is the rate ``k`` of a first-order mode ``e' = -k e`` of its law's
    error loop (Kanayama's ``k_x``, the speed loops' ``k_v``, Desai's ``a_1``, ``a_2``) or
    sets one with the reference speed ``V`` (``k_theta V``, ``sqrt(k_y) V``, ``sqrt(g) V``).
    Such a mode decays under RK4 only while ``k dt < 2.785`` (the real-axis end of RK4's
    stability region) and, sampled and held, while ``k dt < 2``: a necessary condition,
    checked like the flatness gains so that the message names the gain, not ``dt``.

    The gains not written in ``[controller.NAME]`` are judged too, at the values the law
    itself derives from each robot's flatness gains (the law is built from its class with
    the scenario's gains and read back: :func:`_law_gains`); a default that fails names the
    option to set, with the default's value and the robot whose gains give it.
    """
    import numpy as np

    from .laws import DEFAULT_SPEED

    bound = 2.785 if model == "kinematic" else 2.0
    how = "RK4 with the law in every stage" if model == "kinematic" else "sampled and held"
    dt_src = "dt" if sc.dt is not None else "dt (default)"
    for label, opts, law, robots in _law_gains(sc):
        speed = getattr(law, "speed", opts.get("speed", DEFAULT_SPEED))
        for key in law.OPTIONS:
            power = _RATE_OPTIONS.get(key)
            if power is None:
                continue
            values = np.broadcast_to(np.asarray(getattr(law, key), dtype=float), (len(robots),))
            with np.errstate(all="ignore"):
                rates = values if power == 0 else (
                    values if power == 1 else np.sqrt(values)) * speed
            worst = int(np.argmax(rates))
            value, rate = float(values[worst]), float(rates[worst])
            if rate * dt < bound:
                continue
            unit = ("1/s", "1/m", "1/m^2")[power]
            limit = bound / dt if power == 0 else (
                bound / (dt * speed) if power == 1 else (bound / (dt * speed)) ** 2)
            via = "" if power == 0 else f" (rate {rate:.3g} 1/s at speed = {_fmt(speed)} m/s)"
            if key in opts:
                what, fix = f"{_fmt(value)} {unit}", f"{key} < {limit:.3g} {unit} at this dt"
            else:
                name, gains = robots[worst]
                what = (f"not set: its default {value:.4g} {unit}, matched to the flatness gains "
                        f"of {name!r} ({gains}),")
                fix = f"set {key} < {limit:.3g} {unit} at this dt, slower {gains}"
            _fail(f"controller.{label}.{key}", f"{what}{via} with {dt_src} = {_fmt(dt)} s is "
                  f"faster than the discrete loop can follow ({how}: rate x dt = "
                  f"{rate * dt:.3g}, stable only below {bound:g}); accepted: {fix}, or a "
                  f"smaller dt")


def _law_gains(sc: Scenario):
    """``(label, options, law, robots)`` of each built-in baseline law the scenario runs.

    The law is built from its class (:mod:`flatlab.laws`) on the gains of the robots it
    drives (the tracking law: every robot, or the leader alone with ``follower_law =
    "desai"``; Desai's: the followers), so its gains -- the options written, the rest its
    defaults -- are the ones the run will use (``speed``: as written, else the class's
    default; the defaults it sets scale with it so that the rates do not). ``robots`` lists
    ``(name, gains key)`` in the order of the law's per-robot arrays. Plug-in laws are left
    out (their gains are their own).
    """
    import numpy as np

    from .laws import DesaiLaw, KanayamaLaw, LinearizedLaw
    from .sim.parts import LawContext

    c, f = sc.controller, sc.formation
    every = [(sc.leader.name, "leader.gains", sc.leader.gains)] + [
        (spec.name, follower_key(spec, i, "gains"), spec.gains)
        for i, spec in enumerate(sc.followers)]

    def context(robots, opts):
        rho0 = np.array([[g.x[0], g.y[0]] for _, _, g in robots], dtype=float)
        rho1 = np.array([[g.x[1], g.y[1]] for _, _, g in robots], dtype=float)
        return LawContext(rho0, rho1, options=dict(opts))

    builtin = {"kanayama": KanayamaLaw, "linearized": LinearizedLaw}
    if c.law in builtin:
        robots = every if f.follower_law != "desai" else every[:1]
        law = builtin[c.law](context(robots, c.law_options))
        yield c.law, c.law_options, law, [r[:2] for r in robots]
    if f.follower_law == "desai" and sc.followers:
        robots = every[1:]
        law = DesaiLaw(context(robots, c.desai_options), [s.distance for s in sc.followers],
                       [s.bearing for s in sc.followers])
        yield "desai", c.desai_options, law, [r[:2] for r in robots]


def follower_key(spec: FollowerSpec, index: int, key: str) -> str:
    """The key path a message about ``key`` of follower ``index`` names.

    ``followers[index].key`` for a follower of the file; for one generated by
    ``[formation.shape]`` (not in the file), the shape's key that sets it:
    ``formation.shape.gains``, ``formation.shape.spacing`` (distance) or
    ``formation.shape.kind`` (bearing).

    Parameters
    ----------
    spec : FollowerSpec
    index : int
        Its index in :attr:`Scenario.followers`.
    key : str
        ``"gains"``, ``"distance"``, ``"bearing"``, ... (may have a tail: ``"gains.x"``).

    Returns
    -------
    str
    """
    if not spec.__dict__.get("_shape"):
        return join_key(f"followers[{index}]", key)
    head, _, tail = key.partition(".")
    shape_key = {"distance": "spacing", "bearing": "kind", "name": "count"}.get(head, head)
    return join_key(f"formation.shape.{shape_key}", tail)


def _validate_laws(sc: Scenario) -> None:
    """The tracking and follower laws fit the rest of the scenario."""
    c, f = sc.controller, sc.formation
    if f.bearing_frame == "follower" and sc.plant.model == "kinematic":
        from .tracking import FOLLOWER_FRAME_MIN_COS

        for i, spec in enumerate(sc.followers):
            cos = abs(math.cos(spec.bearing))
            if cos >= FOLLOWER_FRAME_MIN_COS:
                continue
            shape = spec.__dict__.get("_shape")
            who = (f"[formation.shape] kind = {shape!r} puts {spec.name} at bearing "
                   f"{_fmt(spec.bearing)} rad" if shape else f"bearing {_fmt(spec.bearing)} rad")
            _fail(follower_key(spec, i, "bearing"), f"{who}: |cos(bearing)| = {cos:.3g} < "
                  f"{FOLLOWER_FRAME_MIN_COS:g}, where the complete follower-frame law "
                  f"(bearing_frame = 'follower') is singular (its matrix has determinant "
                  f"l cos(bearing)); accepted: |cos(bearing)| >= {FOLLOWER_FRAME_MIN_COS:g} "
                  f"(within about 84 degrees of 0 or pi), or bearing_frame = 'leader'")
    if c.variant == "pid" and c.law in ("kanayama", "linearized"):
        _fail("controller.variant", f"'pid' adds integral action to the flat-space input: "
              f"it needs law = 'flatness' or 'dfl_qp', got law = {c.law!r}")
    if f.bearing_frame == "follower" and sc.plant.model == "kinematic" and c.law != "flatness":
        _fail("controller.law", "bearing_frame = 'follower' on the kinematic plant runs the "
              "complete follower-frame flatness law only: use law = 'flatness', "
              "bearing_frame = 'leader' or the dynamic plant")
    if f.follower_law == "desai" and f.bearing_frame != "leader":
        _fail("formation.follower_law", "'desai' measures the bearing in the parent's frame: "
              "it needs bearing_frame = 'leader'")
    if c.desai_options and f.follower_law != "desai":
        _fail("controller.desai", "gains of follower_law 'desai', but formation.follower_law "
              f"is {f.follower_law!r}: set it to 'desai' or remove the table")


# --------------------------------------------------------------------------- formation shapes

#: Most followers one ``[formation.shape]`` may generate.
MAX_SHAPE_COUNT = 100_000
_SHAPE_KEYS: _Schema = {
    "kind": (True, "one of 'line', 'column', 'wedge', 'circle', 'grid'"),
    "count": (True, f"the number of followers generated, an integer in 1 .. {MAX_SHAPE_COUNT}"),
    "spacing": (True, "the distance between neighbouring slots, a number in (0, inf) m"),
    "gains": (True, _GAIN_TEXT),
    "leader": (False, "the name of the robot the shape is built around (default the leader)"),
    "start_offset": (False, "[dx, dy, dtheta] in m, m, rad: every generated follower starts "
                     "this far from its slot"),
    "jitter": (False, "a table { std = [sx, sy, stheta], seed = 0 }: seeded random start "
               "offsets"),
}
_JITTER_KEYS: _Schema = {
    "std": (True, "[sx, sy, stheta] standard deviations in m, m, rad, each >= 0"),
    "seed": (False, "an integer >= 0 (default 0)"),
}


def _with_shape(top: Mapping[str, Any], leader: LeaderSpec,
                followers: tuple[FollowerSpec, ...]) -> tuple[tuple[FollowerSpec, ...], Any]:
    """The followers with those ``[formation.shape]`` generates, and ``[formation]`` without it.

    The generated followers ``f1 .. fN`` (:func:`flatlab.shapes.shape_slots`) come after
    the listed ones; they share one validated gain set and are built without per-follower
    validation (every value is checked once, vectorised), so that a 10,000-follower shape
    parses in milliseconds.
    """
    import numpy as np

    from .limits import MAX_COORDINATE
    from .shapes import SHAPES, shape_slots

    formation = top.get("formation", {})
    if not isinstance(formation, Mapping) or "shape" not in formation:
        return followers, formation
    rest = {k: v for k, v in formation.items() if k != "shape"}
    path = "formation.shape"
    table = _table(formation["shape"], path, _SHAPE_KEYS)
    kind = _choice(table["kind"], f"{path}.kind", SHAPES)
    count = table["count"]
    if not isinstance(count, numbers.Integral) or isinstance(count, bool) or not (
            1 <= count <= MAX_SHAPE_COUNT):
        _fail(f"{path}.count", f"must be an integer in 1 .. {MAX_SHAPE_COUNT}, got "
              f"{_describe(count)}")
    count = int(count)
    spacing = _real(table["spacing"], f"{path}.spacing", lo=0.0, unit="m")
    gains = _parse_gains(table["gains"], f"{path}.gains")
    parent = table.get("leader", _LEADER_ALIAS)
    parent = _name(parent, f"{path}.leader")
    names = [leader.name, _LEADER_ALIAS] + [f.name for f in followers]
    if parent not in names:
        _fail(f"{path}.leader", f"unknown robot {parent!r}{_did_you_mean(parent, names)} "
              f"(accepted: the leader or a listed follower: {', '.join(map(repr, names[:12]))}"
              f"{', ...' if len(names) > 12 else ''})")
    parent = leader.name if parent == _LEADER_ALIAS else parent
    generated = [f"f{i}" for i in range(1, count + 1)]
    taken = set(generated)
    if leader.name in taken:
        _fail("leader.name", f"{leader.name!r} is a name [formation.shape] generates (f1 .. "
              f"f{count}); choose another leader name")
    for i, f in enumerate(followers):
        if f.name in taken:
            _fail(f"followers[{i}].name", f"{f.name!r} is a name [formation.shape] generates "
                  f"(f1 .. f{count}); choose another name, or a smaller formation.shape.count")
    _check_shape_gains(top, formation, gains, f"{path}.gains")
    distance, bearing = shape_slots(kind, count, spacing)
    if not np.all(np.isfinite(distance)) or distance.max() > MAX_COORDINATE:
        _fail(f"{path}.spacing", f"puts slots up to {_fmt(float(distance.max()))} m away, more "
              f"than {MAX_COORDINATE:g} m; use a smaller spacing or count")
    offsets = _shape_offsets(table, count, path)
    out = []
    for i, (name, d, b) in enumerate(zip(generated, distance.tolist(), bearing.tolist(),
                                         strict=True)):
        spec = object.__new__(FollowerSpec)  # values validated above, once for all
        spec.__dict__.update(name=name, leader=parent, distance=d, bearing=b, gains=gains,
                             initial=None, _shape=kind)
        if offsets is not None:
            spec.__dict__["_start_offset"] = offsets[i]
        out.append(spec)
    return followers + tuple(out), rest


def _shape_offsets(table: Mapping[str, Any], count: int,
                   path: str) -> list[tuple[float, float, float]] | None:
    """Per generated follower, its start pose minus its slot's: ``start_offset`` + ``jitter``.

    ``None`` without either key (every follower starts on its slot). The jitter of follower
    ``fi`` is row ``i - 1`` of ``numpy.random.default_rng(seed).standard_normal((count, 3))``
    times ``std``, so a seed gives the same offsets on every run (with the same NumPy).
    """
    import numpy as np

    from .limits import MAX_COORDINATE

    if "start_offset" not in table and "jitter" not in table:
        return None
    base = np.zeros(3)
    if "start_offset" in table:
        key = f"{path}.start_offset"
        off = _vector(table["start_offset"], key, ("dx", "dy", "dtheta"), ("m", "m", "rad"))
        for j in (0, 1):
            _within(off[j], f"{key}[{j}]", MAX_COORDINATE, "m", "a coordinate")
        _angle(off[2], f"{key}[2]")
        base = np.array(off)
    offsets = np.broadcast_to(base, (count, 3))
    if "jitter" in table:
        key = f"{path}.jitter"
        jitter = _table(table["jitter"], key, _JITTER_KEYS)
        std = _vector_in(jitter["std"], f"{key}.std", ("sx", "sy", "stheta"), ("m", "m", "rad"),
                         what="a standard deviation")
        for j in (0, 1):
            _within(std[j], f"{key}.std[{j}]", MAX_COORDINATE, "m", "a standard deviation")
        if std[2] > math.pi:
            _fail(f"{key}.std[2]", f"must be a standard deviation in [0, pi] rad, got "
                  f"{_fmt(std[2])}; angles are in radians")
        seed = jitter.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
            _fail(f"{key}.seed", f"must be an integer >= 0, got {_describe(seed)}")
        draws = np.random.default_rng(int(seed)).standard_normal((count, 3))
        offsets = offsets + draws * np.array(std)
    return [tuple(row) for row in offsets.tolist()]


def start_offset(spec: FollowerSpec) -> tuple[float, float, float] | None:
    """How far follower ``spec`` starts from its slot, ``(dx, dy, dtheta)`` in m, m, rad.

    Set for the followers ``[formation.shape]`` generates when it has ``start_offset`` or
    ``jitter`` (docs/scenario.md); ``None`` otherwise (the follower starts on its slot, or
    at its ``initial`` pose). ``dx, dy`` are in the world frame.

    Parameters
    ----------
    spec : FollowerSpec

    Returns
    -------
    tuple of 3 floats or None
    """
    return spec.__dict__.get("_start_offset")


def _check_shape_gains(top: Mapping[str, Any], formation: Mapping[str, Any], gains: GainSpec,
                       path: str) -> None:
    """The shape's gains against the stability of the discrete loop at ``dt``.

    The same test as :meth:`Scenario._validate_limits` makes for every follower, made
    here once so that the message names ``formation.shape.gains``; values that are
    themselves invalid (a bad ``dt`` or plant) are left to the later checks.
    """
    from .limits import error_loop_radius, max_stable_dt

    plant = top.get("plant", {})
    plant = plant if isinstance(plant, Mapping) else {}
    model = plant.get("model", "kinematic")
    delay = plant.get("delay", 0.0)
    dt = top.get("dt")
    if dt is None:
        own = formation.get("bearing_frame") == "follower" and model == "kinematic"
        dt = _FOLLOWER_FRAME_DT if own else _DEFAULT_DT
    if not isinstance(model, str) or not (_is_real(dt) and _is_real(delay)) or not (
            0 < dt < math.inf and 0 <= delay < math.inf):
        return
    nd = round(delay / dt) if delay else 0
    for axis, (rho0, rho1) in (("x", gains.x), ("y", gains.y)):
        if error_loop_radius(rho0, rho1, float(dt), model, nd) > 1.0:
            bound = max_stable_dt(rho0, rho1, model, float(delay))
            _fail(f"{path}.{axis}", f"[rho0, rho1] = [{_fmt(rho0)}, {_fmt(rho1)}] with dt = "
                  f"{_fmt(float(dt))} s is numerically unstable on the {model} plant; "
                  f"accepted: dt < {bound:.3g} s for these gains, or slower gains")


def _check_output_dt(sc: Scenario) -> None:
    """``output_dt``: a whole multiple of the run's ``dt``, at most the run's length."""
    if sc.output_dt is None:
        return
    from .limits import scenario_dt

    dt = scenario_dt(sc)
    run = sc.duration + sc.settle
    value = _real(sc.output_dt, "output_dt", lo=0.0, unit="s")
    k = round(value / dt)
    if k < 1 or abs(value - k * dt) > 1e-9 * value or value > run * (1 + 1e-12):
        _fail("output_dt", f"must be a whole multiple of dt = {_fmt(dt)} s between dt and the "
              f"run (duration + settle = {_fmt(run)} s), got {_fmt(value)}")
    object.__setattr__(sc, "output_dt", value)
