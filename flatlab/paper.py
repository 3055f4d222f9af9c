"""The paper's scenario and every value it reports, as data with sources.

"Multiple Mobile Robotic Formation Control Based on Differential Flatness"
(Sects. 3-4): one leader on the rest-to-rest quintic of eq. (24) (Table 1),
two followers at the distances and bearings of Table 2, the gains of Sect. 4.
Notebooks, tests and the ``flatlab paper`` command read the numbers from here;
:func:`reproduction_table` sets each against what flatlab computes, with a
status from :data:`STATUSES` and the assumptions behind the value. The
open-loop end point of Fig. 3 has no stated cause: :func:`open_loop_family`
gives several perturbations that reach it (:func:`fit_open_loop`,
:func:`fit_open_loop_at`), none of them singled out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .formation import Follower, Formation, separation_bearing
from .params import RobotParams
from .tracking import ControllerConfig, FlatGains
from .trajectory import PolynomialTrajectory, heading_at_rest, rest_to_rest

__all__ = [
    "Reported",
    "DURATION",
    "LEADER_START",
    "LEADER_GOAL",
    "TABLE1",
    "EQ24",
    "GAINS",
    "TABLE2",
    "OPEN_LOOP_END",
    "gains",
    "leader_trajectory",
    "formation",
    "table2_initial_poses",
    "table2_consistency",
    "table2_tolerances",
    "quintic_powers_hold",
    "STATUSES",
    "path_heading",
    "OpenLoopFit",
    "fit_open_loop",
    "fit_open_loop_at",
    "open_loop_family",
    "open_loop_path",
    "reproduction_table",
]


@dataclass(frozen=True)
class Reported:
    """A value as the paper reports it, with where it appears.

    Parameters
    ----------
    value : float, tuple or dict
        The number(s) as printed (a pair, a table row or a gain set).
    unit : str
        Unit of ``value`` (``""`` if dimensionless).
    source : str
        Where the paper gives it (section, table or equation, with a quote).
    """

    value: float | tuple
    unit: str
    source: str


DURATION = Reported(15.0, "s", "Sect. 3A and 4A: 'reached in fifteen seconds'")
LEADER_START = Reported((0.0, 0.0), "m", "Table 1, initial x, y")
LEADER_GOAL = Reported((1.5, 0.5), "m", "Table 1, final x, y")

#: Table 1: state -> (initial, final)
TABLE1 = {
    "x": Reported((0.0, 1.5), "m", "Table 1"),
    "y": Reported((0.0, 0.5), "m", "Table 1"),
    "theta": Reported((0.0, 0.0), "rad", "Table 1"),
    "v": Reported((0.0, 0.0), "m/s", "Table 1"),
    "omega": Reported((0.0, 0.0), "rad/s", "Table 1"),
    "u_bar": Reported((0.0, 0.0), "m/s^2", "Table 1"),
}

#: Eq. (24) as printed: coefficients of t^5, t^4, t^3 (lower ones are zero).
EQ24 = {
    "x": Reported((0.00001185, -0.0004444, 0.004444), "m/s^k", "eq. (24), F1^d"),
    "y": Reported((0.000003951, -0.0001481, 0.001481), "m/s^k", "eq. (24), F2^d"),
}

#: Gains of Sect. 4: robot -> {"x": (rho0, rho1), "y": (rho0~, rho1~)}
GAINS = {
    "leader": Reported({"x": (2.0, 1.0), "y": (9.0, 6.0)}, "", "Sect. 4A, after Table 1"),
    "follower1": Reported({"x": (3.0, 2.0), "y": (8.0, 5.0)}, "", "Sect. 4B, follower1 gains"),
    "follower2": Reported({"x": (2.0, 1.0), "y": (9.0, 6.0)}, "", "Sect. 4B, follower2 gains"),
}

#: Table 2: robot -> initial (F1, F2), final (F1, F2), distance, bearing.
TABLE2 = {
    "follower1": Reported(
        {"initial": (-0.49, -0.11), "final": (1.0, 0.33), "distance": 0.52, "bearing": 0.2276},
        "m, rad",
        "Table 2, Follower 1",
    ),
    "follower2": Reported(
        {"initial": (-1.03, -0.22), "final": (0.17, 0.5), "distance": 1.054, "bearing": 0.2109},
        "m, rad",
        "Table 2, Follower2",
    ),
}

#: Open-loop end point of the leader (Fig. 3 and its text).
OPEN_LOOP_END = Reported((0.78, 1.25), "m", "Sect. 4A text on Fig. 3: 'reached is 0.78m', '1.25m'")


def gains(robot: str) -> FlatGains:
    """The Sect. 4 gains of ``robot`` ("leader", "follower1", "follower2") as :class:`FlatGains`.

    Parameters
    ----------
    robot : {"leader", "follower1", "follower2"}
        A key of :data:`GAINS`.

    Returns
    -------
    FlatGains
        ``(rho0, rho1)`` for the x error and ``(rho0~, rho1~)`` for the y error.

    Raises
    ------
    ValueError
        If ``robot`` is not one of the three.
    """
    if robot not in GAINS:
        raise ValueError(f"robot must be one of {tuple(GAINS)}, got {robot!r}")
    g = GAINS[robot].value
    return FlatGains.from_pairs(g["x"], g["y"])


def leader_trajectory(**kwargs) -> PolynomialTrajectory:
    """The leader's flat trajectory: Table 1's positions, rest to rest in 15 s.

    Without arguments this is eq. (24). Keyword arguments go to
    :func:`flatlab.trajectory.rest_to_rest` (e.g. ``heading0=0, headingf=0`` for
    the degree-7 trajectory that meets Table 1's headings).

    Parameters
    ----------
    **kwargs
        ``t0``, ``heading0``, ``headingf``, ``jerk`` of
        :func:`flatlab.trajectory.rest_to_rest`.

    Returns
    -------
    PolynomialTrajectory
        From (0, 0) m at ``t0`` to (1.5, 0.5) m 15 s later, at rest at both ends.
    """
    return rest_to_rest(LEADER_START.value, LEADER_GOAL.value, DURATION.value, **kwargs)


def formation(
    *, bearing_frame: str = "leader", reference: str = "planned", **trajectory_kwargs
) -> Formation:
    """The paper's three-robot formation (Table 2 slots, Sect. 4 gains).

    Parameters
    ----------
    bearing_frame : {"leader", "follower"}
        Frame the bearings of Table 2 are measured in (see
        :class:`~flatlab.formation.Formation`).
    reference : {"planned", "measured"}
        Whether a follower's slot is computed from its leader's plan or from
        its leader's measured pose (see :class:`~flatlab.formation.Formation`).
    **trajectory_kwargs
        Passed to :func:`leader_trajectory`.

    Returns
    -------
    Formation
        The leader on :func:`leader_trajectory`, ``follower1`` and
        ``follower2`` at Table 2's distances (m) and bearings (rad), each robot
        with its :func:`gains`.
    """
    followers = [
        Follower(name, TABLE2[name].value["distance"], TABLE2[name].value["bearing"], gains(name))
        for name in ("follower1", "follower2")
    ]
    return Formation(
        leader_trajectory(**trajectory_kwargs),
        gains("leader"),
        followers,
        bearing_frame=bearing_frame,
        reference=reference,
    )


def table2_initial_poses(theta: float = 0.0) -> np.ndarray:
    """Start poses ``(3, 3)``: leader at Table 1's start, followers at Table 2's, heading ``theta``.

    The paper gives no follower headings; Table 1's ``theta = 0`` is assumed for all.

    Parameters
    ----------
    theta : float
        Heading of every robot, rad.

    Returns
    -------
    ndarray, shape (3, 3)
        Rows ``[x, y, theta]`` (m, m, rad) of leader, follower1, follower2.
    """
    pts = [LEADER_START.value] + [TABLE2[n].value["initial"] for n in ("follower1", "follower2")]
    return np.array([[x, y, theta] for x, y in pts])


def _decimals(value: float) -> int:
    """Decimals of a number as printed in the text (``-0.49`` -> 2, ``1.054`` -> 3, ``1`` -> 0)."""
    text = repr(float(value))
    return 0 if text.endswith(".0") else len(text.split(".")[1])


def table2_tolerances(robot: str) -> dict:
    """How far a Table 2 row may be off its own distance and bearing from rounding alone.

    Each printed number is exact to half a unit of its last digit. The positions of a row are
    printed to ``u`` (0.01 m: the most decimals in the row), so the true position lies within
    ``u / sqrt(2)`` of the printed one (half the diagonal of the rounding square): its distance
    from the leader moves by at most that, its bearing by at most that over the distance. The
    printed distance and bearing add half a unit of their own last digit.

    Parameters
    ----------
    robot : {"follower1", "follower2"}

    Returns
    -------
    dict
        ``position`` (half-diagonal, m), ``distance`` (m) and ``bearing`` (rad) tolerances.
    """
    spec = TABLE2[robot].value
    u = 10.0 ** -max(_decimals(c) for end in ("initial", "final") for c in spec[end])
    half_diagonal = u / math.sqrt(2.0)
    d = spec["distance"]
    return {
        "position": half_diagonal,
        "distance": half_diagonal + 0.5 * 10.0 ** -_decimals(d),
        "bearing": half_diagonal / d + 0.5 * 10.0 ** -_decimals(spec["bearing"]),
    }


def table2_consistency() -> list[dict]:
    """Check each Table 2 row against its own distance and bearing columns.

    For each follower and each end (initial, final) the separation and bearing
    implied by the printed positions are computed (inverse of eq. 10) with two
    leader headings: Table 1's ``theta = 0`` and the quintic's actual heading
    ``atan2(0.5, 1.5)``. Also the positions the slot implies. A row is
    *consistent* when the implied distance is within 0.01 m and the bearing
    within 0.01 rad of the printed columns.

    Returns
    -------
    list of dict
        Eight rows (2 followers x 2 ends x 2 headings), each with ``robot``,
        ``end``, ``leader_heading`` (label), ``theta`` (rad),
        ``printed_position`` (m), ``implied_distance`` (m), ``implied_bearing``
        (rad), ``slot_position`` (m, where the printed distance and bearing put
        the follower), ``consistent`` (bool), ``distance_consistent`` (the
        implied distance within the rounding of :func:`table2_tolerances`: no
        heading can repair a row that fails it) and ``implied_heading`` (the
        heading, rad, for which the printed position has the printed bearing).
    """
    path_heading = heading_at_rest(leader_trajectory())[0]
    leader_pts = {"initial": LEADER_START.value, "final": LEADER_GOAL.value}
    rows = []
    for name, rep in TABLE2.items():
        spec = rep.value
        for end in ("initial", "final"):
            for label, theta in (("Table 1 theta = 0", 0.0), ("quintic heading", path_heading)):
                lead = np.array(leader_pts[end])
                dist, bear = separation_bearing(lead, np.array(spec[end]), theta)
                a = spec["bearing"] + theta
                slot = lead - spec["distance"] * np.array([math.cos(a), math.sin(a)])
                rows.append(
                    {
                        "robot": name,
                        "end": end,
                        "leader_heading": label,
                        "theta": theta,
                        "printed_position": spec[end],
                        "implied_distance": float(dist),
                        "implied_bearing": float(bear),
                        "slot_position": tuple(round(float(c), 4) for c in slot),
                        "consistent": bool(
                            abs(dist - spec["distance"]) < 0.01
                            and abs(bear - spec["bearing"]) < 0.01
                        ),
                        "distance_consistent": bool(
                            abs(dist - spec["distance"]) <= table2_tolerances(name)["distance"]
                        ),
                        "implied_heading": float(bear + theta - spec["bearing"]),
                    }
                )
    return rows


#: What a row's ``status`` means (:func:`reproduction_table`).
STATUSES = {
    "agrees": "flatlab computes what the paper reports, under the assumptions listed in the row",
    "erratum": "what the paper prints is wrong or missing; flatlab.errata has the record with "
    "a check that fails on the printed form",
    "fitted": "reproduced only by fitting unknown parameters to the reported value itself: it "
    "shows the value is reachable, not what caused it",
    "assumption": "the outcome hinges on a choice the paper leaves open; flatlab's choice is "
    "listed and the alternative named in the note",
    "unverifiable": "the paper gives nothing flatlab can compare with",
}


def path_heading() -> float:
    """Heading of the eq. (24) plan, rad: ``atan2(0.5, 1.5)``, the plan being a straight line.

    Returns
    -------
    float
        The heading at rest of :func:`leader_trajectory`, about 0.3217 rad.
    """
    return float(heading_at_rest(leader_trajectory())[0])


@dataclass(frozen=True)
class OpenLoopFit:
    """A perturbation that takes the leader's open loop to the reported end point (Fig. 3).

    Attributes
    ----------
    model : str
        ``"heading+radius"``: a start-heading error ``p[0]`` (rad, relative to
        the path heading) and a common wheel-radius scale ``p[1]``.
        ``"table1+differential"``: Table 1's start heading 0 and separate
        right/left wheel-radius scales ``p``.
        ``"heading+differential"``: a given start heading and the right/left
        scales ``p`` fitted to it (:func:`fit_open_loop_at`).
    parameters : tuple of float
    initial_heading : float
        Start heading used (absolute, from the x axis), rad.
    wheel_scale : tuple of float
        True/nominal radius, right and left.
    end_point : tuple of float
        Simulated open-loop end point, m.
    residual : float
        Distance to the reported end point, m.
    axle_length : float
        The ``b`` of eq. (2) the run used (wheel to centre, m). A common radius
        scale does not depend on it; the fitted right/left difference is
        proportional to it.
    """

    model: str
    parameters: tuple
    initial_heading: float
    wheel_scale: tuple
    end_point: tuple
    residual: float
    axle_length: float = RobotParams().b

    @property
    def heading_from_path(self) -> float:
        """Start heading minus the path heading (0.3218 rad), rad."""
        return self.initial_heading - path_heading()

    @property
    def heading_from_table1(self) -> float:
        """Start heading minus Table 1's ``theta = 0``, rad (the start heading itself)."""
        return self.initial_heading - TABLE1["theta"].value[0]

    def describe(self) -> str:
        """One line: start heading from both references, wheel scales, ``b``."""
        sr, sl = self.wheel_scale
        radii = (
            f"both wheel radii x {sr:.4f}"
            if sr == sl
            else f"wheel radii x {sr:.4f} (right), x {sl:.4f} (left), b = {self.axle_length:g} m"
        )
        return (
            f"start heading {self.initial_heading:.4f} rad (path {self.heading_from_path:+.4f}"
            f", Table 1 {self.heading_from_table1:+.4f}), {radii}"
        )


def _open_loop_end(traj, heading: float, scale, params: RobotParams, dt: float) -> np.ndarray:
    from .simulate import simulate_open_loop

    _, poses = simulate_open_loop(
        traj, dt=dt, initial=[[0.0, 0.0, heading]], wheel_scale=[tuple(scale)], nominal=params
    )
    return poses[-1, 0, :2]


@lru_cache(maxsize=8)
def fit_open_loop(model: str = "heading+radius", *, dt: float = 0.01) -> OpenLoopFit:
    """Fit a two-parameter perturbation to the reported open-loop end point (0.78, 1.25) m.

    The paper does not state why its open-loop run drifts. Each model has two
    unknowns for the two reported coordinates; they are found with
    ``scipy.optimize.least_squares`` on flatlab's open-loop simulation (the
    plan's wheel speeds applied to the perturbed robot, default
    :class:`RobotParams`). Two unknowns fitted to two numbers always hit them:
    the fit shows the point is reachable, not why. :func:`open_loop_family`
    gives other perturbations that reach it as well. Deterministic and cached.
    """
    from scipy.optimize import least_squares

    if model not in ("heading+radius", "table1+differential"):
        raise ValueError(f"model must be 'heading+radius' or 'table1+differential', got {model!r}")
    if model == "table1+differential":
        return fit_open_loop_at(0.0, dt=dt)
    traj = leader_trajectory()
    ph = path_heading()
    target = np.array(OPEN_LOOP_END.value)
    params = RobotParams()

    def end(p):
        return _open_loop_end(traj, ph + p[0], (p[1], p[1]), params, dt)

    sol = least_squares(lambda p: end(p) - target, np.array([0.5, 1.0]), xtol=1e-12, ftol=1e-12)
    e = end(sol.x)
    return OpenLoopFit(
        model=model,
        parameters=tuple(float(v) for v in sol.x),
        initial_heading=float(ph + sol.x[0]),
        wheel_scale=(float(sol.x[1]), float(sol.x[1])),
        end_point=tuple(float(v) for v in e),
        residual=float(np.hypot(*(e - target))),
        axle_length=params.b,
    )


def _arc_guess(heading: float, axle_length: float) -> np.ndarray:
    """Right/left scales of the circular arc from the origin at ``heading`` to the end point.

    The plan is a straight line with ``omega = 0``, so scaled wheels drive an arc of
    constant curvature ``kappa = (s_r - s_l) / (b (s_r + s_l))`` and length
    ``L (s_r + s_l) / 2`` (``L`` the planned length): the starting guess of the fit.
    """
    target = np.array(OPEN_LOOP_END.value)
    chord, direction = float(np.hypot(*target)), math.atan2(target[1], target[0])
    turn = 2.0 * math.remainder(direction - heading, 2.0 * math.pi)
    length = chord if abs(turn) < 1e-9 else chord * (turn / 2.0) / math.sin(turn / 2.0)
    mean = length / float(np.hypot(*np.subtract(LEADER_GOAL.value, LEADER_START.value)))
    diff = (turn / length) * axle_length * 2.0 * mean
    return np.array([mean + diff / 2.0, mean - diff / 2.0])


@lru_cache(maxsize=64)
def fit_open_loop_at(
    initial_heading: float, *, axle_length: float | None = None, dt: float = 0.01
) -> OpenLoopFit:
    """Right/left wheel-radius scales taking the open loop from ``initial_heading`` to (0.78, 1.25).

    One member of the family of :func:`open_loop_family`: the start heading and
    the axle length ``b`` are given, the two wheel scales are fitted
    (``scipy.optimize.least_squares`` from the circular-arc solution of
    :func:`_arc_guess`). ``axle_length`` defaults to :class:`RobotParams`'s ``b``.
    """
    from scipy.optimize import least_squares

    if not math.isfinite(initial_heading):
        raise ValueError(f"initial_heading must be a finite angle in rad, got {initial_heading!r}")
    if axle_length is not None and not (math.isfinite(axle_length) and axle_length > 0):
        raise ValueError(
            f"axle_length (b, wheel to centre) must be in (0, inf) m, got {axle_length!r}"
        )
    params = RobotParams() if axle_length is None else RobotParams(b=float(axle_length))
    traj = leader_trajectory()
    target = np.array(OPEN_LOOP_END.value)

    def end(p):
        return _open_loop_end(traj, initial_heading, p, params, dt)

    sol = least_squares(
        lambda p: end(p) - target, _arc_guess(initial_heading, params.b), xtol=1e-12, ftol=1e-12
    )
    e = end(sol.x)
    model = (
        "table1+differential"
        if initial_heading == 0.0 and axle_length is None
        else ("heading+differential")
    )
    return OpenLoopFit(
        model=model,
        parameters=tuple(float(v) for v in sol.x),
        initial_heading=float(initial_heading),
        wheel_scale=tuple(float(v) for v in sol.x),
        end_point=tuple(float(v) for v in e),
        residual=float(np.hypot(*(e - target))),
        axle_length=params.b,
    )


def open_loop_family(
    headings=None, axle_lengths=(0.10, 0.20), *, dt: float = 0.01
) -> list[OpenLoopFit]:
    """Perturbations that all take the leader's open loop to the reported (0.78, 1.25) m.

    The paper names no cause for its open-loop drift, and two reported numbers
    cannot single one out: every start heading has a pair of right/left wheel
    radius scales that reaches the point, and the fitted right/left difference
    grows in proportion to the assumed axle length ``b``. The members returned:

    - :func:`fit_open_loop` (``"heading+radius"``): equal scales, the start
      heading pointing straight at the end point;
    - for each of ``headings`` (default Table 1's 0, the path heading and 0.6
      rad): the fitted right/left scales with the default ``b``;
    - for each of ``axle_lengths``: Table 1's heading 0 with that ``b``.

    No member is preferred: each is an assumption.

    Parameters
    ----------
    headings : sequence of float, optional
        Start headings to fit the wheel scales at, rad (default
        ``(0, path_heading(), 0.6)``).
    axle_lengths : sequence of float
        Axle lengths ``b`` to fit at heading 0, m.
    dt : float
        Step of the open-loop simulations, s.

    Returns
    -------
    list of OpenLoopFit
        ``1 + len(headings) + len(axle_lengths)`` fits, in the order above.
    """
    heads = (0.0, path_heading(), 0.6) if headings is None else tuple(headings)
    out = [fit_open_loop(dt=dt)]
    out += [fit_open_loop_at(float(h), dt=dt) for h in heads]
    out += [fit_open_loop_at(0.0, axle_length=float(b), dt=dt) for b in axle_lengths]
    return out


def open_loop_path(fit: OpenLoopFit, *, dt: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Replay one fitted member: times ``(n,)`` and the leader's poses ``(n, 3)``.

    Parameters
    ----------
    fit : OpenLoopFit
        A member of :func:`open_loop_family` (start heading, wheel scales,
        axle length).
    dt : float
        Simulation step, s.

    Returns
    -------
    t : ndarray, shape (n,)
        Times, s.
    poses : ndarray, shape (n, 3)
        The leader's ``[x, y, theta]`` (m, m, rad) driven open loop by the
        nominal inputs of :func:`leader_trajectory`.
    """
    from .simulate import simulate_open_loop

    t, poses = simulate_open_loop(
        leader_trajectory(),
        dt=dt,
        initial=[[0.0, 0.0, fit.initial_heading]],
        wheel_scale=[fit.wheel_scale],
        nominal=RobotParams(b=fit.axle_length),
    )
    return t, poses[:, 0]


def _significant_digits(printed: float) -> int:
    """Significant digits of a number as printed (``0.004444`` -> 4, ``1.185e-05`` -> 4)."""
    mantissa = repr(abs(printed)).split("e")[0].replace(".", "").lstrip("0")
    return max(len(mantissa), 1)


def quintic_powers_hold(powers) -> bool:
    """Do the powers ``t^k`` of eq. (23) give eq. (24) from Table 1's boundary conditions?

    Table 1's boundary problem (F, F', F'' at t = 0 and 15 s, at rest, from the origin)
    solved by least squares with the candidate powers must be met exactly (residual below
    1e-9 m, m/s, m/s^2, round-off being ~1e-14 for these 6 x 6 systems) and must give the
    printed coefficients of eq. (24): t^5, t^4, t^3 to the printed digits, every other power
    contributing less than 1 nm at t = 15 s.

    Parameters
    ----------
    powers : sequence of int
        The exponents ``k`` of ``F = sum_k a_k t^k``.

    Returns
    -------
    bool
        ``(1, 2, 3, 4, 5)`` (the printed range) and ``(0, ..., 5)`` hold; a quartic, a
        non-quintic set that meets the six conditions, or an underdetermined set does not.
    """
    k = np.asarray(powers, dtype=float)
    if k.ndim != 1 or k.size == 0 or np.any(k < 0) or len(set(k.tolist())) != k.size:
        return False
    T = DURATION.value
    rows = []
    for tt in (0.0, T):  # F, F', F'' at both ends
        rows.append(np.where(k >= 0, tt**k, 0.0))
        rows.append(np.where(k >= 1, k * tt ** np.maximum(k - 1, 0), 0.0))
        rows.append(np.where(k >= 2, k * (k - 1) * tt ** np.maximum(k - 2, 0), 0.0))
    A = np.array(rows)
    start, goal = LEADER_START.value, LEADER_GOAL.value
    b = np.array([[p0, 0, 0, pf, 0, 0] for p0, pf in zip(start, goal, strict=True)]).T
    coef, *_ = np.linalg.lstsq(A, b, rcond=None)
    if np.abs(A @ coef - b).max() > 1e-9:
        return False
    for axis, c in zip(("x", "y"), coef.T, strict=True):
        by_power = dict(zip(k.tolist(), c, strict=True))
        for power, printed in zip((5, 4, 3), EQ24[axis].value, strict=True):
            got = by_power.pop(float(power), 0.0)
            if float(f"{got:.{_significant_digits(printed)}g}") != printed:
                return False
        if any(abs(v) * T**p > 1e-9 for p, v in by_power.items()):
            return False
    return True


def _row(quantity, paper, flatlab, status, note="", **assumptions):
    if status not in STATUSES:
        raise ValueError(f"status must be one of {tuple(STATUSES)}, got {status!r}")
    return {
        "quantity": quantity,
        "paper": paper,
        "flatlab": flatlab,
        "status": status,
        "note": note,
        "assumptions": assumptions,
    }


def _r(values, digits: int = 4):
    return tuple(round(float(v), digits) for v in values)


_PLAN = "rest-to-rest quintic of eq. (24): Table 1's positions, at rest at both ends, 15 s"
_START = (
    "leader at Table 1's (0, 0), followers at Table 2's initial positions, every robot "
    "at theta0 = 0 rad (Table 1's heading; the paper gives none for the followers)"
)
_FRAME = (
    "bearing measured from the leader's heading (flatlab's default; eq. (10) read "
    "literally uses the follower's own)"
)


def _slot(lead, distance: float, bearing: float, heading: float) -> np.ndarray:
    """Eq. (10): the slot at ``distance`` and ``bearing`` behind ``lead`` for ``heading``."""
    a = bearing + heading
    return np.asarray(lead, dtype=float) - distance * np.array([math.cos(a), math.sin(a)])


def _guards() -> str:
    """The law's guards and clips at their defaults (:class:`ControllerConfig`), as text."""
    c = ControllerConfig()
    return (
        f"1/v bounded below v_floor = {c.v_floor:g} m/s; omega clipped at omega_max = "
        f"{c.omega_max:g} rad/s; start-up direction guard "
        f"{'on' if c.keep_direction else 'off'} (k_v = {c.startup_rate:g} 1/s, k_h = "
        f"{c.turn_gain:g}); wheel saturation {'on' if c.saturate_wheels else 'off'} "
        "(none of these is in the paper)"
    )


def _poles(gains) -> tuple:
    """Error poles of one :class:`Gains`, from python-control (``control.poles``)."""
    import control as ct

    return tuple(complex(p) for p in ct.poles(gains.error_system()))


def reproduction_table(*, dt: float = 0.01) -> list[dict]:
    """Every quantity and claim the paper reports against what flatlab computes.

    Each row: ``quantity``; ``paper`` (as printed, or the claim's words);
    ``flatlab`` (computed now); ``status``, one of :data:`STATUSES`; ``note``;
    ``assumptions``, a dict of what the value was computed under (plan, start
    poses and headings, bearing frame, axle length, step ``dt`` in s).

    Parameters
    ----------
    dt : float
        Step of the simulations behind the rows, s.

    Returns
    -------
    list of dict
        One row per reported quantity, with the keys above.
    """
    from .metrics import error_dynamics_residual, settling_time
    from .simulate import open_loop_formation, simulate_formation, simulate_tracking

    rows = []
    traj = leader_trajectory()
    ph = path_heading()
    sim = {"plant": "kinematic unicycle, eq. (1)", "integration": f"RK4, dt = {dt:g} s"}

    # eq. (24), Table 1
    for axis in ("x", "y"):
        printed = EQ24[axis].value
        ours = traj.coefficients[0 if axis == "x" else 1, [5, 4, 3]]
        for power, p, q in zip((5, 4, 3), printed, ours, strict=True):
            digits = _significant_digits(p)
            ok = float(f"{q:.{digits}g}") == p
            rows.append(
                _row(
                    f"eq. (24) {axis}: t^{power} coefficient",
                    p,
                    float(q),
                    "agrees" if ok else "erratum",
                    f"flatlab's coefficient rounded to the printed {digits} significant digits",
                    plan=_PLAN,
                )
            )
    end = traj(np.array([traj.tf]))[0]
    rows.append(
        _row(
            "Sect. 3A: the goal is reached at t = 15 s (s, m)",
            (DURATION.value, LEADER_GOAL.value),
            (float(traj.tf), _r(end, 6)),
            "agrees" if np.allclose(end, LEADER_GOAL.value, atol=1e-9) else "erratum",
            plan=_PLAN,
        )
    )
    rows.append(
        _row(
            "eq. (23): powers k = 1..5 with Table 1's boundary conditions give eq. (24)",
            "F = sum_{k=1}^{5} a_k t^k; six terminal conditions",
            quintic_powers_hold((1, 2, 3, 4, 5)),
            "agrees" if quintic_powers_hold((1, 2, 3, 4, 5)) else "erratum",
            "Table 1 starts at the origin, so a_0 = 0 and k = 1..5 (or 0..5) is met exactly and "
            "reproduces eq. (24) (quintic_powers_hold; former E10, withdrawn); a start off the "
            "origin would need k = 0",
            plan=_PLAN,
        )
    )
    h0, hf = heading_at_rest(traj)
    rows.append(
        _row(
            "Table 1 theta at t = 0, 15 s (rad)",
            TABLE1["theta"].value,
            _r((h0, hf)),
            "erratum",
            "a rest-to-rest quintic is a straight line, heading atan2(0.5, 1.5) "
            "throughout; leader_trajectory(heading0=0, headingf=0) (degree 7) meets "
            "theta = 0",
            plan=_PLAN,
            heading="limit of the direction of motion at rest (heading_at_rest)",
        )
    )
    state, inputs = traj.state(np.array([traj.t0, traj.tf]))
    for vals, name in (
        (state[:, 0], "x"),
        (state[:, 1], "y"),
        (state[:, 3], "v"),
        (inputs[:, 0], "u_bar"),
        (inputs[:, 1], "omega"),
    ):
        val = _r(vals, 6)
        ok = bool(np.allclose(val, TABLE1[name].value, atol=1e-9))
        rows.append(
            _row(
                f"Table 1 {name} at t = 0, 15 s",
                TABLE1[name].value,
                val,
                "agrees" if ok else "erratum",
                plan=_PLAN,
            )
        )

    tt = np.linspace(traj.t0, traj.tf, 3001)
    flag = traj.flag(tt, 2)  # (n, 2, 3): F, F', F''
    d1, d2 = flag[..., 1].T, flag[..., 2].T
    span = np.subtract(LEADER_GOAL.value, LEADER_START.value)
    rows.append(
        _row(
            "Fig. 2: the leader's flat outputs, velocities and accelerations "
            "(peak |F1'|, |F2'| m/s; peak |F1''|, |F2''| m/s^2)",
            "curves only (no values in the text)",
            (_r(np.abs(d1).max(axis=1)), _r(np.abs(d2).max(axis=1))),
            "unverifiable",
            "flatlab's curves are those of eq. (24): peak speed 15 (F_f - F_0) / (8 T) = "
            f"{_r(15 * span / (8 * DURATION.value))} m/s at t = 7.5 s; the figure's values "
            "cannot be read from the paper's text",
            plan=_PLAN,
        )
    )

    # Table 2, within the rounding of its printed digits (table2_tolerances)
    cons = table2_consistency()

    def fits(r) -> bool:
        tol = table2_tolerances(r["robot"])
        off = math.remainder(r["implied_bearing"] - TABLE2[r["robot"]].value["bearing"], math.tau)
        return r["distance_consistent"] and abs(off) <= tol["bearing"]

    for row in cons:
        twin = next(
            r
            for r in cons
            if r["robot"] == row["robot"] and r["end"] == row["end"] and r is not row
        )
        tol = table2_tolerances(row["robot"])
        if fits(row):
            status, note = "agrees", ""
        elif fits(twin):
            status = "assumption"
            note = f"consistent only with the leader at {twin['leader_heading']}; "
        elif row["distance_consistent"]:
            status = "assumption"
            note = (
                "the distance fits, and the bearing fits a heading of "
                f"{row['implied_heading']:.4f} rad, neither Table 1's 0 nor the plan's: eq. (10) "
                "uses the follower's own heading, which the paper never gives (former E13); "
            )
        else:
            status = "erratum"
            note = (
                f"the distance is off by more than the rounding ({tol['distance']:.4f} m) "
                "whatever the heading (errata, Table 2 record); "
            )
        rows.append(
            _row(
                f"Table 2 {row['robot']} {row['end']} position vs its l, phi "
                f"({row['leader_heading']})",
                row["printed_position"],
                row["slot_position"],
                status,
                note + f"the printed position implies l = {row['implied_distance']:.4f} m, "
                f"phi = {row['implied_bearing']:.4f} rad",
                leader_heading=f"{row['theta']:.4f} rad ({row['leader_heading']})",
                consistent=(
                    f"within {tol['distance']:.4f} m and {tol['bearing']:.4f} rad of the printed "
                    "distance and bearing: the rounding of the printed digits"
                ),
            )
        )

    slots = {n: TABLE2[n].value for n in ("follower1", "follower2")}
    rows.append(
        _row(
            "eq. (9): the distance d^ref is the l^ref of eq. (10) (m, follower1, follower2)",
            "d^ref in (9), Table 2 and Sect. 4B; l^ref in Sect. 2C, (10)-(12), (30)-(31)",
            tuple(
                round(
                    float(
                        np.hypot(
                            *(
                                np.asarray(LEADER_START.value)
                                - _slot(LEADER_START.value, sp["distance"], sp["bearing"], 0.0)
                            )
                        )
                    ),
                    6,
                )
                for sp in slots.values()
            ),
            "agrees",
            "two names for one distance: (9)'s formula at the slot of (10) returns Table 2's "
            "distance (and sympy shows it for any l, errata.checked_correct '(9) distance'); a "
            "notation slip, no value depends on it (former E7, withdrawn)",
        )
    )
    fm0 = formation()
    ref_ends = fm0.planned_jets(np.array([traj.t0, traj.tf]), 1)[:, :, :, 0]  # (2, robots, 2)
    offsets = {
        end: tuple(
            round(float(np.hypot(*(ref_ends[k, i] - np.asarray(slots[n][end])))), 4)
            for i, n in enumerate(slots, start=1)
        )
        for k, end in enumerate(("initial", "final"))
    }
    rows.append(
        _row(
            "Fig. 5: the followers' references meet Table 2's terminal positions "
            "(distance from them, m, follower1, follower2)",
            "references 'such that ... the desired terminal conditions in Table 2 are met'",
            offsets,
            "assumption",
            "flatlab builds the references from Table 2's distance and bearing columns around the "
            f"plan's heading ({ph:.4f} rad); they cannot meet the printed positions, which do not "
            "match those columns (Table 2 rows); the figure's curves cannot be read from the text",
            plan=_PLAN,
            **{"bearing frame": _FRAME, "references": "planned"},
        )
    )

    # gains: "all the roots of (29) in the left half-plane"
    for robot in GAINS:
        g = gains(robot)
        poles = _poles(g.x) + _poles(g.y)
        ok = all(p.real < 0 for p in poles)
        rows.append(
            _row(
                f"{robot} gains: all roots of eq. (29)/(35) in the left half-plane",
                {**GAINS[robot].value, "claim": "all roots in the left half-plane"},
                tuple(f"{p.real:.4g}{round(p.imag, 4) + 0.0:+.4g}j" for p in poles),
                "agrees" if ok else "erratum",
                f"largest real part {max(p.real for p in poles):.4g} 1/s (x, x, y, y)",
                gains="[rho0, rho1] per flat output as printed in Sect. 4",
                poles="control.poles of the error system",
            )
        )

    p = RobotParams()
    rows.append(
        _row(
            "robot parameters and plant (m, I, r, b, d; integration)",
            "not given: 'three similar robots', MATLAB/Simulink, no parameter or solver stated",
            {"m (kg)": p.m, "I (kg m^2)": p.I, "r (m)": p.r, "b (m)": p.b, "d (m)": p.d},
            "assumption",
            "flatlab's RobotParams defaults. The closed-loop rows drive the kinematic plant and do "
            "not depend on them; the Fig. 3 fitted family does (the fitted right/left radius "
            "difference is proportional to b), and so would any torque-driven run",
            **sim,
        )
    )

    # closed loop: Figs. 4, 9, 10, eqs. (29), (35)
    fm = formation()
    init = table2_initial_poses()
    res = simulate_formation(fm, initial=init, dt=dt)
    closed = {
        "start": _START,
        "bearing frame": _FRAME,
        "references": "planned",
        **sim,
        "plan": _PLAN,
        "law guards": _guards(),
    }
    rows.append(
        _row(
            "closed-loop start poses x, y, theta (Figs. 4, 9, 10)",
            "Table 1: (0, 0, 0); Table 2: initial F1, F2 only",
            tuple(_r(p) for p in init),
            "assumption",
            f"follower headings are not given: all start at theta0 = 0 (Table 1), "
            f"while the plan's heading is {ph:.4f} rad and the Fig. 3 rows start at a "
            f"fitted heading ({fit_open_loop(dt=dt).initial_heading:.4f} rad for the "
            "equal-radii member)",
            **closed,
        )
    )
    lead_max = float(res.max_error[0])
    fitted_heading = fit_open_loop(dt=dt).initial_heading
    other = simulate_tracking(traj, fm.leader_gains, initial=[0.0, 0.0, fitted_heading], dt=dt)
    worst = {
        "theta0 = 0 (Table 1)": f"{1e3 * lead_max:.3g} mm",
        f"theta0 = {fitted_heading:.4f} (Fig. 3's equal-radii member)": (
            f"{1e3 * float(other.max_error):.3g} mm"
        ),
    }
    resolution = 0.5 * 10.0 ** -max(_decimals(c) for k in ("x", "y") for c in TABLE1[k].value)
    tx, ty = settling_time(fm.leader_gains.x), settling_time(fm.leader_gains.y)
    rows.append(
        _row(
            "Fig. 4: the leader 'reaches the desired trajectory in about 0 s' "
            "(largest position error over 0-15 s)",
            "about 0 s",
            worst,
            "agrees" if max(lead_max, float(other.max_error)) < resolution else "erratum",
            "the leader starts at its planned position, at rest, so its error stays far below "
            f"the {1e3 * resolution:.3g} mm to which Table 1 prints positions from either start "
            "heading (former E18, withdrawn); from an initial position error the gains would "
            "take longer (next row), a case the paper does not report",
            **{
                **closed,
                "start": "the leader at Table 1's (0, 0), at rest, at theta0 = 0 rad (Table 1) "
                f"and, named apart, at Fig. 3's fitted {fitted_heading:.4f} rad",
            },
        )
    )
    rows.append(
        _row(
            "eq. (29) with the leader's gains: 2 % settling time from e(0) = 1, e'(0) = 0 "
            "(s, x and y; not a claim of the paper)",
            "not reported",
            (round(tx, 2), round(ty, 2)),
            "unverifiable",
            "closed-form settling time (errata.settling_time); the x poles -0.5 +- 1.32j decay "
            "slowly. The paper's runs start on the plan, so it reports no such time",
            gains="leader, Sect. 4A",
        )
    )
    for i, name in enumerate(res.names):
        fig = "Fig. 4" if i == 0 else "Fig. 9"
        err = float(res.final_error[i])
        rows.append(
            _row(
                f"{fig}: {name} tracking error converges to zero (m at 15 s)",
                "converges to zero",
                err,
                "agrees" if err < 1e-3 else "erratum",
                f"largest error over the run {float(res.max_error[i]):.3g} m",
                **closed,
            )
        )
    for i, name in enumerate(res.names[1:], start=1):
        d, b = float(res.distance_error[-1, i]), float(res.bearing_error[-1, i])
        ok = abs(d) < 1e-3 and abs(b) < 1e-3
        rows.append(
            _row(
                f"Fig. 10: {name} distance / bearing errors converge (m, rad at 15 s)",
                "converge to zero",
                (d, b),
                "agrees" if ok else "erratum",
                "measured to the leader's actual pose",
                **closed,
            )
        )
    resid = [error_dynamics_residual(res, i, fm.gains[i]) for i in range(len(res.names))]
    rel = tuple(float(f"{r / s:.3g}") for r, s in resid)
    rows.append(
        _row(
            "eqs. (29), (35): simulated errors obey e'' + rho1 e' + rho0 e = 0 "
            "(residual / term size)",
            "exact linear error dynamics",
            rel,
            "agrees" if max(rel) < 1e-3 else "erratum",
            "central differences, leaving out samples near the 1/v guard; "
            "leader, follower1, follower2",
            **closed,
        )
    )

    # Sect. 3C: "asymptotically stable for all disturbances"
    steady = {
        f"{robot} {axis}": round(-1.0 / getattr(gains(robot), axis).rho0, 4)
        for robot in GAINS
        for axis in ("x", "y")
    }
    rows.append(
        _row(
            "Sect. 3C: the error is 'asymptotically stable for all disturbances' (steady error "
            "per unit constant acceleration disturbance, m per m/s^2)",
            "asymptotically stable for all disturbances",
            steady,
            "erratum",
            "a constant disturbance w gives e'' + rho1 e' + rho0 e = -w, so e -> -w/rho0, not 0 "
            "(dcgain of Gains.error_system; errata E21)",
            gains="[rho0, rho1] per flat output as printed in Sect. 4",
        )
    )

    # v = 0: eq. (20) needs v != 0, the plan starts and ends at rest
    det = tuple(float(state[k, 3]) for k in (0, 1))  # det of eq. (20)'s matrix is v
    guard = float(res.guarded[:, 0].mean() * DURATION.value)
    rows.append(
        _row(
            "eq. (20): the map is invertible only for v != 0, yet the plan starts and "
            "ends at v = 0 (det at t = 0, 15 s)",
            "v != 0 required; v = 0 at both ends (Table 1)",
            det,
            "erratum",
            f"omitted by the paper; flatlab bounds 1/v below v_floor = "
            f"{ControllerConfig().v_floor:g} m/s (the leader spends {guard:.2f} s there)",
            plan=_PLAN,
        )
    )

    # Fig. 3: the leader's open loop
    ref_l = {
        "plan's wheel speeds": "eq. (2) with the nominal r, b, applied without feedback",
        **sim,
    }
    nominal = {
        "theta0 = 0 (Table 1)": _r(_open_loop_end(traj, 0.0, (1, 1), RobotParams(), dt)),
        f"theta0 = {ph:.4f} (path)": _r(_open_loop_end(traj, ph, (1, 1), RobotParams(), dt)),
    }
    rows.append(
        _row(
            "Fig. 3: open-loop end point of the nominal robot (m)",
            OPEN_LOOP_END.value,
            nominal,
            "unverifiable",
            "the paper does not say what makes its open loop drift; the exact robot "
            "reaches neither (0.78, 1.25) nor anything near it. A cause fitted to the end point "
            "reaches it by construction, so it cannot be checked (former E20, withdrawn)",
            **ref_l,
        )
    )
    fam = open_loop_family(dt=dt)
    main = fam[0]
    rows.append(
        _row(
            "Fig. 3: open-loop start heading (rad)",
            "Table 1: theta = 0",
            {"path heading": round(ph, 4), "equal-radii member": round(main.initial_heading, 4)},
            "assumption",
            f"the equal-radii member starts {main.heading_from_path:.4f} rad from the "
            f"path heading, i.e. {main.heading_from_table1:.4f} rad from Table 1's "
            "theta = 0; the closed-loop rows start at theta0 = 0",
            **ref_l,
        )
    )
    for k, fit in enumerate(fam, start=1):
        rows.append(
            _row(
                f"Fig. 3: open-loop end point (m), fitted member {k} of {len(fam)}",
                OPEN_LOOP_END.value,
                _r(fit.end_point),
                "fitted",
                fit.describe() + "; two unknowns fitted to the two reported numbers",
                start_heading=f"{fit.initial_heading:.4f} rad",
                heading_from_path=f"{fit.heading_from_path:+.4f} rad",
                heading_from_table1=f"{fit.heading_from_table1:+.4f} rad",
                wheel_scale=_r(fit.wheel_scale),
                axle_length_b=fit.axle_length,
                **ref_l,
            )
        )

    # Figs. 6-8: the followers' open loop
    xy = init[:, :2]
    runs = {
        "nominal robots, theta0 = 0": open_loop_formation(
            fm, initial_xy=xy, heading_error=-ph, dt=dt
        ),
        "equal-radii member on every robot": open_loop_formation(
            fm,
            initial_xy=xy,
            heading_error=main.heading_from_path,
            wheel_scale=main.wheel_scale,
            dt=dt,
        ),
    }
    open_ = {"start": "Table 2's initial positions", "perturbations": "; ".join(runs), **ref_l}
    for i, name in enumerate(fm.names[1:], start=1):
        miss = {
            k: round(float(np.hypot(*(r.state[-1, i, :2] - r.reference[-1, i, :, 0]))), 4)
            for k, r in runs.items()
        }
        ok = min(miss.values()) > 0.05
        rows.append(
            _row(
                f"Fig. 6: {name} fails to track open loop (miss at 15 s, m)",
                "fails to track",
                miss,
                "agrees" if ok else "assumption",
                "misses of more than 5 cm under both perturbations",
                **open_,
            )
        )
    for i, name in enumerate(fm.names[1:], start=1):
        fig = "Fig. 7" if i == 1 else "Fig. 8"
        errs = {
            k: {
                "t = 0": _r((r.distance_error[0, i], r.bearing_error[0, i])),
                "t = 15 s": _r((r.distance_error[-1, i], r.bearing_error[-1, i])),
            }
            for k, r in runs.items()
        }
        rows.append(
            _row(
                f"{fig}: {name} distance / bearing errors do not converge (open loop, m, rad)",
                "do not converge to zero; out of formation",
                errs,
                "assumption",
                "the same perturbation on identical robots moves the formation rigidly, so the "
                "errors keep the values Table 2's start positions give them (for follower 1 the "
                "distance of its initial row is off its d_ref, see the Table 2 rows); whether "
                "they grow, as the paper's figures suggest, depends on how its followers were "
                "perturbed, which the paper does not say",
                **open_,
            )
        )

    rows.append(
        _row(
            "Sects. 1, 5: flatness 'significantly reduces the computational cost'",
            "no figure given",
            "measured for flatlab in notebook 10",
            "unverifiable",
            "the paper reports no timing or operation count to compare with",
        )
    )
    return rows
