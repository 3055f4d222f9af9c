"""The paper's scenario and every value it reports, as data with sources.

"Multiple Mobile Robotic Formation Control Based on Differential Flatness"
(Sects. 3-4): one leader on the rest-to-rest quintic of eq. (24) (Table 1),
two followers at the distances and bearings of Table 2, the gains of Sect. 4.
Notebooks, tests and the ``flatlab paper`` command read the numbers from here;
:func:`reproduction_table` sets each against what flatlab computes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .formation import Follower, Formation, separation_bearing
from .tracking import FlatGains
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
    "OpenLoopFit",
    "fit_open_loop",
    "reproduction_table",
]


@dataclass(frozen=True)
class Reported:
    """A value as the paper reports it, with where it appears."""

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
    """The Sect. 4 gains of ``robot`` ("leader", "follower1", "follower2") as :class:`FlatGains`."""
    if robot not in GAINS:
        raise ValueError(f"robot must be one of {tuple(GAINS)}, got {robot!r}")
    g = GAINS[robot].value
    return FlatGains.from_pairs(g["x"], g["y"])


def leader_trajectory(**kwargs) -> PolynomialTrajectory:
    """The leader's flat trajectory: Table 1's positions, rest to rest in 15 s.

    Without arguments this is eq. (24). Keyword arguments go to
    :func:`flatlab.trajectory.rest_to_rest` (e.g. ``heading0=0, headingf=0`` for
    the degree-7 trajectory that meets Table 1's headings).
    """
    return rest_to_rest(LEADER_START.value, LEADER_GOAL.value, DURATION.value, **kwargs)


def formation(
    *, bearing_frame: str = "leader", reference: str = "planned", **trajectory_kwargs
) -> Formation:
    """The paper's three-robot formation (Table 2 slots, Sect. 4 gains)."""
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
    """
    pts = [LEADER_START.value] + [TABLE2[n].value["initial"] for n in ("follower1", "follower2")]
    return np.array([[x, y, theta] for x, y in pts])


def table2_consistency() -> list[dict]:
    """Check each Table 2 row against its own distance and bearing columns.

    For each follower and each end (initial, final) the separation and bearing
    implied by the printed positions are computed (inverse of eq. 10) with two
    leader headings: Table 1's ``theta = 0`` and the quintic's actual heading
    ``atan2(0.5, 1.5)``. Also the positions the slot implies. A row is
    *consistent* when the implied distance is within 0.01 m and the bearing
    within 0.01 rad of the printed columns.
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
                    }
                )
    return rows


@dataclass(frozen=True)
class OpenLoopFit:
    """Perturbation that reproduces the paper's open-loop end point (Fig. 3).

    Attributes
    ----------
    model : str
        ``"heading+radius"``: an initial heading error ``p[0]`` (rad, relative
        to the path heading) and a common wheel-radius scale ``p[1]``.
        ``"table1+differential"``: Table 1's start heading 0 and separate
        right/left wheel-radius scales ``p``.
    parameters : tuple of float
    initial_heading : float
        Start heading used, rad.
    wheel_scale : tuple of float
        True/nominal radius, right and left.
    end_point : tuple of float
        Simulated open-loop end point, m.
    residual : float
        Distance to the reported end point, m.
    """

    model: str
    parameters: tuple
    initial_heading: float
    wheel_scale: tuple
    end_point: tuple
    residual: float


@lru_cache(maxsize=8)
def fit_open_loop(model: str = "heading+radius", *, dt: float = 0.01) -> OpenLoopFit:
    """Fit a two-parameter perturbation to the reported open-loop end point (0.78, 1.25) m.

    The paper does not state why its open-loop run drifts. Each model has two
    unknowns for the two reported coordinates; they are found with
    ``scipy.optimize.least_squares`` on flatlab's open-loop simulation (the
    plan's wheel speeds applied to the perturbed robot). The fit is
    deterministic and cached.
    """
    from scipy.optimize import least_squares

    from .simulate import simulate_open_loop

    traj = leader_trajectory()
    path_heading = heading_at_rest(traj)[0]
    target = np.array(OPEN_LOOP_END.value)

    def setup(p):
        if model == "heading+radius":
            return path_heading + p[0], (p[1], p[1])
        if model == "table1+differential":
            return 0.0, (p[0], p[1])
        raise ValueError(f"model must be 'heading+radius' or 'table1+differential', got {model!r}")

    def end(p):
        heading, scale = setup(p)
        _, poses = simulate_open_loop(
            traj, dt=dt, initial=[[0.0, 0.0, heading]], wheel_scale=[scale]
        )
        return poses[-1, 0, :2]

    p0 = np.array([0.5, 1.0]) if model == "heading+radius" else np.array([1.1, 1.0])
    setup(p0)  # validates model
    sol = least_squares(lambda p: end(p) - target, p0, xtol=1e-12, ftol=1e-12)
    heading, scale = setup(sol.x)
    e = end(sol.x)
    return OpenLoopFit(
        model=model,
        parameters=tuple(float(v) for v in sol.x),
        initial_heading=float(heading),
        wheel_scale=tuple(float(s) for s in scale),
        end_point=tuple(float(v) for v in e),
        residual=float(np.hypot(*(e - target))),
    )


def _significant_digits(printed: float) -> int:
    """Significant digits of a number as printed (``0.004444`` -> 4, ``1.185e-05`` -> 4)."""
    mantissa = repr(abs(printed)).split("e")[0].replace(".", "").lstrip("0")
    return max(len(mantissa), 1)


def _row(quantity, paper, flatlab, agrees, note=""):
    return {"quantity": quantity, "paper": paper, "flatlab": flatlab, "agrees": agrees,
            "note": note}


def reproduction_table(*, dt: float = 0.01) -> list[dict]:
    """Every quantity the paper reports against flatlab's value.

    Each row: ``quantity``, ``paper`` (as printed), ``flatlab`` (computed now),
    ``agrees`` (bool, or None where no comparison is possible) and ``note``.
    """
    from .simulate import simulate_formation

    rows = []
    traj = leader_trajectory()
    for axis in ("x", "y"):
        printed = EQ24[axis].value
        ours = traj.coefficients[0 if axis == "x" else 1, [5, 4, 3]]
        for power, p, q in zip((5, 4, 3), printed, ours, strict=True):
            digits = _significant_digits(p)
            agrees = float(f"{q:.{digits}g}") == p
            rows.append(_row(f"eq. (24) {axis}: t^{power} coefficient", p, float(q), agrees,
                             f"flatlab rounded to the printed {digits} significant digits"))
    h0, hf = heading_at_rest(traj)
    rows.append(_row("Table 1 theta at t = 0, 15 s (rad)", TABLE1["theta"].value,
                     (round(h0, 4), round(hf, 4)), False,
                     "erratum: a rest-to-rest quintic is a straight line, heading atan2(0.5, 1.5) "
                     "throughout; leader_trajectory(heading0=0, headingf=0) meets theta = 0"))
    state, inputs = traj.state(np.array([traj.t0, traj.tf]))
    for k, name in ((0, "x"), (1, "y"), (3, "v")):
        val = tuple(float(np.round(state[i, k], 6)) for i in range(2))
        rows.append(_row(f"Table 1 {name} at t = 0, 15 s", TABLE1[name].value, val,
                         bool(np.allclose(val, TABLE1[name].value, atol=1e-9))))
    for k, name in ((0, "u_bar"), (1, "omega")):
        val = tuple(float(np.round(inputs[i, k], 6)) for i in range(2))
        rows.append(_row(f"Table 1 {name} at t = 0, 15 s", TABLE1[name].value, val,
                         bool(np.allclose(val, TABLE1[name].value, atol=1e-9))))
    for row in table2_consistency():
        rows.append(_row(
            f"Table 2 {row['robot']} {row['end']} position vs its l, phi "
            f"({row['leader_heading']})",
            row["printed_position"], row["slot_position"], row["consistent"],
            f"implied l = {row['implied_distance']:.4f} m, phi = {row['implied_bearing']:.4f} rad",
        ))
    fit = fit_open_loop(dt=dt)
    rows.append(_row("Fig. 3 open-loop end point (m)", OPEN_LOOP_END.value,
                     tuple(round(v, 4) for v in fit.end_point), fit.residual < 1e-3,
                     f"fitted: heading error {fit.parameters[0]:.4f} rad, wheel radius x "
                     f"{fit.parameters[1]:.4f} (assumption; the paper gives no cause)"))
    for robot in GAINS:
        g = gains(robot)
        poles = [complex(round(p.real, 4), round(p.imag, 4)) for p in
                 np.concatenate([g.x.poles(), g.y.poles()])]
        rows.append(_row(f"{robot} gains -> error poles (x, x, y, y)", GAINS[robot].value,
                         tuple(str(p) for p in poles), None, "all in the open left half-plane"))
    res = simulate_formation(formation(), initial=table2_initial_poses(), dt=dt)
    for i, name in enumerate(res.names):
        rows.append(_row(f"{name} final tracking error at 15 s (m), Figs. 4, 9",
                         "converges to zero", float(res.final_error[i]),
                         bool(res.final_error[i] < 1e-3)))
        if i:
            rows.append(_row(f"{name} final distance / bearing error (m, rad), Fig. 10",
                             "converge to zero",
                             (float(res.distance_error[-1, i]), float(res.bearing_error[-1, i])),
                             bool(abs(res.distance_error[-1, i]) < 1e-3
                                  and abs(res.bearing_error[-1, i]) < 1e-3)))
    return rows
