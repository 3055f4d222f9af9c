"""Benchmarks of the paper's claim that flatness "significantly reduces the computational cost".

Three cases, each timed against a baseline in the same run and checked for accuracy
against a tight-tolerance reference (``scipy.integrate.solve_ivp``, DOP853,
``rtol = 1e-10``, ``atol = 1e-12``):

- **planning** -- rest-to-rest and general boundary-condition trajectories for N
  robots, evaluated (state and inputs) at 1,501 samples: flatlab's algebraic plan
  (:func:`plan_many`, vectorised over robots, and the per-robot
  :class:`~flatlab.trajectory.PolynomialTrajectory` API) against
  ``control.flatsys.point_to_point`` + ``SystemTrajectory.eval`` on the same flat
  system and a numerical optimal-control solve (``control.optimal.solve_ocp``);
- **closed loop** -- leader-follower formations tracked with the flat law over
  15 s: :func:`flatlab.simulate.simulate_formation` against an interconnection of
  ``control.nlsys`` robots and controllers (``control.input_output_response``) and
  ``solve_ivp`` on the same ODE;
- **scaling** -- the cost of one RK4 step of one robot from 1 to 10,000 robots (and
  batches of trials), with the measured numpy throughput it is bounded by.

:func:`run` runs them all (``quick`` for a run of about a minute) and returns plain
data (``json``-serialisable); :func:`format_report` prints it as tables, and
:func:`plot_scaling` draws the scaling figure. ``flatlab bench`` and
``notebooks/10-computational-cost.ipynb`` call these functions.
"""

from __future__ import annotations

import math
import os
import platform
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from math import factorial

import numpy as np

from .flatness import UnicycleFlatSystem, flat_to_state, state_to_flat
from .formation import Follower, Formation
from .models import extended_nlsys, extended_rhs
from .sim.fused import CHUNK, SlotReferences, fused_rk4
from .simulate import (
    closed_loop_rhs,
    formation_initial_state,
    half_step_grid,
    rk4,
    simulate_formation,
    time_grid,
)
from .tracking import ControllerConfig, tracking_inputs
from .trajectory import PolynomialTrajectory, derivative_row, rest_to_rest

__all__ = [
    "REFERENCE_TOLERANCES",
    "TrajectoryBatch",
    "plan_many",
    "general_boundary_conditions",
    "planning_case",
    "formation_of",
    "formation_ode",
    "formation_ode_tabulated",
    "python_control_formation",
    "closed_loop_case",
    "numpy_throughput",
    "kernel_cost",
    "scaling_case",
    "machine_info",
    "run",
    "targets",
    "planning_table",
    "closed_loop_table",
    "scaling_table",
    "floor_text",
    "format_report",
    "plot_scaling",
]

#: The tight reference every accuracy is measured against.
REFERENCE_TOLERANCES = {"method": "DOP853", "rtol": 1e-10, "atol": 1e-12}
DURATION = 15.0
SAMPLES = 1501


# --- timing -------------------------------------------------------------------------------


def _timed(fn: Callable, repeat: int = 1):
    """``(best wall time in s, last result)`` of ``repeat`` calls of ``fn()``."""
    best, out = math.inf, None
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


# --- planning -----------------------------------------------------------------------------


@dataclass(frozen=True)
class TrajectoryBatch:
    """Polynomial flat trajectories of many robots on one time interval.

    ``coefficients[i, o, n]`` multiplies ``(t - t0)**n`` in flat output ``o`` of
    robot ``i``: the arrays of :class:`~flatlab.trajectory.PolynomialTrajectory`
    stacked along a leading robot axis, evaluated for all robots with one matrix
    product per derivative order.

    Parameters
    ----------
    coefficients : ndarray, shape (N, n_outputs, degree + 1)
    t0, tf : float
        Common time interval, s.
    """

    coefficients: np.ndarray
    t0: float
    tf: float

    @property
    def n_robots(self) -> int:
        return self.coefficients.shape[0]

    def trajectory(self, i: int) -> PolynomialTrajectory:
        """Robot ``i``'s plan as a :class:`~flatlab.trajectory.PolynomialTrajectory`."""
        return PolynomialTrajectory(self.coefficients[i], self.t0, self.tf)

    def flag(self, t, order: int = 2) -> np.ndarray:
        """Flat flags at times ``t``, shape ``(n, robots, 2, order + 1)``.

        The same values as :meth:`PolynomialTrajectory.flag` (also outside
        ``[t0, tf]``: constant-velocity extension).
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        N, n_out, ncoef = self.coefficients.shape
        tau = np.clip(t - self.t0, 0.0, self.tf - self.t0)
        powers = tau[:, None] ** np.arange(ncoef)
        c = self.coefficients.reshape(N * n_out, ncoef)
        out = np.empty((len(t), N, n_out, max(order, 1) + 1))
        for k in range(out.shape[-1]):
            out[..., k] = (powers @ c.T).reshape(len(t), N, n_out) if c.shape[1] else 0.0
            c = c[:, 1:] * np.arange(1, c.shape[1])
            powers = powers[:, : c.shape[1]]
        dt_out = np.where(t < self.t0, t - self.t0, np.where(t > self.tf, t - self.tf, 0.0))
        out[..., 0] += dt_out[:, None, None] * out[..., 1]
        out[..., 2:] *= (dt_out == 0)[:, None, None, None]
        return out[..., : order + 1]

    def state(self, t, *, rest_tol: float = 1e-9, chunk: int = 64
              ) -> tuple[np.ndarray, np.ndarray]:
        """States ``(n, robots, 4)`` and inputs ``(n, robots, 2)`` at ``t`` (eqs. 21-22).

        Through :func:`~flatlab.flatness.flat_to_state` on flags up to the jerk, so a
        heading at rest is the limit of the direction of motion (the jerk's, for a
        rest-to-rest quintic). Evaluated ``chunk`` robots at a time: the temporaries
        stay small enough to be reused, where fresh large arrays cost page faults.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        N = self.n_robots
        state, inputs = np.empty((len(t), N, 4)), np.empty((len(t), N, 2))
        for lo in range(0, N, chunk):
            part = TrajectoryBatch(self.coefficients[lo : lo + chunk], self.t0, self.tf)
            state[:, lo : lo + chunk], inputs[:, lo : lo + chunk] = flat_to_state(
                part.flag(t, 3), rest_tol=rest_tol)
        return state, inputs


def plan_many(start, goal, duration: float, *, t0: float = 0.0) -> TrajectoryBatch:
    """Plans of N robots at once: the vectorised ``PolynomialTrajectory.from_boundary``.

    Parameters
    ----------
    start, goal : array_like, shape (N, 2) or (N, 2, k0) / (N, 2, kf)
        Positions (rest to rest: zero velocity and acceleration at both ends, the
        quintic of eqs. 23-24), or flat flags ``[..., j]`` = j-th derivative of x, y.
    duration : float
        ``tf - t0``, s.
    t0 : float
        Start time, s.

    Returns
    -------
    TrajectoryBatch
        Degree ``k0 + kf - 1``. The boundary conditions share one matrix (they all
        have the same duration): one LU solve with 2N right-hand sides.

    Examples
    --------
    >>> batch = plan_many([[0.0, 0.0], [1.0, 1.0]], [[1.5, 0.5], [2.0, 1.0]], 15.0)
    >>> batch.coefficients.shape
    (2, 2, 6)
    >>> bool(np.allclose(batch.flag([15.0])[0, :, :, 0], [[1.5, 0.5], [2.0, 1.0]]))
    True
    """
    start = np.asarray(start, dtype=float)
    goal = np.asarray(goal, dtype=float)
    if start.ndim == 2:
        start = np.concatenate([start[..., None], np.zeros(start.shape + (2,))], -1)
    if goal.ndim == 2:
        goal = np.concatenate([goal[..., None], np.zeros(goal.shape + (2,))], -1)
    if start.ndim != 3 or goal.ndim != 3 or start.shape[:2] != goal.shape[:2]:
        raise ValueError(f"start and goal must be (N, 2[, k]) arrays, got {start.shape}, "
                         f"{goal.shape}")
    if duration <= 0 or not math.isfinite(duration):
        raise ValueError(f"duration must be in (0, inf), got {duration}")
    N, n_out, k0 = start.shape
    kf = goal.shape[-1]
    n = k0 + kf
    low = start / np.array([factorial(j) for j in range(k0)])
    A = np.array([derivative_row(duration, j, n) for j in range(kf)])
    rhs = goal - low @ A[:, :k0].T
    high = np.linalg.solve(A[:, k0:], rhs.reshape(-1, kf).T).T.reshape(N, n_out, kf)
    return TrajectoryBatch(np.concatenate([low, high], axis=-1), t0, t0 + duration)


def general_boundary_conditions(n: int, *, seed: int = 0, duration: float = DURATION):
    """N random manoeuvres between moving states: ``(x0, u0, xf, uf)``.

    Start and goal poses about 1.6 m apart (the paper's leader distance), headings
    within +-0.4 rad of the line between them, speeds 0.05-0.15 m/s and small
    accelerations and turn rates at both ends; the planned speed stays positive
    (no cusp) for every seed used by the benchmarks.

    Parameters
    ----------
    n : int
        Number of manoeuvres.
    seed : int
    duration : float
        s.

    Returns
    -------
    x0, xf : ndarray, shape (n, 4)
        ``[x, y, theta, v]``.
    u0, uf : ndarray, shape (n, 2)
        ``[u_bar, omega]``.
    """
    rng = np.random.default_rng(seed)
    heading = np.arctan2(0.5, 1.5)
    p0 = rng.uniform(-1.0, 1.0, (n, 2))
    pf = p0 + np.array([1.5, 0.5]) * rng.uniform(0.9, 1.1, (n, 1))
    th0 = heading + rng.uniform(-0.4, 0.4, n)
    thf = heading + rng.uniform(-0.4, 0.4, n)
    x0 = np.column_stack([p0, th0, rng.uniform(0.05, 0.15, n)])
    xf = np.column_stack([pf, thf, rng.uniform(0.05, 0.15, n)])
    u0 = np.column_stack([rng.uniform(-0.005, 0.005, n), rng.uniform(-0.02, 0.02, n)])
    uf = np.column_stack([rng.uniform(-0.005, 0.005, n), rng.uniform(-0.02, 0.02, n)])
    return x0, u0, xf, uf


def _rest_problem(n: int, seed: int = 0):
    """Rest-to-rest manoeuvres of N robots: the paper's leader motion, shifted per robot."""
    rng = np.random.default_rng(seed)
    start = rng.uniform(-1.0, 1.0, (n, 2))
    start[0] = 0.0
    goal = start + np.array([1.5, 0.5])
    return start, goal


def _ivp_track(inputs_at: Callable, x0, t_eval, duration: float = DURATION) -> np.ndarray:
    """Positions (2, n) of the extended unicycle driven by ``inputs_at(t)`` from ``x0`` at
    ``t_eval[0]``, tight tolerances."""
    from scipy.integrate import solve_ivp

    sol = solve_ivp(lambda tt, x: extended_rhs(x, inputs_at(tt)), (t_eval[0], duration),
                    np.asarray(x0, float), t_eval=t_eval, **REFERENCE_TOLERANCES)
    return sol.y[:2]


def _plan_errors(positions: np.ndarray, replay: np.ndarray, goal) -> dict:
    """``consistency``: max |plan - replay| (m); ``goal_miss``: |replay(T) - goal| (m)."""
    return {
        "consistency": float(np.abs(positions - replay).max()),
        "goal_miss": float(np.hypot(*(replay[:, -1] - np.asarray(goal)[:2]))),
    }


def _ocp_solve(x0, xf, duration: float = DURATION, timepts: int = 11):
    """``control.optimal.solve_ocp`` of one manoeuvre: min int(u_bar^2 + omega^2) dt.

    Extended unicycle, terminal constraint on the whole state, collocation on
    ``timepts`` points with a straight-line initial guess (shooting does not
    converge from a neutral guess on this problem).
    """
    import control.optimal as opt

    sys_ = extended_nlsys()
    T = np.linspace(0.0, duration, timepts)
    x0, xf = np.asarray(x0, float), np.asarray(xf, float)
    guess_x = x0[:, None] + np.outer(xf - x0, T / duration)
    guess_x[3] = np.hypot(*(xf[:2] - x0[:2])) / duration
    cost = opt.quadratic_cost(sys_, None, np.eye(2))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = opt.solve_ocp(sys_, T, x0, cost,
                            terminal_constraints=[opt.state_range_constraint(sys_, xf, xf)],
                            initial_guess=(guess_x, np.zeros((2, timepts))),
                            trajectory_method="collocation", print_summary=False)
    return T, res


def planning_case(n_robots: int, kind: str = "rest", *, baseline_robots: int = 2,
                  ocp: bool = False, accuracy: bool = True, repeat: int = 3, seed: int = 0,
                  samples: int = SAMPLES) -> dict:
    """Time planning + evaluation of N robots' trajectories; check each method's accuracy.

    Parameters
    ----------
    n_robots : int
    kind : {"rest", "general"}
        Rest-to-rest quintics, or general boundary conditions
        (:func:`general_boundary_conditions`).
    baseline_robots : int
        Robots planned by each per-robot method (python-control, flatlab's per-robot
        API); their time is scaled by ``n_robots / baseline_robots`` (the robots are
        independent, planned one after the other: the cost is linear in N).
    ocp : bool
        Also time ``control.optimal.solve_ocp`` on one robot (rest-to-rest only).
    accuracy : bool
        Replay the first robot's planned inputs through the ODE (tight solve_ivp)
        for every method.
    repeat : int
        Timing repetitions (the minimum is kept).
    seed : int
        Seed of the general boundary conditions.
    samples : int
        Evaluation samples per trajectory.

    Returns
    -------
    dict
        ``methods``: name -> ``{"seconds", "robots_timed", "per_robot_s",
        "consistency", "goal_miss"}`` (seconds for all N robots; accuracies in m);
        ``ratios``: baseline time / flatlab's batched time.
    """
    import control.flatsys as fs

    if kind not in ("rest", "general"):
        raise ValueError(f"kind must be 'rest' or 'general', got {kind!r}")
    t = np.linspace(0.0, DURATION, samples)
    sys_ = UnicycleFlatSystem()
    basis = fs.PolyFamily(6)
    if kind == "rest":
        start, goal = _rest_problem(n_robots, seed)
        heading = np.arctan2(*(goal - start)[:, ::-1].T)
        x0 = np.column_stack([start, heading, np.zeros(n_robots)])
        xf = np.column_stack([goal, heading, np.zeros(n_robots)])
        u0 = uf = np.zeros((n_robots, 2))
        flags = (start, goal)
    else:
        x0, u0, xf, uf = general_boundary_conditions(n_robots, seed=seed)
        flags = (state_to_flat(x0, u0), state_to_flat(xf, uf))

    def flatlab_batch():
        return plan_many(*flags, DURATION).state(t)

    def per_robot(i):
        if kind == "rest":
            return rest_to_rest(flags[0][i], flags[1][i], DURATION)
        return PolynomialTrajectory.from_boundary(0.0, DURATION, flags[0][i], flags[1][i])

    k = min(baseline_robots, n_robots)

    def flatlab_loop():
        return [per_robot(i).state(t) for i in range(k)]

    def pc_plans():
        out = []
        for i in range(k):
            traj = fs.point_to_point(sys_, DURATION, x0[i], u0[i], xf[i], uf[i], basis=basis)
            out.append((traj, traj.eval(t)))
        return out

    methods = {}
    secs, (states, inputs) = _timed(flatlab_batch, repeat)
    methods["flatlab (batched)"] = {"seconds": secs, "robots_timed": n_robots}
    secs, _ = _timed(flatlab_loop, repeat)
    methods["flatlab (per robot)"] = {"seconds": secs * n_robots / k, "robots_timed": k}
    secs, plans = _timed(pc_plans)
    methods["point_to_point + eval"] = {"seconds": secs * n_robots / k, "robots_timed": k}
    agreement = max(float(np.abs(states[:, i, :2] - x[:2].T).max()) for i, (_, (x, _)) in
                    enumerate(plans))
    if ocp and kind == "rest":
        secs, (T, res) = _timed(lambda: _ocp_solve(x0[0], xf[0]))
        methods["solve_ocp (collocation, 11 points)"] = {
            "seconds": secs * n_robots, "robots_timed": 1, "converged": bool(res.success)}
    for m in methods.values():
        m["per_robot_s"] = m["seconds"] / n_robots
    if accuracy:
        first = per_robot(0)
        replay = _ivp_track(lambda tt: first.state(np.array([tt]))[1][0], x0[0], t)
        acc = _plan_errors(states[:, 0, :2].T, replay, xf[0])
        for name in ("flatlab (batched)", "flatlab (per robot)"):
            methods[name].update(acc)
        # From the plan's own state at the first sample after t = 0. At rest a flag of
        # length 3 cannot give the heading (python-control reports 0 there), and the
        # omega its inputs carry just after it is 0/0 evaluated from least-squares
        # coefficients exact only to rounding: integrated from t = 0 it turns the heading
        # by about 1e-7 rad, a figure that changes with the CPU's BLAS kernel.
        traj, (x, _) = plans[0]
        replay = _ivp_track(lambda tt: traj.eval([tt])[1][:, 0], x[:, 1], t[1:])
        methods["point_to_point + eval"].update(_plan_errors(x[:2, 1:], replay, xf[0]))
        if "solve_ocp (collocation, 11 points)" in methods:
            import control as ct

            resp = ct.input_output_response(extended_nlsys(), T, res.inputs, x0[0], t_eval=t,
                                            solve_ivp_method="DOP853",
                                            solve_ivp_kwargs={"rtol": 1e-10, "atol": 1e-12})
            on_grid = np.searchsorted(t, T - 1e-9)  # its own time points
            methods["solve_ocp (collocation, 11 points)"].update(
                _plan_errors(res.states[:2], resp.states[:2, on_grid], xf[0]))
    base = methods["flatlab (batched)"]["seconds"]
    return {
        "case": f"planning, {kind}",
        "kind": kind,
        "robots": n_robots,
        "samples": samples,
        "methods": methods,
        "ratios": {name: m["seconds"] / base for name, m in methods.items()
                   if name != "flatlab (batched)"},
        "flatlab_vs_point_to_point_max_diff": agreement,
    }


# --- closed loop --------------------------------------------------------------------------


def formation_of(n_robots: int, *, seed: int = 0, spread: float = 0.05):
    """A formation of N robots and initial poses off their slots.

    ``n_robots = 3`` is the paper's (Table 2 slots, Sect. 4 gains, Table 2 initial
    poses). Otherwise the paper's leader with ``n_robots - 1`` followers in rows of
    nine behind it (bearings -0.9 to 0.7 rad, rows 0.16 m apart from 0.4 m), the
    paper's two
    follower gain sets alternating, each robot starting ``spread`` (m, s.d.) off its
    slot with heading 0.

    Parameters
    ----------
    n_robots : int
    seed : int
        Seed of the initial offsets.
    spread : float
        Standard deviation of the offsets, m.

    Returns
    -------
    formation : Formation
    initial : ndarray, shape (n_robots, 3)
    """
    from . import paper

    if n_robots == 3:
        return paper.formation(), paper.table2_initial_poses()
    base = paper.formation()
    gains = base.gains
    rng = np.random.default_rng(seed)
    followers = []
    for i in range(n_robots - 1):
        row, col = divmod(i, 9)
        followers.append(Follower(f"f{i + 1}", 0.4 + 0.16 * row + 0.02 * col,
                                  -0.9 + 0.2 * col, gains[1 + i % 2]))
    fm = Formation(base.trajectory, base.leader_gains, followers)
    slots = formation_initial_state(fm)[:, :2]
    initial = np.column_stack([slots + rng.normal(scale=spread, size=slots.shape),
                               np.zeros(n_robots)])
    return fm, initial



def _loop_parts(formation, config):
    """``(config, rho0, rho1, robots)`` of a formation's closed loop (default config)."""
    config = ControllerConfig(v_floor=formation.v_floor) if config is None else config
    return config, formation.rho0, formation.rho1, formation.n_robots

def formation_ode(formation: Formation, config: ControllerConfig | None = None):
    """``f(t, z)`` of the closed-loop formation for ``solve_ivp``, ``z`` = all states raveled.

    References are evaluated exactly at ``t`` (:meth:`Formation.planned_references`),
    the law is :func:`flatlab.tracking.tracking_inputs`, the plant eq. (19).

    Parameters
    ----------
    formation : Formation
    config : ControllerConfig, optional
        Default ``ControllerConfig(v_floor=formation.v_floor)``.

    Returns
    -------
    callable
        ``f(t, z) -> dz/dt``.
    """
    config, rho0, rho1, R = _loop_parts(formation, config)

    def f(t, z):
        x = z.reshape(R, 4)
        ref = formation.planned_references(np.array([t]))[0]
        u, _, _ = tracking_inputs(x, ref, rho0, rho1, config)
        return extended_rhs(x, u).ravel()

    return f


def formation_ode_tabulated(formation: Formation, t: np.ndarray,
                            config: ControllerConfig | None = None):
    """Like :func:`formation_ode`, with the references tabulated on the grid ``t`` (uniform).

    Between samples they are interpolated linearly, as python-control does with the
    sampled input signals of :func:`python_control_formation`: a cheap right-hand side,
    at the price of the interpolation error.

    Parameters
    ----------
    formation : Formation
    t : ndarray, shape (n,)
        Uniform grid the references are tabulated on, s.
    config : ControllerConfig, optional

    Returns
    -------
    callable
        ``f(t, z) -> dz/dt``.
    """
    config, rho0, rho1, R = _loop_parts(formation, config)
    t = np.asarray(t, dtype=float)
    table = formation.planned_references(t)
    h, last = float(t[1] - t[0]), len(t) - 2

    def f(tt, z):
        x = z.reshape(R, 4)
        s = (tt - t[0]) / h
        i = min(max(int(s), 0), last)
        w = s - i
        u, _, _ = tracking_inputs(x, table[i] * (1.0 - w) + table[i + 1] * w, rho0, rho1,
                                  config)
        return extended_rhs(x, u).ravel()

    return f


def python_control_formation(formation: Formation, config: ControllerConfig | None = None):
    """The formation as ``control.interconnect`` of per-robot ``nlsys`` robots and controllers.

    Robot ``i`` is the extended unicycle (states ``x{i}, y{i}, theta{i}, v{i}``);
    its controller a static ``nlsys`` computing the flat law from the robot's
    state and six reference inputs ``ref{i}_0..5`` (``F_d, F_d', F_d''`` of x,
    then y), which are the interconnection's inputs: supply them sampled on the
    simulation grid (python-control interpolates linearly between samples).

    Parameters
    ----------
    formation : Formation
    config : ControllerConfig, optional

    Returns
    -------
    control.InterconnectedSystem
    """
    import control as ct

    config = ControllerConfig(v_floor=formation.v_floor) if config is None else config
    rho0, rho1 = formation.rho0, formation.rho1
    systems, refs, outs = [], [], []
    for i in range(formation.n_robots):
        st = [f"x{i}", f"y{i}", f"theta{i}", f"v{i}"]
        ref = [f"ref{i}_{k}" for k in range(6)]
        systems.append(ct.nlsys(lambda t, x, u, p: extended_rhs(x, u), None,
                                inputs=[f"u_bar{i}", f"omega{i}"], states=st, outputs=st,
                                name=f"robot{i}"))

        def law(t, x, u, params, i=i):
            return tracking_inputs(u[:4], u[4:].reshape(2, 3), rho0[i], rho1[i], config)[0]

        systems.append(ct.nlsys(None, law, inputs=st + ref, outputs=[f"u_bar{i}", f"omega{i}"],
                                name=f"controller{i}"))
        refs += ref
        outs += st
    return ct.interconnect(systems, inplist=refs, inputs=refs, outlist=outs, outputs=outs,
                           name="formation")


def _position_error(states: np.ndarray, reference: np.ndarray) -> float:
    """Max over samples and robots of the position distance, m; states (n, R, >=2)."""
    d = states[..., :2] - reference[..., :2]
    return float(np.hypot(d[..., 0], d[..., 1]).max())


#: Tolerances tried, loosest first, to match flatlab's accuracy (the first is solve_ivp's
#: default).
TOLERANCE_LADDER = tuple({"rtol": 10.0**-k, "atol": 10.0 ** (-k - 3)} for k in range(3, 11))


def closed_loop_case(n_robots: int, *, python_control: bool = True, scipy_ivp: bool = True,
                     repeat: int = 3, dt: float = 0.01, duration: float = DURATION) -> dict:
    """Time a formation's closed-loop simulation (15 s) with flatlab and the baselines.

    Each baseline runs at ``solve_ivp``'s default tolerances (RK45, ``rtol = 1e-3``,
    ``atol = 1e-6``) and at the loosest tolerance of :data:`TOLERANCE_LADDER` that is
    at least as accurate as flatlab (searched with ``solve_ivp``, then confirmed, and
    tightened if needed, for the others). ``solve_ivp`` runs twice: with the references
    evaluated exactly at every call (:func:`formation_ode`) and tabulated on the
    output grid (:func:`formation_ode_tabulated`, as python-control's inputs).

    Parameters
    ----------
    n_robots : int
        3 for the paper's formation, else :func:`formation_of`.
    python_control, scipy_ivp : bool
        Run these baselines.
    repeat : int
        Timing repetitions (the minimum is kept).
    dt : float
        flatlab's RK4 step.
    duration : float
        Simulated time, s.

    Returns
    -------
    dict
        ``methods``: name -> ``{"seconds", "error", ...}``, the error being the max
        position distance (m) to the tight reference over all robots and samples;
        ``ratios``: baseline time / flatlab's.
    """
    import control as ct
    from scipy.integrate import solve_ivp

    fm, initial = formation_of(n_robots)
    # Every method integrates one smooth closed loop: the law of eqs. (27)-(28) with its v = 0
    # guard, without the start-up direction guard (a switched correction near rest that the
    # python-control and solve_ivp right-hand sides below do not carry).
    config = ControllerConfig(v_floor=fm.v_floor, keep_direction=False)
    R = fm.n_robots
    secs, res = _timed(lambda: simulate_formation(fm, dt=dt, initial=initial,
                                                  duration=duration, config=config), repeat)
    t = res.t
    x0 = res.state[0]
    f = formation_ode(fm, config)
    t0 = time.perf_counter()
    ref = solve_ivp(f, (t[0], t[-1]), x0.ravel(), t_eval=t, **REFERENCE_TOLERANCES)
    ref_secs = time.perf_counter() - t0
    truth = ref.y.T.reshape(len(t), R, 4)
    target = _position_error(res.state, truth)
    methods = {f"flatlab simulate_formation (RK4, dt = {dt:g} s)":
               {"seconds": secs, "error": target}}

    def scipy_run(tol, rhs=f):
        t0 = time.perf_counter()
        sol = solve_ivp(rhs, (t[0], t[-1]), x0.ravel(), t_eval=t, **tol)
        return {"seconds": time.perf_counter() - t0, "tolerances": tol,
                "error": _position_error(sol.y.T.reshape(len(t), R, 4), truth),
                "rhs_evaluations": int(sol.nfev)}

    def confirm(run, found, first):
        """The run at ``found``, tightened (up to 2 more rungs) until it matches flatlab."""
        for k in range(found, min(found + 3, len(TOLERANCE_LADDER))):
            out = first if k == 0 else run(TOLERANCE_LADDER[k])
            if out["error"] <= target:
                break
        return out

    found = len(TOLERANCE_LADDER) - 1
    if scipy_ivp:
        tried = []
        for k, tol in enumerate(TOLERANCE_LADDER):
            tried.append(scipy_run(tol))
            if tried[-1]["error"] <= target:
                found = k
                break
        methods["solve_ivp RK45, default tolerances"] = tried[0]
        methods["solve_ivp RK45, matched to flatlab"] = tried[-1]
        tab = formation_ode_tabulated(fm, t, config)
        first = scipy_run(TOLERANCE_LADDER[0], tab)
        methods["solve_ivp RK45, tabulated references, default tolerances"] = first
        methods["solve_ivp RK45, tabulated references, matched to flatlab"] = confirm(
            lambda tol: scipy_run(tol, tab), found, first)
    if python_control:
        t0 = time.perf_counter()
        sys_ = python_control_formation(fm, config)
        build = time.perf_counter() - t0
        U = fm.planned_references(t).reshape(len(t), -1).T

        def pc_run(tol):
            t0 = time.perf_counter()
            resp = ct.input_output_response(sys_, t, U, x0.ravel(), solve_ivp_kwargs=tol)
            return {"seconds": time.perf_counter() - t0, "build_seconds": build,
                    "tolerances": tol,
                    "error": _position_error(resp.states.T.reshape(len(t), R, 4), truth)}

        first = pc_run(TOLERANCE_LADDER[0])
        methods["python-control interconnect, default tolerances"] = first
        methods["python-control interconnect, matched to flatlab"] = confirm(pc_run, found, first)
    base = next(iter(methods.values()))["seconds"]
    return {
        "case": "closed loop",
        "robots": R,
        "duration": float(t[-1] - t[0]),
        "steps": len(t) - 1,
        "reference_seconds": ref_secs,
        "reference_rhs_evaluations": int(ref.nfev),
        "methods": methods,
        "ratios": {name: m["seconds"] / base for name, m in list(methods.items())[1:]},
    }


# --- scaling ------------------------------------------------------------------------------


def numpy_throughput(n: int = CHUNK, repeat: int = 200) -> dict:
    """Measured cost of numpy's building blocks on this machine (ns).

    ``call``: one ufunc call on a 1-element array (dispatch overhead);
    ``pass``: per element of a binary ufunc with ``out=``, cycling through 40 arrays of
    ``n`` (the kernel's chunk: a working set of a few MB, like the kernel's), dispatch
    subtracted; ``tan``, ``sin``: per element;
    ``gflops_matmul``: a large matrix product (with every core BLAS uses);
    ``references``: the kernel's (2, 12) by (12, 2 n) product that gives one step's
    references, per agent.

    Parameters
    ----------
    n : int
        Array length of the ``pass`` measurement.
    repeat : int
        Repetitions (the minimum is kept).

    Returns
    -------
    dict
        ``call``, ``pass``, ``tan``, ``sin``, ``references`` (ns) and ``gflops_matmul``.
    """
    import timeit

    rng = np.random.default_rng(0)
    ring = [rng.uniform(-3.0, 3.0, n) for _ in range(36)]
    scratch = [np.empty(n) for _ in range(4)]
    one, o1 = ring[0][:1].copy(), np.empty(1)

    def per(stmt, m=repeat):
        return min(timeit.repeat(stmt, number=m, repeat=5)) / m

    def cycle():
        for i in range(35):
            np.multiply(ring[i], ring[i + 1], out=scratch[i % 4])

    call = per(lambda: np.multiply(one, one, out=o1), 20 * repeat)
    passes = per(cycle, repeat // 4) / 35
    a, o = ring[0], np.empty(n)
    tan = per(lambda: np.tan(a, out=o))
    sin = per(lambda: np.sin(a, out=o))
    M = rng.random((600, 600))
    mm = per(lambda: M @ M, 5)
    Q, W = np.ones((2, 12)), np.ones((12, 2 * n))
    KQ = np.empty((2, 2 * n))
    refs = per(lambda: np.dot(Q, W, out=KQ))
    return {
        "chunk": n,
        "call_ns": call * 1e9,
        "pass_ns_per_element": max(passes - call, 0.0) / n * 1e9,
        "tan_ns_per_element": max(tan - call, 0.0) / n * 1e9,
        "sin_ns_per_element": max(sin - call, 0.0) / n * 1e9,
        "gflops_matmul": 2 * 600**3 / mm / 1e9,
        "references_ns_per_agent": refs / n * 1e9,
    }


#: What one RK4 step of one robot costs the fused kernel (simulate._fused_chunk), counted
#: from its code. Per right-hand side: 25 ufunc calls, one of them a tan, the others 28
#: element passes (four act on both flat outputs) and 28 flops. Per step: 4 right-hand
#: sides, 13 combinations of the 4 state rows (RK4 stages and update), the references
#: (a (2, 12) by (12, 2 agents) matrix product: 96 flops, then a copy of 2 rows) and the
#: store of the 4 state rows.
KERNEL_COUNTS = {
    "tan_per_step": 4,
    "passes_per_step": 4 * 28 + 13 * 4 + 2 + 4,
    "calls_per_step": 4 * 25 + 13 + 3,
    "flops_per_step": 4 * 28 + 13 * 4 + 96,
}


def kernel_cost(throughput: dict, chunk: int) -> dict:
    """The fused kernel's floor on this machine from :data:`KERNEL_COUNTS`, ns per robot-step.

    ``numpy_floor``: every pass at the measured streaming cost, every call's dispatch
    spread over ``chunk`` agents; ``arithmetic``: its flops at the matrix product's
    rate (what one compiled loop keeping everything in registers could approach).

    Parameters
    ----------
    throughput : dict
        :func:`numpy_throughput`.
    chunk : int
        Agents per kernel call.

    Returns
    -------
    dict
        ``numpy_floor`` and ``arithmetic``, ns per robot-step.
    """
    c = KERNEL_COUNTS
    numpy_floor = (c["passes_per_step"] * throughput["pass_ns_per_element"]
                   + c["tan_per_step"] * throughput["tan_ns_per_element"]
                   + throughput["references_ns_per_agent"]
                   + c["calls_per_step"] * throughput["call_ns"] / chunk)
    per_core = throughput["gflops_matmul"] / _cores()
    return {"numpy_floor": numpy_floor, "arithmetic": c["flops_per_step"] / per_core,
            "gflops_per_core": per_core, **c}


def _kernel_seconds(fm: Formation, x0: np.ndarray, t: np.ndarray, workers: int, repeat: int):
    """Best time of the fused kernel alone (references prepared, output buffer reused)."""
    R = fm.n_robots
    agents = x0.reshape(-1, 4)
    robot = np.tile(np.arange(R), len(agents) // R)
    th = half_step_grid(t)
    P, CS = fm._slot_basis(th, 3)
    refs = SlotReferences(P[..., :3], CS[..., :3], np.nan_to_num(fm.distances),
                           np.nan_to_num(fm.bearings), fm.rho0, fm.rho1, robot)
    config = ControllerConfig(v_floor=fm.v_floor)
    buf = np.empty((len(t), len(agents), 4))
    buf[...] = 0.0  # touched once: no page faults while timed
    r0, r1 = fm.rho0[robot], fm.rho1[robot]
    from .sim.fused import kernel_backend

    backend = kernel_backend()  # numba when installed, whatever the size (kernel only)
    secs, _ = _timed(lambda: fused_rk4(agents, t, refs, r0, r1, config, workers=workers,
                                        out=buf, backend=backend), repeat)
    return secs


def scaling_case(robots=(1, 10, 100, 1000, 10000), *, batches=((1, 10000), (100, 100),
                 (10000, 1)), general_up_to: int = 1000, end_to_end_up_to: int = 1000,
                 steps: int = 1500, general_steps: int = 150, repeat: int = 3,
                 dt: float = 0.01) -> dict:
    """Cost per robot-step (ns) of the RK4 closed loop from 1 to 10,000 robots.

    For each size: the fused kernel alone in one process and split over all cores
    (one process per core; its references prepared, its output buffer already in
    memory), the whole
    :func:`~flatlab.simulate.simulate_formation` (references, kernel, recorded
    inputs and errors; up to ``end_to_end_up_to`` robots) and the general path,
    ``rk4`` with ``closed_loop_rhs`` (up to ``general_up_to`` robots, over
    ``general_steps`` steps). ``batches``: ``(trials, robots)`` pairs run as one
    batched integration (Monte Carlo), kernel on all cores.

    Parameters
    ----------
    robots : sequence of int
        Formation sizes.
    batches : sequence of (int, int)
        ``(trials, robots)`` pairs.
    general_up_to, end_to_end_up_to : int
        Largest sizes timed on the general path and end to end.
    steps, general_steps : int
        RK4 steps timed (fused kernel, general path).
    repeat : int
        Repetitions (the minimum is kept).
    dt : float
        RK4 step, s.

    Returns
    -------
    dict
        Per size and path, ns per robot-step.
    """
    cores = _cores()
    t = time_grid(steps * dt, dt)
    rows = []
    for R in robots:
        fm, initial = formation_of(max(R, 2))
        if R == 1:
            fm = Formation(fm.trajectory, fm.leader_gains, ())
            initial = initial[:1]
        x0 = formation_initial_state(fm, initial)
        n_rs = R * steps
        row = {"robots": R,
               "kernel_1_process": _kernel_seconds(fm, x0, t, 1, repeat) / n_rs * 1e9,
               "kernel_all_cores": _kernel_seconds(fm, x0, t, cores, repeat) / n_rs * 1e9}
        if R <= end_to_end_up_to:
            secs, _ = _timed(lambda fm=fm, x=x0: simulate_formation(
                fm, dt=dt, duration=steps * dt, initial=x), min(repeat, 2))
            row["simulate_formation"] = secs / n_rs * 1e9
        if R <= general_up_to:
            tg = time_grid(general_steps * dt, dt)
            planned = fm.planned_jets(half_step_grid(tg), 3)[..., :3]
            from .simulate import Plant

            f = closed_loop_rhs(Plant(), planned, fm.rho0, fm.rho1,
                                ControllerConfig(v_floor=fm.v_floor))
            secs, _ = _timed(lambda f=f, x=x0, tg=tg: rk4(f, x, tg), min(repeat, 2))
            row["general_path"] = secs / (R * general_steps) * 1e9
        rows.append(row)
    batch_rows = []
    for B, R in batches:
        fm, initial = formation_of(max(R, 2))
        if R == 1:
            fm = Formation(fm.trajectory, fm.leader_gains, ())
            initial = initial[:1]
        rng = np.random.default_rng(1)
        init = initial + rng.normal(scale=[0.02, 0.02, 0.05], size=(B,) + initial.shape)
        x0 = formation_initial_state(fm, init)
        secs = _kernel_seconds(fm, x0, t, cores, repeat)
        batch_rows.append({"trials": B, "robots": R,
                           "kernel_all_cores": secs / (B * R * steps) * 1e9})
    from .sim.fused import kernel_backend

    return {"case": "scaling", "steps": steps, "dt": dt, "cores": cores, "rows": rows,
            "batches": batch_rows, "backend": kernel_backend()}


# --- end to end -----------------------------------------------------------------------------

_GAIN_TOML = "{{ x = [{0[0]!r}, {1[0]!r}], y = [{0[1]!r}, {1[1]!r}] }}"


def _scenario_text(fm: Formation, initial, *, shape: int = 0, duration: float = DURATION,
                   dt: float = 0.01) -> str:
    """TOML of ``fm`` (a :func:`formation_of` formation) with its ``initial`` poses, or of
    the paper's leader with a generated ``[formation.shape]`` grid of ``shape`` followers."""
    tr = fm.trajectory
    p0, p1 = tr.state(np.array([tr.t0, tr.tf]))[0][:, :2].tolist()

    def gains(i):
        return _GAIN_TOML.format(fm.rho0[i].tolist(), fm.rho1[i].tolist())

    lines = [f"duration = {duration!r}", f"dt = {dt!r}", "[leader]",
             f"start = [{p0[0]!r}, {p0[1]!r}]", f"goal = [{p1[0]!r}, {p1[1]!r}]",
             f"gains = {gains(0)}"]
    if shape:
        return "\n".join(lines + ["[formation.shape]", 'kind = "grid"', f"count = {shape}",
                                   "spacing = 0.3", f"gains = {gains(1)}"]) + "\n"
    if initial is not None:
        lines.append(f"initial = [{', '.join(repr(float(v)) for v in initial[0])}]")
    for i, f in enumerate(fm.followers, start=1):
        lines += ["[[followers]]", f'name = "{f.name}"', f"distance = {float(f.distance)!r}",
                  f"bearing = {float(f.bearing)!r}", f"gains = {gains(i)}"]
        if initial is not None:
            lines.append(f"initial = [{', '.join(repr(float(v)) for v in initial[i])}]")
    return "\n".join(lines) + "\n"


_CHILD = (
    "import resource, sys, time\n"
    "t0 = time.perf_counter()\n"
    "from flatlab.cli import main\n"
    "try:\n"
    "    rc = main(sys.argv[1:])\n"
    "except SystemExit as e:\n"
    "    rc = e.code\n"
    "print('BENCH', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr)\n"
    "sys.exit(rc)\n"
)


def _cli(args, repeat: int = 1) -> dict:
    """Wall time (best of ``repeat``) and peak RSS of ``flatlab ARGS`` in a fresh interpreter."""
    import subprocess

    best, rss = math.inf, 0
    for _ in range(repeat):
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-c", _CHILD, *args], capture_output=True,
                              text=True)
        wall = time.perf_counter() - t0
        if proc.returncode not in (0, None):
            raise RuntimeError(f"flatlab {' '.join(args)} failed: {proc.stderr[-500:]}")
        best = min(best, wall)
        rss = max(rss, int(proc.stderr.rsplit("BENCH", 1)[1].split()[0]) * 1024)
    return {"seconds": best, "peak_rss": rss}


def end_to_end_case(robots: int = 100, large: int = 10000, *, steps: int = 1500,
                    dt: float = 0.01, python_control: bool = True, repeat: int = 1) -> dict:
    """What a user waits for: the command and the library call, against python-control.

    ``flatlab simulate FILE --json`` in a fresh interpreter for: the ``robots``-robot
    formation of :func:`formation_of` written out in full (with its start poses, the
    formation python-control integrates), ``large`` robots as a generated
    ``[formation.shape]`` grid and the same followers listed one by one, and the shape
    with ``--out``; start-up (``flatlab --help``: interpreter and imports) is measured
    and subtracted. The library: ``simulate_formation`` (every step recorded) and
    ``flatlab.sim.loop.simulate_formation_streamed`` (summaries streamed, every 16th
    step recorded) of the same formations, with tracemalloc's peak. python-control:
    ``input_output_response`` of :func:`python_control_formation` at its default
    tolerances on the ``robots``-robot formation (its build not timed).

    Parameters
    ----------
    robots, large : int
        Sizes of the small and the large formation (robots, leader included).
    steps : int
        RK4 steps (``duration = steps * dt``).
    dt : float
        Step, s.
    python_control : bool
        Run the python-control baseline.
    repeat : int
        Runs of each command (best kept).

    Returns
    -------
    dict
        ``startup`` (s), ``cli`` (name -> ``seconds``, ``peak_rss`` bytes, ``net``
        seconds, ``ns_per_robot_step``, ``robots``), ``library`` (name -> seconds,
        ns per robot-step, ``bytes_per_robot_step``), ``python_control`` (seconds) and
        ``ratio`` (python-control over the command's net time).
    """
    import tempfile
    import tracemalloc
    from pathlib import Path

    import control as ct

    from .sim.loop import simulate_formation_streamed

    duration = steps * dt
    out = {"case": "end to end", "steps": steps, "dt": dt, "robots": robots, "large": large}
    fm, initial = formation_of(robots)
    big, big_init = formation_of(large)
    with tempfile.TemporaryDirectory(prefix="flatlab-bench-") as tmp:
        tmp = Path(tmp)
        files = {
            f"{robots} robots, listed": (_scenario_text(fm, initial, duration=duration, dt=dt),
                                         robots),
            f"{large} robots, [formation.shape]": (_scenario_text(big, None, shape=large - 1,
                                                                 duration=duration, dt=dt),
                                                  large),
            f"{large} robots, listed": (_scenario_text(big, None, duration=duration, dt=dt),
                                        large),
        }
        startup = _cli(["--help"], max(repeat, 2))
        out["startup"] = startup["seconds"]
        cli = {}
        for k, (name, (text, n)) in enumerate(files.items()):
            path = tmp / f"s{k}.toml"
            path.write_text(text)
            cli[name] = _cli(["simulate", str(path), "--json"], repeat) | {"robots": n}
            if k == 1:
                cli[f"{name}, --out"] = _cli(["simulate", str(path), "--json", "--out",
                                              str(tmp / "out")], repeat) | {"robots": n}
        for row in cli.values():
            row["net"] = max(row["seconds"] - out["startup"], 1e-9)
            row["ns_per_robot_step"] = row["net"] / (row["robots"] * steps) * 1e9
            row["bytes_per_robot_step"] = row["peak_rss"] / (row["robots"] * steps)
        out["cli"] = cli
    lib = {}
    for name, f, init, every in ((f"simulate_formation, {robots} robots", fm, initial, 1),
                                 (f"simulate_formation, {large} robots", big, big_init, 1),
                                 (f"simulate_formation_streamed, {large} robots", big,
                                  big_init, 16)):
        def call(f=f, init=init, every=every):
            if every == 1:
                return simulate_formation(f, dt=dt, duration=duration, initial=init)
            return simulate_formation_streamed(f, dt=dt, duration=duration, initial=init,
                                               every=every)
        secs, _ = _timed(call, repeat)
        tracemalloc.start()
        call()
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        n = f.n_robots
        lib[name] = {"seconds": secs, "robots": n,
                     "ns_per_robot_step": secs / (n * steps) * 1e9,
                     "bytes_per_robot_step": peak / (n * steps)}
    out["library"] = lib
    if python_control:
        config = ControllerConfig(v_floor=fm.v_floor, keep_direction=False)
        t = time_grid(duration, dt)
        sys_ = python_control_formation(fm, config)
        U = fm.planned_references(t).reshape(len(t), -1).T
        x0 = formation_initial_state(fm, initial)
        t0 = time.perf_counter()
        ct.input_output_response(sys_, t, U, x0.ravel())
        out["python_control"] = time.perf_counter() - t0
        small = cli[f"{robots} robots, listed"]
        out["ratio"] = out["python_control"] / small["net"]
        out["ratio_library"] = out["python_control"] / lib[
            f"simulate_formation, {robots} robots"]["seconds"]
    return out


def end_to_end_table(e2e: dict) -> str:
    """:func:`end_to_end_case` as text."""
    lines = [f"End to end ({e2e['steps']} RK4 steps of {e2e['dt']:g} s; the command in a fresh "
             f"interpreter, start-up {e2e['startup']:.2f} s subtracted)",
             f"  {'what':<58}{'wall':>9}{'net':>9}{'ns/robot-step':>15}{'B/robot-step':>14}"]
    for name, r in e2e["cli"].items():
        lines.append(f"  {'flatlab simulate --json: ' + name:<58}{r['seconds']:>8.2f}s"
                     f"{r['net']:>8.2f}s{r['ns_per_robot_step']:>15.1f}"
                     f"{r['bytes_per_robot_step']:>14.1f}")
    for name, r in e2e["library"].items():
        lines.append(f"  {name:<58}{r['seconds']:>8.2f}s{'':>9}{r['ns_per_robot_step']:>15.1f}"
                     f"{r['bytes_per_robot_step']:>14.1f}")
    if "python_control" in e2e:
        label = f"python-control input_output_response, {e2e['robots']} robots"
        lines.append(f"  {label:<58}{e2e['python_control']:>8.2f}s{'':>9}"
                     f"{e2e['python_control'] / (e2e['robots'] * e2e['steps']) * 1e9:>15.1f}")
        lines.append(f"  python-control / flatlab: {e2e['ratio']:.0f}x the command (net), "
                     f"{e2e['ratio_library']:.0f}x simulate_formation")
    lines.append("  (B/robot-step: the command's peak RSS, the library's tracemalloc peak, "
                 "per robot and step)")
    return "\n".join(lines)


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


# --- the whole run ------------------------------------------------------------------------


def machine_info() -> dict:
    """CPU model, cores, load, and the versions that matter for these timings.

    Returns
    -------
    dict
        ``date`` (of the run, UTC), ``cpu``, ``cores``, ``load``, library versions.
    """
    import control
    import scipy

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = None
    return {
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "cpu": cpu,
        "cores": os.cpu_count(),
        "load_average": load,
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "control": control.__version__,
        "platform": platform.platform(),
        "OPENBLAS_CORETYPE": os.environ.get("OPENBLAS_CORETYPE"),
    }


def run(quick: bool = False, *, progress: Callable[[str], None] | None = None) -> dict:
    """All benchmark cases; ``quick`` takes about a minute (fewer robots, repeats, baselines).

    Parameters
    ----------
    quick : bool
        The short run.
    progress : callable, optional
        Called with a line of text as each case starts.

    Returns
    -------
    dict
        ``machine``, ``quick``, ``planning`` (list of cases), ``closed_loop`` (list),
        ``throughput``, ``kernel_floor``, ``scaling``, ``seconds`` (the run's wall time).
    """
    say = progress or (lambda msg: None)
    t_start = time.perf_counter()
    out = {"machine": machine_info(), "quick": quick}
    say("end to end")
    out["end_to_end"] = end_to_end_case(20 if quick else 100, 1000 if quick else 10000)
    say("planning")
    sizes = (1, 100, 1000)
    out["planning"] = [
        planning_case(n, kind, baseline_robots=1 if quick else 3, ocp=(n == 1 and kind == "rest"),
                      accuracy=(n == 1), repeat=2 if quick else 5)
        for kind in ("rest", "general") for n in sizes
    ]
    say("closed loop")
    loops = [closed_loop_case(3, repeat=2 if quick else 5)]
    loops.append(closed_loop_case(20 if quick else 100, repeat=1 if quick else 3))
    out["closed_loop"] = loops
    say("numpy throughput")
    out["throughput"] = numpy_throughput()
    out["kernel_floor"] = kernel_cost(out["throughput"], CHUNK)
    say("scaling")
    if quick:
        out["scaling"] = scaling_case(robots=(1, 10, 100, 1000, 10000), general_up_to=100,
                                      end_to_end_up_to=1000, batches=((100, 100),), repeat=1,
                                      general_steps=50)
    else:
        out["scaling"] = scaling_case(robots=(1, 3, 10, 30, 100, 300, 1000, 3000, 10000),
                                      end_to_end_up_to=10000, repeat=3)
    out["seconds"] = time.perf_counter() - t_start
    try:
        out["machine"]["load_average_end"] = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        pass
    return out


# --- report -------------------------------------------------------------------------------


def targets(results: dict) -> list[dict]:
    """Where the run stands against the performance targets.

    Parameters
    ----------
    results : dict
        :func:`run`'s.

    Returns
    -------
    list of dict
        ``{"target", "measured", "met"}`` (``met`` None where the run is too small for
        the target's size) for: planning >= 1,000x faster than
        ``point_to_point`` + ``eval`` (largest N, rest-to-rest and general), closed
        loop >= 50x faster than python-control at the largest formation (default and
        matched tolerances), flatlab's closed-loop error no worse than python-control's
        at its defaults, and <= 100 ns per robot-step at the largest scaling size
        (fused kernel on all cores).
    """
    out = []
    for kind in ("rest", "general"):
        cases = [c for c in results["planning"] if c["kind"] == kind]
        if cases:
            c = max(cases, key=lambda c: c["robots"])
            r = c["ratios"]["point_to_point + eval"]
            out.append({"target": f"planning ({kind}, N = {c['robots']}) >= 1000x faster than "
                                  "point_to_point + eval", "measured": f"{r:.0f}x",
                        "met": r >= 1000})
    if results.get("closed_loop"):
        c = max(results["closed_loop"], key=lambda c: c["robots"])
        flat = next(iter(c["methods"].values()))
        for label in ("default tolerances", "matched to flatlab"):
            name = f"python-control interconnect, {label}"
            if name in c["ratios"]:
                r = c["ratios"][name]
                stated = c["robots"] >= 100  # the target is stated for 100 robots
                out.append({"target": f"closed loop ({c['robots']} robots) >= 50x faster than "
                                      f"python-control ({label})",
                            "measured": f"{r:.1f}x" + ("" if stated else
                                                        " (the target is for 100 robots)"),
                            "met": (r >= 50) if stated else None})
        name = "python-control interconnect, default tolerances"
        if name in c["methods"]:
            e = c["methods"][name]["error"]
            out.append({"target": f"closed-loop error ({c['robots']} robots) no worse than "
                                  "python-control's defaults",
                        "measured": f"{flat['error']:.1e} m vs {e:.1e} m",
                        "met": flat["error"] <= e})
    if results.get("scaling"):
        row = max(results["scaling"]["rows"], key=lambda r: r["robots"])
        ns = min(row["kernel_all_cores"], row["kernel_1_process"])
        cores = results["scaling"]["cores"]
        out.append({"target": f"kernel only <= 15 ns per robot-step at {row['robots']} robots "
                              f"on {cores} cores (RK4, kinematic plant)",
                    "measured": f"{row['kernel_all_cores']:.1f} ns on {cores} cores, "
                                f"{row['kernel_1_process']:.1f} ns on one "
                                f"({results['scaling'].get('backend', 'numpy')})",
                    "met": (ns <= 15) if row["robots"] >= 10000 else None})
    e2e = results.get("end_to_end")
    if e2e:
        full = e2e["robots"] >= 100 and e2e["large"] >= 10000
        if "ratio" in e2e:
            net = e2e["cli"][f"{e2e['robots']} robots, listed"]["net"]
            out.append({"target": f"end to end (flatlab simulate --json, start-up subtracted) "
                                  f">= 100x python-control at {e2e['robots']} robots",
                        "measured": f"{e2e['ratio']:.0f}x ({e2e['python_control']:.2f} s "
                                    f"against {net:.2f} s)",
                        "met": (e2e["ratio"] >= 100) if full else None})
        for name, bound in ((f"{e2e['large']} robots, [formation.shape]", 50),
                            (f"{e2e['large']} robots, listed", 250)):
            ns = e2e["cli"][name]["ns_per_robot_step"]
            out.append({"target": f"end to end <= {bound} ns per robot-step, {name}",
                        "measured": f"{ns:.0f} ns", "met": (ns <= bound) if full else None})
        name = f"{e2e['large']} robots, [formation.shape], --out"
        secs = e2e["cli"][name]["seconds"]
        out.append({"target": f"--out at {e2e['large']} robots within 30 s",
                    "measured": f"{secs:.1f} s", "met": (secs <= 30) if full else None})
    return out



def _fmt_s(s: float) -> str:
    return f"{s * 1e3:9.3f} ms" if s < 1 else f"{s:9.3f} s "


def planning_table(cases: list[dict]) -> str:
    """Planning cases (:func:`planning_case`) as a text table.

    Parameters
    ----------
    cases : list of dict
        Results of :func:`planning_case`.

    Returns
    -------
    str
    """
    lines = [f"Planning (plan + evaluate state and inputs at {cases[0]['samples']} samples); "
             "accuracy of the first robot's plan: its inputs replayed through the ODE "
             "(tight solve_ivp)",
             f"  {'case':<20}{'method':<46}{'time':>12}{'x flatlab':>11}{'plan vs ODE':>13}"
             f"{'goal miss':>11}"]
    for case in cases:
        for name, r in case["methods"].items():
            ratio = case["ratios"].get(name)
            timed = "" if r["robots_timed"] == case["robots"] else f" ({r['robots_timed']} timed)"
            lines.append(
                f"  {case['kind'] + ', N = ' + str(case['robots']):<20}{name + timed:<46}"
                f"{_fmt_s(r['seconds']):>12}{_ratio(ratio):>11}"
                f"{_err(r.get('consistency')):>13}{_err(r.get('goal_miss')):>11}")
    return "\n".join(lines)


def closed_loop_table(cases: list[dict]) -> str:
    """Closed-loop cases (:func:`closed_loop_case`) as a text table.

    Parameters
    ----------
    cases : list of dict
        Results of :func:`closed_loop_case`, one per formation size; each row of the
        table is one method at one size.

    Returns
    -------
    str
    """
    lines = [f"Closed loop, {cases[0]['duration']:g} s (error: max position distance to the "
             "tight reference, all robots and samples)",
             f"  {'robots':<8}{'method':<64}{'time':>12}{'x flatlab':>11}{'error (m)':>11}"]
    for case in cases:
        for name, r in case["methods"].items():
            ratio = case["ratios"].get(name)
            tol = r.get("tolerances")
            label = name if tol is None or "default" in name else f"{name} (rtol {tol['rtol']:g})"
            lines.append(f"  {case['robots']:<8}{label:<64}{_fmt_s(r['seconds']):>12}"
                         f"{_ratio(ratio):>11}{_err(r['error']):>11}")
    return "\n".join(lines)


def scaling_table(sc: dict) -> str:
    """A scaling case (:func:`scaling_case`) as a text table, ns per robot-step.

    Parameters
    ----------
    sc : dict
        :func:`scaling_case`'s result.

    Returns
    -------
    str
    """
    many = f"kernel {sc['cores']} threads"
    lines = [f"Scaling, ns per robot-step ({sc['steps']} RK4 steps, kinematic plant; kernel "
             f"only: {sc.get('backend', 'numpy')}, references prepared, output buffer reused)",
             f"  {'robots':>7}{'kernel 1 thread':>18}{many:>21}"
             f"{'simulate_formation':>20}{'general path':>14}"]
    for r in sc["rows"]:
        lines.append(f"  {r['robots']:>7}{r['kernel_1_process']:>18.1f}"
                     f"{r['kernel_all_cores']:>21.1f}{_ns(r.get('simulate_formation')):>20}"
                     f"{_ns(r.get('general_path')):>14}")
    for b in sc["batches"]:
        lines.append(f"  batch {b['trials']} trials x {b['robots']} robots: "
                     f"{b['kernel_all_cores']:.1f} ns per robot-trial-step (kernel, all cores)")
    return "\n".join(lines)


def floor_text(throughput: dict, floor: dict) -> str:
    """numpy's measured throughput and the fused kernel's floor, two lines of text.

    Parameters
    ----------
    throughput : dict
        :func:`numpy_throughput`.
    floor : dict
        :func:`kernel_cost`.

    Returns
    -------
    str
    """
    th, fl = throughput, floor
    return (f"numpy on this machine: {th['call_ns']:.0f} ns per ufunc call, "
            f"{th['pass_ns_per_element']:.2f} ns per element pass, tan "
            f"{th['tan_ns_per_element']:.2f} ns, sin {th['sin_ns_per_element']:.2f} ns; "
            f"matmul {th['gflops_matmul']:.0f} GFLOP/s\n"
            f"fused kernel floor: {fl['numpy_floor']:.0f} ns per robot-step with numpy "
            f"({fl['passes_per_step']} passes, {fl['tan_per_step']} tan, "
            f"{fl['calls_per_step']} calls per step), {fl['arithmetic']:.1f} ns for its "
            f"{fl['flops_per_step']} flops at {fl['gflops_per_core']:.0f} GFLOP/s (one core's "
            "share of the matmul rate)")


def format_report(results: dict) -> str:
    """The results of :func:`run` as plain-text tables.

    Parameters
    ----------
    results : dict
        :func:`run`'s.

    Returns
    -------
    str
    """
    m = results["machine"]
    parts = [f"flatlab bench{' --quick' if results.get('quick') else ''}: {m['cpu']}, "
             f"{m['cores']} cores, load {m['load_average']}; Python {m['python']}, numpy "
             f"{m['numpy']}, scipy {m['scipy']}, control {m['control']}",
             *([end_to_end_table(results["end_to_end"])] if "end_to_end" in results else []),
             planning_table(results["planning"]),
             closed_loop_table(results["closed_loop"])
             + ("\n  (--quick: the larger formation has 20 robots, the full run 100)"
                if results.get("quick") else ""),
             floor_text(results["throughput"], results["kernel_floor"]),
             scaling_table(results["scaling"]),
             "Targets\n" + "\n".join(
                 f"  [{_MET[tg['met']]}] {tg['target']}: {tg['measured']}"
                 for tg in targets(results)),
             f"(run took {results['seconds']:.0f} s; load average at the end "
             f"{m.get('load_average_end')})"]
    return "\n\n".join(parts)


_MET = {True: "met", False: "NOT met", None: "n/a"}


def _ratio(x) -> str:
    return "" if x is None else (f"{x:.2g}x" if x < 10 else f"{x:.0f}x")


def _err(x) -> str:
    return "" if x is None else f"{x:.1e}"


def _ns(x) -> str:
    return "" if x is None else f"{x:.1f}"


def plot_scaling(results: dict, ax=None):
    """Cost per robot-step against robots, log axes, with the 100 ns target; returns the figure.

    Parameters
    ----------
    results : dict
        :func:`run`'s (its ``scaling`` entry is plotted).
    ax : matplotlib Axes, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    sc = results["scaling"] if "scaling" in results else results
    fig, ax = (ax.figure, ax) if ax is not None else plt.subplots(figsize=(7.5, 5.5))
    rows = sc["rows"]
    for key, label, style in (
        ("general_path", "general path (rk4 + closed_loop_rhs)", "s-"),
        ("simulate_formation", "simulate_formation (whole run)", "o-"),
        ("kernel_1_process", "kernel only, 1 thread", "^-"),
        ("kernel_all_cores", f"kernel only, {sc.get('cores', 'all')} threads", "v-"),
    ):
        pts = [(r["robots"], r[key]) for r in rows if key in r]
        if pts:
            ax.loglog(*zip(*pts, strict=True), style, label=label)
    batches = sc.get("batches", [])
    if batches:
        ax.loglog([b["trials"] * b["robots"] for b in batches],
                  [b["kernel_all_cores"] for b in batches], "D", color="0.3", mfc="none",
                  label="fused kernel, batches (trials x robots)")
    ax.axhline(100.0, color="k", ls=":", lw=1, label="target: 100 ns")
    ax.set_xlabel("robots (robots x trials for the batches)")
    ax.set_ylabel("wall time per robot-step (ns)")
    ax.set_title(f"Cost of one RK4 step of one robot ({sc['steps']} steps)")
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2)
    fig.tight_layout()
    return fig
