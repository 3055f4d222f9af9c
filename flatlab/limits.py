"""Resource and numerical limits of a scenario, checked before anything is allocated.

Three kinds of checks keep a hostile or mistyped scenario from exhausting the
machine or producing numbers that mean nothing:

* **Sizes.** :func:`memory_estimate` adds up the arrays a run allocates from the
  number of steps, robots and Monte Carlo trials (and the delay line); past
  :func:`memory_limit` (4 GiB, or ``FLATLAB_MAX_MEMORY``) :func:`check_resources`
  raises a :class:`~flatlab.scenario.ScenarioError` naming the keys that drive
  the estimate, before a single array exists.
* **Sampled stability.** The flat tracking law makes each flat-output error obey
  ``e'' + rho1 e' + rho0 e = 0``. On the kinematic plant the law is evaluated
  inside every RK4 stage, so the discrete error follows RK4's amplification
  factor ``R(h s) = 1 + z + z^2/2 + z^3/6 + z^4/24`` at each pole ``s``; on the
  dynamic plant the law is sampled every ``dt`` and held (zero-order hold),
  possibly ``delay`` steps late. :func:`error_loop_radius` gives the spectral
  radius of that discrete loop and :func:`max_stable_dt` the largest step that
  keeps it below 1; the scenario is rejected past it (no silent sub-stepping).
* **Divergence.** :func:`divergence` flags a finished run whose tracking error
  grew beyond :data:`DIVERGENCE_FACTOR` times the size of the scene.

Examples
--------
>>> round(max_stable_dt(400.0, 40.0, "kinematic"), 4)   # double pole at s = -20
0.1393
>>> round(max_stable_dt(400.0, 40.0, "dynamic"), 3)     # sampled and held: much less
0.05
>>> parse_bytes("2GiB") == 2 << 30
True
"""

from __future__ import annotations

import functools
import math
import os
import re
from dataclasses import dataclass

import numpy as np

from . import paths as _paths

__all__ = [
    "MEMORY_ENV",
    "DEFAULT_MEMORY_LIMIT",
    "MAX_COORDINATE",
    "MAX_DURATION",
    "MAX_V_FLOOR",
    "MIN_SPEED",
    "MAX_ANGLE",
    "ANGLE_SLACK",
    "MAX_LAPS",
    "MAX_NAME",
    "DIVERGENCE_FACTOR",
    "MAX_MUJOCO_ROBOT_STEPS",
    "MUJOCO_ROBOT_STEP_SECONDS",
    "MemoryEstimate",
    "parse_bytes",
    "format_bytes",
    "memory_limit",
    "memory_estimate",
    "check_resources",
    "rk4_factor",
    "error_loop_radius",
    "max_stable_dt",
    "EXACT_DELAY_STEPS",
    "first_order_radius",
    "max_stable_gain",
    "scene_size",
    "planned_scene_size",
    "divergence",
    "MAX_TURN_PER_STEP",
    "MAX_DASH",
    "linearized_radius",
    "check_linearized",
    "scenario_box",
    "check_plan",
]

#: Environment variable that raises (or lowers) the memory limit, e.g. ``FLATLAB_MAX_MEMORY=8GiB``.
MEMORY_ENV = "FLATLAB_MAX_MEMORY"
#: Default memory limit of one run: 4 GiB (a sixth of a 24 GiB machine).
DEFAULT_MEMORY_LIMIT = 4 << 30
#: Largest accepted position coordinate or distance, m (beyond it squares lose all precision;
#: :mod:`flatlab.paths` refuses the same).
MAX_COORDINATE = _paths.MAX_COORDINATE
#: Largest accepted ``duration`` and ``settle``, s (about 11.6 days).
MAX_DURATION = 1e6
#: Largest accepted ``controller.v_floor``, m/s.
MAX_V_FLOOR = 1e3
#: Smallest accepted speed scale (``controller.v_floor``, ``dfl_qp``'s ``v_eps``), m/s: its
#: square (1e-12) stays a normal double far above underflow, and below it the regularised
#: ``1/v`` near rest asks for turn rates no robot has.
MIN_SPEED = 1e-6
#: Largest accepted magnitude of an angle given to :mod:`flatlab.paths` (``start_heading``,
#: ``goal_heading``, ``start_angle``), rad: at 1e3 rad doubles are 1.1e-13 rad apart, so adding
#: a heading to it keeps the heading; at 1e17 rad they are 16 rad apart and the heading is
#: lost. A scenario's directions are narrower still: [-pi, pi] (:data:`ANGLE_SLACK`).
MAX_ANGLE = _paths.MAX_ANGLE
#: A scenario's directions (``bearing``, ``start_heading``, ``goal_heading``, ``start_angle``,
#: every ``initial`` heading, ``formation.shape.start_offset[2]``) lie in [-pi, pi] rad, or
#: at most this much beyond, so that pi written to 4 or 3 decimals (3.1416, 3.142) is
#: accepted; a larger value is almost always degrees typed by mistake (``bearing = 30``).
ANGLE_SLACK = 5e-4
#: Largest accepted ``laps`` of a circle or figure-eight.
MAX_LAPS = 1e6
#: Longest accepted robot name, characters (names label plots, tables and legends).
MAX_NAME = 64
#: A run has diverged when a tracking error exceeds this many times the scene size.
DIVERGENCE_FACTOR = 10.0
#: Most MuJoCo robot-steps of one scenario: robots x runs (the nominal run and each Monte
#: Carlo trial) x MuJoCo steps per robot (``(duration + settle) / timestep`` and the
#: settling). One model holds every robot of a run, so a step costs in proportion to them:
#: about :data:`MUJOCO_ROBOT_STEP_SECONDS` per robot-step (3 robots with contacts, measured
#: on a 2-core machine), which puts this bound near 4 hours.
MAX_MUJOCO_ROBOT_STEPS = 1e9
MUJOCO_ROBOT_STEP_SECONDS = 13e-6

# Bytes per sample (time grids, references shared by the robots), per robot and sample, and
# fixed, from tracemalloc peaks of runs with 2-8 robots and 1e3-4e3 samples (kinematic fused
# kernel about 740 + 140 R per sample, general path about 1340 for 2 robots, dynamic plant
# about 1900 + 25 R) and ru_maxrss of 7- and 1201-robot runs (210-400 per robot-sample),
# rounded up; --out adds the figures' copies of the curves and a block of CSV rows.
_PER_SAMPLE = {"kinematic": 1000, "dynamic": 2000, "mujoco": 2000}
_PER_ROBOT_SAMPLE = {"kinematic": 420, "dynamic": 300, "mujoco": 300}
_PER_ROBOT_SAMPLE_OUT = 120
_FIXED = 2 << 20
_PER_TRIAL_ROBOT_STEP_NOISE = 24  # pose noise drawn for a whole chunk: (n, chunk, robots, 3)
_PER_TRIAL_ROBOT_METRICS = 14 * 8 * 3  # 14 metrics, float64, chunk + concatenation + percentiles
_PER_TRIAL_ROBOT_STEP_STATE = 800  # per-step temporaries of a chunk (states, references, torques)
_DELAY_SLOT = 112  # per delayed step: one small array object


_UNITS = {
    "": 1,
    "b": 1,
    "k": 1e3,
    "kb": 1e3,
    "m": 1e6,
    "mb": 1e6,
    "g": 1e9,
    "gb": 1e9,
    "t": 1e12,
    "tb": 1e12,
    "kib": 1 << 10,
    "mib": 1 << 20,
    "gib": 1 << 30,
    "tib": 1 << 40,
}


def parse_bytes(text: str) -> int:
    """``"4GiB"``, ``"500MB"``, ``"2e9"`` -> bytes; ``ValueError`` otherwise.

    Parameters
    ----------
    text : str
        A positive number, optionally followed by a unit: ``B``, ``k``/``kB``,
        ``M``/``MB``, ``G``/``GB``, ``T``/``TB`` (powers of 10) or ``KiB``,
        ``MiB``, ``GiB``, ``TiB`` (powers of 2); case-insensitive, blanks allowed.

    Returns
    -------
    int
        The size in bytes (truncated to an integer).

    Raises
    ------
    ValueError
        If ``text`` is not such a size, or the size is not finite and positive.
    """
    m = re.fullmatch(r"\s*([0-9]+(?:\.[0-9]*)?(?:[eE][+-]?[0-9]+)?)\s*([A-Za-z]*)\s*", text)
    if m is None or m[2].lower() not in _UNITS:
        raise ValueError(
            f"{MEMORY_ENV} must be a size such as 4GiB, 500MB or 2e9 (bytes), got {text!r}"
        )
    value = float(m[1]) * _UNITS[m[2].lower()]
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"{MEMORY_ENV} must be a positive size, got {text!r}")
    return int(value)


def format_bytes(n: float) -> str:
    """Bytes in binary units, 3 significant digits (``1.5 GiB``); huge values in powers of 10.

    Parameters
    ----------
    n : float
        A number of bytes (may be ``inf``).

    Returns
    -------
    str
        ``"1.5 GiB"``, ``"812 B"``, ``"2.0e+20 B"`` (from 1 EiB on) or
        ``"an unbounded number of bytes"`` for a non-finite ``n``.
    """
    if not math.isfinite(n):
        return "an unbounded number of bytes"
    if n >= 1 << 60:
        return f"{n:.1e} B"
    for unit, size in (("TiB", 1 << 40), ("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{int(n)} B"


def memory_limit() -> int:
    """The memory limit in bytes: ``FLATLAB_MAX_MEMORY`` if set, else 4 GiB.

    Returns
    -------
    int
        :func:`parse_bytes` of the environment variable :data:`MEMORY_ENV`, or
        :data:`DEFAULT_MEMORY_LIMIT` when it is unset or blank.

    Raises
    ------
    ValueError
        If the environment variable is set but is not a valid size.
    """
    text = os.environ.get(MEMORY_ENV, "").strip()
    return DEFAULT_MEMORY_LIMIT if not text else parse_bytes(text)


@dataclass(frozen=True)
class MemoryEstimate:
    """Estimated peak memory of a run, in bytes, by part.

    ``parts`` maps a description to ``(bytes, keys, hint)``: the scenario keys
    that drive that part and what to change to go lower.

    Parameters
    ----------
    steps : float
        Number of recorded time samples (a float, so that absurd sizes give
        ``inf`` rather than overflow).
    robots : int
        Number of robots, leader included.
    parts : dict[str, tuple[float, str, str]]
        ``{description: (bytes, keys, hint)}``; :attr:`total` is the sum of the
        bytes and :meth:`largest` the biggest part.
    """

    steps: float
    robots: int
    parts: dict[str, tuple[float, str, str]]

    @property
    def total(self) -> float:
        return float(sum(p[0] for p in self.parts.values()))

    def largest(self) -> tuple[str, float, str, str]:
        name = max(self.parts, key=lambda k: self.parts[k][0])
        return name, *self.parts[name]


def scenario_dt(sc) -> float:
    from .simulate import DEFAULT_DT, FOLLOWER_FRAME_DT

    if sc.dt is not None:
        return sc.dt
    if sc.plant.model == "kinematic" and sc.formation.bearing_frame == "follower":
        return FOLLOWER_FRAME_DT
    return DEFAULT_DT


#: Without ``output_dt``, runs of more than this many robots record at most about
#: :data:`DEFAULT_RECORDED` robot-samples (smaller runs record every step, as always).
FULL_RECORD_MAX_ROBOTS = 100
DEFAULT_RECORDED = 1_000_000


def output_every(sc) -> int:
    """Steps between recorded samples of scenario ``sc`` (1: every step).

    ``output_dt / dt`` when the scenario sets ``output_dt``; otherwise 1 for up to
    :data:`FULL_RECORD_MAX_ROBOTS` robots, and for larger runs the smallest number of
    steps that records at most :data:`DEFAULT_RECORDED` robot-samples. The summaries are
    accumulated over every step whatever this is.

    Parameters
    ----------
    sc : flatlab.scenario.Scenario

    Returns
    -------
    int
    """
    dt = scenario_dt(sc)
    if sc.output_dt is not None:
        return max(1, round(sc.output_dt / dt))
    robots = 1 + len(sc.followers)
    if robots <= FULL_RECORD_MAX_ROBOTS:
        return 1
    with np.errstate(over="ignore"):
        steps = (sc.duration + sc.settle) / dt
    if not np.isfinite(steps) or steps > 1e15:
        return 1
    return max(1, math.ceil(robots * round(steps) / DEFAULT_RECORDED))


def streams(sc) -> bool:
    """Whether the run of ``sc`` records only every :func:`output_every`-th sample.

    True when the compiled kernel runs it (:func:`flatlab.sim.fused.fusable`, the predicate
    the simulators use: kinematic plant, planned references in the leader's frame, no
    wheel saturation, the default flatness law and slot followers), numba is installed
    and chosen (:func:`flatlab.sim.fused.kernel_backend`) and ``output_every(sc) > 1``;
    otherwise every step is recorded (and the outputs thinned afterwards).

    Parameters
    ----------
    sc : flatlab.scenario.Scenario

    Returns
    -------
    bool
    """
    from .sim.fused import fusable, kernel_backend

    c = sc.controller
    default = c.law == "flatness" and not c.law_options and sc.formation.follower_law == "slot"
    if not fusable(plant=sc.plant.model, reference=sc.formation.reference,
                   bearing_frame=sc.formation.bearing_frame,
                   saturate_wheels=c.saturate_wheels, default=default) or output_every(sc) <= 1:
        return False
    with np.errstate(over="ignore"):
        work = (1 + len(sc.followers)) * (sc.duration + sc.settle) / scenario_dt(sc)
    try:
        return kernel_backend(None, work) == "numba"
    except ValueError:
        return False


def memory_estimate(sc, *, out: bool = False) -> MemoryEstimate:
    """Estimate the peak memory of ``flatlab simulate`` on scenario ``sc``.

    Parameters
    ----------
    sc : flatlab.scenario.Scenario
    out : bool
        Whether ``--out`` files are written (figures and tables).

    Returns
    -------
    MemoryEstimate
        Computed in floating point from the sizes alone, so absurd sizes give
        a huge (or infinite) estimate instead of overflowing.
    """
    dt = scenario_dt(sc)
    with np.errstate(over="ignore"):
        steps = (sc.duration + sc.settle) / dt + 1.0
        if streams(sc):  # only the recorded samples are held (summaries are streamed)
            steps = np.floor((steps - 1.0) / output_every(sc)) + 2.0
    robots = 1 + len(sc.followers)
    model = sc.plant.model if sc.plant.model in _PER_SAMPLE else "dynamic"  # a plug-in: sampled
    per = _PER_ROBOT_SAMPLE[model] + (_PER_ROBOT_SAMPLE_OUT if out else 0)
    size_keys = "duration, dt" + (", settle" if sc.settle else "")
    parts = {
        "the recorded run": (
            steps * (robots * per + _PER_SAMPLE[model]) + _FIXED,
            size_keys,
            "a shorter duration"
            + (" or settle" if sc.settle else "")
            + ", a larger dt or fewer followers",
        ),
    }
    nd = round(sc.plant.delay / dt) if sc.plant.delay else 0
    if nd:
        parts["the delay line"] = (
            nd * (robots * 16 + _DELAY_SLOT),
            "plant.delay, dt",
            "a shorter plant.delay or a larger dt",
        )
    mc = sc.monte_carlo
    if mc is not None:
        chunk = min(mc.chunk_size, mc.trials)
        step = _PER_TRIAL_ROBOT_STEP_NOISE if any(sc.noise.pose) else 0
        parts["one Monte Carlo chunk"] = (
            chunk * robots * (steps * step + _PER_TRIAL_ROBOT_STEP_STATE + nd * 16),
            "monte_carlo.chunk_size",
            "a smaller monte_carlo.chunk_size (the results do not depend on it)",
        )
        parts["the Monte Carlo metrics"] = (
            mc.trials * robots * _PER_TRIAL_ROBOT_METRICS,
            "monte_carlo.trials",
            "fewer monte_carlo.trials",
        )
    return MemoryEstimate(steps, robots, parts)


def check_resources(sc, *, out: bool = False) -> MemoryEstimate:
    """Raise :class:`~flatlab.scenario.ScenarioError` if ``sc`` would need too much memory.

    The message names the keys behind the largest part, the estimate, the limit
    and how to go lower (or raise the limit with ``FLATLAB_MAX_MEMORY``). Within the
    limit, the plan is checked too (:func:`check_plan`, once per scenario object).

    Parameters
    ----------
    sc : flatlab.scenario.Scenario
        The scenario to check.
    out : bool
        Whether ``--out`` files are written (figures and tables).

    Returns
    -------
    MemoryEstimate
        The estimate of :func:`memory_estimate`, when it is within the limit.

    Raises
    ------
    flatlab.scenario.ScenarioError
        If the estimate exceeds :func:`memory_limit`, ``FLATLAB_MAX_MEMORY``
        is not a valid size, or the plan fails :func:`check_plan`.
    """
    from .errors import ScenarioError

    try:
        limit = memory_limit()
    except ValueError as err:
        raise ScenarioError(sc.source, "", str(err)) from None
    est = memory_estimate(sc, out=out)
    total = est.total
    if total <= limit:
        if not sc.__dict__.get("_plan_checked"):  # once per scenario (the CLI, then the run)
            fm = _formation(sc)
            check_plan(sc, fm)
            check_linearized(sc, fm)
            object.__setattr__(sc, "_plan_checked", True)
        return est
    what, size, keys, hint = est.largest()
    steps = f"{est.steps:.3g} steps" if math.isfinite(est.steps) else "an unbounded number of steps"
    raise ScenarioError(
        sc.source,
        keys,
        f"the run would need about {format_bytes(total)} ({steps} x {est.robots} robots; "
        f"{what}: {format_bytes(size)}), above the limit of {format_bytes(limit)}; use {hint}, "
        f"or raise the limit with {MEMORY_ENV}=<size, e.g. 16GiB>",
    )


# --------------------------------------------------------------------------- sampled stability


def rk4_factor(z):
    """RK4's amplification factor ``R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24``.

    Parameters
    ----------
    z : complex or array_like
        ``h * s``: the step times an eigenvalue of the continuous system.

    Returns
    -------
    complex or ndarray
        ``R(z)``, of the shape of ``z``; one RK4 step multiplies the mode by it.
    """
    return 1 + z * (1 + z * (1 / 2 + z * (1 / 6 + z / 24)))


def _zoh_matrix(rho0: float, rho1: float, h: float, delay_steps: int) -> np.ndarray:
    """Discrete error loop of ``e'' = u``, ``u = -rho0 e - rho1 e'`` sampled, held, delayed."""
    n = 2 + delay_steps
    A = np.zeros((n, n))
    A[0, :2] = (1.0, h)
    A[1, :2] = (0.0, 1.0)
    gain = np.array([-rho0, -rho1])
    applied = 1 + delay_steps if delay_steps else None  # column of the u acting this step
    hold = np.array([h * h / 2, h])
    if applied is None:
        A[:2, :2] += np.outer(hold, gain)
    else:
        A[:2, applied] += hold
        A[2, :2] = gain  # u_k enters the delay line
        for i in range(3, n):
            A[i, i - 1] = 1.0
    return A


#: Above this many delay steps the sampled loops are judged by their continuous delay margin.
EXACT_DELAY_STEPS = 64


def _delay_margin_ratio(rho0: float, rho1: float, tau: float) -> float:
    """``tau / (delay margin)`` of ``L(s) = (rho1 s + rho0) e^(-s tau) / s^2`` (< 1: stable).

    ``|L(jw)|`` falls monotonically, so there is one crossover ``wc``
    (``wc^4 = rho1^2 wc^2 + rho0^2``); the loop stays stable while
    ``wc tau < atan2(rho1 wc, rho0)``, its phase margin.
    """
    wc2 = 0.5 * (rho1 * rho1 + math.sqrt(rho1**4 + 4 * rho0 * rho0))
    wc = math.sqrt(wc2)
    return wc * tau / math.atan2(rho1 * wc, rho0)


@functools.lru_cache(maxsize=4096)  # a scenario checks the same few gain sets many times
def error_loop_radius(
    rho0: float, rho1: float, dt: float, plant: str = "kinematic", delay_steps: int = 0
) -> float:
    """Stability measure of the discrete flat-error loop: < 1 when the error decays.

    ``plant = "kinematic"``: RK4 with the law inside each stage, ``max |R(dt s)|``
    over the poles ``s`` of ``s^2 + rho1 s + rho0``. ``"dynamic"``: the spectral
    radius of the law sampled every ``dt``, held, and applied ``delay_steps``
    steps late; beyond :data:`EXACT_DELAY_STEPS` steps, the ratio of the
    delay (plus half a step for the hold) to the continuous loop's delay margin.

    Parameters
    ----------
    rho0, rho1 : float
        Gains of the error dynamics ``e'' + rho1 e' + rho0 e = 0`` (1/s^2, 1/s).
    dt : float
        Time step, s.
    plant : {"kinematic", "dynamic"}
        How the law is applied: inside every RK4 stage (kinematic), or sampled
        and held (dynamic; any value other than ``"kinematic"``).
    delay_steps : int
        Whole steps of input delay (dynamic plant only), >= 0.

    Returns
    -------
    float
        The radius (``inf`` if the loop matrix is not finite); below 1 the
        sampled error decays.
    """
    with np.errstate(all="ignore"):
        if plant == "kinematic":
            poles = np.roots([1.0, rho1, rho0])
            r = float(np.max(np.abs(rk4_factor(dt * poles))))
        elif delay_steps > EXACT_DELAY_STEPS:
            r = _delay_margin_ratio(rho0, rho1, (delay_steps + 0.5) * dt)
        else:
            A = _zoh_matrix(rho0, rho1, dt, delay_steps)
            if not np.all(np.isfinite(A)):
                return math.inf
            r = float(np.max(np.abs(np.linalg.eigvals(A))))
    return r if math.isfinite(r) else math.inf


def max_stable_dt(
    rho0: float, rho1: float, plant: str = "kinematic", delay: float = 0.0, *, rtol: float = 1e-4
) -> float:
    """Largest step ``dt`` (s) for which :func:`error_loop_radius` stays below 1.

    With a ``delay`` (s) the delay counts whole steps, ``round(delay / dt)``.
    Found by bisection from the step at which ``|s| dt = 1`` (always stable).

    Parameters
    ----------
    rho0, rho1 : float
        Gains of the error dynamics ``e'' + rho1 e' + rho0 e = 0`` (1/s^2, 1/s),
        not both zero.
    plant : {"kinematic", "dynamic"}
        As for :func:`error_loop_radius`.
    delay : float
        Input delay, s (0: none).
    rtol : float
        Relative width of the final bisection bracket.

    Returns
    -------
    float
        The largest stable step, s (the lower end of the bracket, so stable).
    """
    fast = float(np.max(np.abs(np.roots([1.0, rho1, rho0]))))

    def stable(h):
        nd = round(delay / h) if delay else 0
        return error_loop_radius(rho0, rho1, h, plant, nd) < 1.0

    lo, hi = 0.0, 4.0 / fast
    while stable(hi):  # pragma: no cover - 4/|s| is past both stability regions
        lo, hi = hi, 2 * hi
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if stable(mid):
            lo = mid
        else:
            hi = mid
        if hi - lo <= rtol * hi:
            break
    return lo


def first_order_radius(gain: float, delay_steps: int = 0) -> float:
    """Stability measure of ``w[k+1] = w[k] + gain (w_cmd - w[k - delay_steps])`` (< 1: stable).

    The computed-torque turn-rate loop of the dynamic plant, with
    ``gain = omega_bandwidth * dt``: the largest root of ``z^(d+1) - z^d + gain``;
    beyond :data:`EXACT_DELAY_STEPS` steps, ``gain (d + 1/2) / (pi/2)``, the
    delay over the delay margin of ``w' = bw (w_cmd - w(t - tau))``.

    Parameters
    ----------
    gain : float
        Loop gain per step, ``omega_bandwidth * dt`` (dimensionless).
    delay_steps : int
        Whole steps of input delay ``d``, >= 0.

    Returns
    -------
    float
        The largest root magnitude (``inf`` if ``gain`` is not finite); below 1
        the loop is stable.
    """
    if delay_steps > EXACT_DELAY_STEPS:
        return gain * (delay_steps + 0.5) / (math.pi / 2)
    coeffs = np.zeros(delay_steps + 2)
    coeffs[0], coeffs[1] = 1.0, -1.0
    coeffs[-1] += gain
    with np.errstate(all="ignore"):
        if not np.all(np.isfinite(coeffs)):
            return math.inf
        return float(np.max(np.abs(np.roots(coeffs))))


def max_stable_gain(delay_steps: int = 0) -> float:
    """Largest ``omega_bandwidth * dt`` keeping :func:`first_order_radius` below 1.

    Parameters
    ----------
    delay_steps : int
        Whole steps of input delay, >= 0.

    Returns
    -------
    float
        The largest stable gain, found by bisection on ``[0, 2]`` (2 without
        delay, falling as the delay grows).
    """
    lo, hi = 0.0, 2.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if first_order_radius(mid, delay_steps) < 1.0 else (lo, mid)
    return lo


# --------------------------------------------------------------------------- divergence


def scene_size(result) -> float:
    """Diagonal of the box holding every reference and start position of a run, >= 1 m.

    Parameters
    ----------
    result : flatlab.simulate.FormationResult
        A finished run (its ``reference`` and ``state`` arrays); non-finite
        points are left out of the box.

    Returns
    -------
    float
        The diagonal, m, at least 1 (also 1 if it is not finite).
    """
    ref = result.reference[..., 0]  # (n, robots, 2)
    pts = np.concatenate([ref.reshape(-1, 2), result.state[0, ..., :2].reshape(-1, 2)])
    with np.errstate(all="ignore"):
        box = pts[np.all(np.isfinite(pts), axis=1)]
        scene = float(np.hypot(*(box.max(0) - box.min(0)))) if len(box) else 0.0
    return max(scene, 1.0) if math.isfinite(scene) else 1.0


def planned_scene_size(fm, result) -> float:
    """:func:`scene_size` from every robot's *planned* reference (and start position).

    For runs whose references are built from the measured robots (``reference =
    "measured"``): their recorded references move with the robots, so a box of them grows
    with a divergence and hides it. At most about :data:`PLAN_SAMPLES` robot-samples of the
    plan are evaluated (every sample of ``result.t`` for ordinary runs).

    Parameters
    ----------
    fm : flatlab.formation.Formation
        The run's formation.
    result : flatlab.simulate.FormationResult
        A finished run (its times and start positions).

    Returns
    -------
    float
        The diagonal, m, at least 1.
    """
    t = np.asarray(result.t, dtype=float)
    every = max(1, math.ceil(len(t) * fm.n_robots / PLAN_SAMPLES))
    ts = np.unique(np.concatenate([t[::every], t[-1:]]))
    with np.errstate(all="ignore"):
        ref = fm.planned_jets(ts, 0)[..., 0]  # (m, robots, 2)
        pts = np.concatenate([ref.reshape(-1, 2), result.state[0, ..., :2].reshape(-1, 2)])
        box = pts[np.all(np.isfinite(pts), axis=1)]
        scene = float(np.hypot(*(box.max(0) - box.min(0)))) if len(box) else 0.0
    return max(scene, 1.0) if math.isfinite(scene) else 1.0


def divergence(result, scene: float | None = None) -> dict | None:
    """Whether a finished run diverged: ``None`` if not, else where and how.

    A run has diverged when a state is non-finite, or when some robot's
    tracking error exceeds :data:`DIVERGENCE_FACTOR` times the scene size: the
    diagonal of the box holding every reference position and start position
    (at least 1 m). Returns ``{"robot", "time", "error", "scene"}``.

    Parameters
    ----------
    result : flatlab.simulate.FormationResult
        A finished run.
    scene : float, optional
        The scene size, m, to judge against (:func:`planned_scene_size` for a run
        whose references are built from the measured robots); default
        :func:`scene_size` of ``result``.

    Returns
    -------
    dict or None
        ``None`` if the run stayed bounded; else the first bad sample:
        ``{"robot": name, "index": robot index, "time": s, "error": tracking
        error in m (``None`` if not finite), "scene": scene size in m}``.
    """
    err = result.tracking_error  # (n, robots)
    scene = scene_size(result) if scene is None else float(scene)
    with np.errstate(all="ignore"):
        bad = ~np.isfinite(err) | (err > DIVERGENCE_FACTOR * scene)
        bad |= ~np.all(np.isfinite(result.state), axis=-1)
    if not bad.any():
        return None
    k, i = np.unravel_index(int(np.argmax(bad.reshape(-1))), bad.shape)
    e = float(err[k, i])
    return {
        "robot": result.names[i],
        "index": int(i),
        "time": float(result.t[k]),
        "error": e if math.isfinite(e) else None,
        "scene": scene,
    }


# --------------------------------------------------------------------------- the plan


#: Largest turn of a robot's planned direction of travel in one step ``dt`` while it moves,
#: rad. The tracking law sees its reference once per step; a reference turning by more
#: than this between two samples (or flipping by pi where a route turns back without
#: stopping) is a jump to it, not a motion it can follow. The examples turn by at most
#: 0.023 rad per step, twenty times less.
MAX_TURN_PER_STEP = 0.5
#: :func:`check_plan` does not judge turns of a robot nobody follows where the leader, within
#: this share of a leg's time from a planned rest, is slower than :data:`REST_SPEEDS` times
#: ``v_floor``, while the robot's slot moves next to nothing (at most :data:`MAX_DASH` times
#: what the leader may drive there): the regularised heading near rest, not the motion, sets
#: the slots' directions (the quintic timing law's speed at a tenth of a leg from its rest is
#: 0.26 of its peak, so a leg's middle is always judged). A slot that moves more is judged.
REST_WINDOW = 0.1
REST_SPEEDS = 3.0
#: At most this many robot-samples are evaluated by :func:`check_plan` on its grid (beyond,
#: the grid is coarser than ``dt``; the intervals the derivatives cannot clear are sampled
#: again every ``dt``, within as many robot-samples more).
PLAN_SAMPLES = 2_000_000


def scenario_box(sc) -> tuple[np.ndarray, np.ndarray]:
    """Box (lower and upper corner, m) of the geometry a scenario states, before any plan.

    The leader's ``start``/``goal``, ``points``, the circle (``center +- radius``) or the
    figure-eight (``center +- size``), every ``initial`` position, widened by the longest
    chain of follower ``distance`` values (a slot is at most that far from the leader).

    Parameters
    ----------
    sc : flatlab.scenario.Scenario

    Returns
    -------
    (ndarray, ndarray)
        The lower and upper corners, shape (2,) each.
    """
    ld = sc.leader
    pts = [p for p in (ld.start, ld.goal) if p is not None] + list(ld.points or ())
    if ld.center is not None:
        r = ld.radius if ld.path == "circle" else ld.size
        pts += [(ld.center[0] - r, ld.center[1] - r), (ld.center[0] + r, ld.center[1] + r)]
    pts += [p[:2] for p in [ld.initial] + [f.initial for f in sc.followers] if p is not None]
    reach = {ld.name: 0.0}
    for i in sc.topological_order():
        f = sc.followers[i]
        reach[f.name] = reach[f.leader] + f.distance
    pad = max(reach.values())
    box = np.asarray(pts, dtype=float).reshape(-1, 2)
    return box.min(0) - pad, box.max(0) + pad


def _fastest_leg(sc) -> int:
    """Index ``k`` of the waypoint ``times[k]`` whose leg is the fastest for its length."""
    pts = np.asarray(sc.leader.points, dtype=float)
    chords = np.hypot(*np.diff(pts, axis=0).T)
    share = np.diff(np.asarray(sc.leader.times, dtype=float)) / sc.duration
    return int(np.argmax(chords / (chords.sum() * share))) + 1


def _plan_key(sc, fm, robot: int) -> tuple[str, str]:
    """The key to blame for a bad plan of ``fm.names[robot]``, and what to do instead."""
    ld = sc.leader
    if robot:
        name = fm.names[robot]
        index = next(i for i, f in enumerate(sc.followers) if f.name == name)
        if sc.followers[index].__dict__.get("_shape"):
            return ("formation.shape.spacing", "use a smaller spacing or count, or a slower or "
                    "wider leader path")
        depth = int(fm.depth[robot])
        chain = f" (link {depth} of a chain)" if depth > 1 else ""
        return (f"followers[{index}].distance", f"use a shorter distance{chain}, fewer links, or a "
                "slower or wider leader path")
    if ld.path == "waypoints":
        pts = np.asarray(ld.points, dtype=float)
        legs = np.diff(pts, axis=0)

        def against(heading, leg):
            return float(np.dot((math.cos(heading), math.sin(heading)), leg)) < 0

        if ld.start_heading is not None and against(ld.start_heading, legs[0]):
            return "leader.start_heading", "use a start_heading along the first leg, or none"
        if ld.goal_heading is not None and against(ld.goal_heading, legs[-1]):
            return "leader.goal_heading", "use a goal_heading along the last leg, or none"
        for j in range(1, len(pts) - 1):
            if j not in (ld.stop_at or ()) and float(np.dot(legs[j - 1], legs[j])) < 0:
                return ("leader.stop_at", f"add {j} to stop_at (the leader then stops at "
                        f"points[{j}] and backs up, a cusp), or points that do not turn back")
        if ld.times is not None:
            return (f"leader.times[{_fastest_leg(sc)}]", "use times that give each leg time in "
                    "proportion to its length, or no times (by arc length)")
        return "leader.points", "use points further apart, or a longer duration"
    if ld.path == "rest_to_rest":
        for key in ("start_heading", "goal_heading"):
            if getattr(ld, key) is not None:
                return f"leader.{key}", "use headings closer to the direction from start to goal"
    return "duration", "use a longer duration or fewer laps"


def check_plan(sc, fm=None) -> None:
    """Refuse a scenario whose plan leaves its geometry or asks a robot to jump.

    Three checks on the planned references of every robot, before the run:

    * the leader's plan stays within the scenario's own box (:func:`scenario_box`) widened by
      its diagonal (at least 1 m): a plan beyond is one that flew off (e.g. waypoint
      ``times`` crowding two points into a microsecond), not the route written;
    * no robot's planned direction of travel turns by more than :data:`MAX_TURN_PER_STEP`
      rad in one step ``dt`` while it moves: not where a route turns back without a stop
      (the direction flips), nor where a slot on a chain too deep for the path's curvature
      swings round. With ``bearing_frame = "follower"`` a follower's slot hangs on its own
      heading, which on its reference is a trailer of its parent (:func:`_follower_frame`):
      that heading is what is judged;
    * no robot's planned reference moves between two samples by more than
      :data:`MAX_DASH` times the most its plan's own speeds allow (:func:`_judge`): near a
      rest, where turns of direction are not judged, a slot that moves next to nothing may
      turn freely, one that dashes off must not.

    The plan is sampled every ``dt`` up to :data:`PLAN_SAMPLES` robot-samples; beyond, the
    grid is coarser and every interval where the derivatives cannot rule out a turn past the
    bound (:func:`_turn_bound`) is sampled again every ``dt``, within another
    :data:`PLAN_SAMPLES` robot-samples: the check evaluates at most twice that many.

    Parameters
    ----------
    sc : flatlab.scenario.Scenario
    fm : flatlab.formation.Formation, optional
        The scenario's formation (built here when not given).

    Raises
    ------
    flatlab.scenario.ScenarioError
        Naming the key to change (``leader.times[i]``, ``leader.stop_at``,
        ``leader.start_heading``, ``followers[i].distance``, ``formation.shape.spacing``,
        ...), what the plan does and what is accepted.
    """
    from .errors import ScenarioError

    if fm is None:
        fm = _formation(sc)
    tr = fm.trajectory
    dt = scenario_dt(sc)
    T = float(tr.tf - tr.t0)
    lo, hi = scenario_box(sc)
    margin = max(float(np.hypot(*(hi - lo))), 1.0)
    t = np.linspace(tr.t0, tr.tf, 4001)
    extra = getattr(tr, "times", None)
    if extra is not None:
        t = np.unique(np.concatenate([t, np.asarray(extra, dtype=float)]))
    with np.errstate(all="ignore"):
        p = tr.flag(t, 0)[..., 0]
        out = np.max(np.maximum(lo - margin - p, p - hi - margin), axis=-1)
    bad = ~np.isfinite(out) | (out > 0)
    if bad.any():
        k = int(np.argmax(bad))
        key, fix = _plan_key(sc, fm, 0)
        where = (f"[{p[k, 0]:.3g}, {p[k, 1]:.3g}] m" if np.all(np.isfinite(p[k]))
                 else "a non-finite position")
        raise ScenarioError(sc.source, key, f"the leader's plan reaches {where} at t = "
                            f"{t[k] - tr.t0:.4g} s, outside the scenario's geometry "
                            f"(x {lo[0]:.3g} .. {hi[0]:.3g}, y {lo[1]:.3g} .. {hi[1]:.3g} m, "
                            f"with a margin of {margin:.3g} m): the plan flies off; "
                            f"accepted: a plan within that box; {fix}")
    own = fm.bearing_frame == "follower"
    n = int(min(max(math.ceil(T / dt - 1e-9), 1), max(PLAN_SAMPLES // fm.n_robots, 200)))
    t = tr.t0 + (T / n) * np.arange(n + 1)
    j = _Judged(fm, dt, margin + float(np.max(np.abs(np.concatenate([lo, hi])))))
    flagged = []  # intervals of a coarse grid the derivatives cannot clear, and their bounds
    blocks = _follower_frame(sc, fm, t) if own else _planned_derivatives(fm, t)
    for tb, cols, F, d1, d2, heading in blocks:
        deferred = j.judge(tb, cols, F, d1, d2, heading, coarse=n < T / dt * (1 - 1e-9))
        if deferred is not None:
            flagged.append(deferred)
    if flagged:
        _refine(fm, j, flagged, dt, own)
    j.raise_if_bad(sc, ScenarioError)


#: A planned reference may move between two samples by at most this many times its plan's
#: peak speed times their spacing (:func:`check_plan`). A plan whose positions and
#: derivatives agree never moves by more than its peak speed times the spacing (the mean
#: value theorem; the peak sampled on the same grid, so within a few per cent); a slot whose
#: position runs ahead of its own derivatives -- near a rest, where the parent's heading rate
#: is regularised below ``v_floor`` but the slot hangs on the exact heading -- asks the robot
#: for a dash it is nowhere else asked to drive. The examples move by at most 1.0 times.
MAX_DASH = 2.0


class _Judged:
    """What :func:`check_plan` found so far, per robot: the worst turn and dash, and when."""

    def __init__(self, fm, dt: float, scale: float) -> None:
        tr = fm.trajectory
        self.fm, self.tr, self.dt = fm, tr, dt
        r = fm.n_robots
        self.worst, self.when = np.zeros(r), np.zeros(r)
        self.peak = np.zeros(r)  # planned speed, m/s
        self.dash, self.dash_when = np.zeros(r), np.zeros(r)  # mean speed between samples
        self.dash_step = np.zeros(r)  # the distance that speed moves in one step dt, m
        self.rests = np.asarray(getattr(tr, "rest_times", (tr.t0, tr.tf)), dtype=float)
        self.parents = np.isin(np.arange(r), fm.parent)
        self.legs = np.diff(self.rests)
        self.tol = 1e-12 * scale  # m: rounding of a position (scale: the largest, m)

    def judge(self, tb, cols, F, d1, d2, heading, coarse: bool, pairs=None):
        """Judge the pairs of neighbouring samples ``tb``; the turn bounds of a coarse grid.

        ``heading`` (follower frame): ``(theta, theta', bound)``, the robots' trailer headings,
        their rates and a bound on the rate between samples; else the direction of travel
        ``F'`` is judged. ``pairs`` masks the pairs to judge (refinement: pieces of grid).
        """
        from .paths import path_direction

        fm, tr, dt = self.fm, self.tr, self.dt
        h = np.diff(tb)[:, None]
        idx = np.arange(fm.n_robots)[cols]
        # Coming to (or leaving) a planned rest, once the leader is slower than a few v_floor,
        # the law's regularised 1/v sets the headings, not the motion: a slot there barely
        # moves, and a turn of its direction moves nothing, unless the robot is followed (its
        # followers' slots swing round with its heading). Mid-leg nothing is excused; and
        # what moves more than next to nothing is judged by the dash below, everywhere.
        rests, legs = self.rests, self.legs
        jj = np.clip(np.searchsorted(rests, tb) - 1, 0, len(legs) - 1)
        gap = np.minimum(tb - rests[jj], rests[jj + 1] - tb)
        lead = np.hypot(*np.moveaxis(tr.flag(tb, 1)[..., 1], -1, 0))
        resting = (gap < REST_WINDOW * legs[jj]) & (lead < REST_SPEEDS * fm.v_floor)
        away = ~resting[:, None] | self.parents[None, cols]
        away = away[1:] & away[:-1]
        with np.errstate(all="ignore"):
            speed = np.hypot(d1[..., 0], d1[..., 1])
            self.peak[idx] = np.fmax(self.peak[idx], np.nanmax(speed, axis=0))
            peak = self.peak[idx]
            if heading is None:
                sign = path_direction(tr, tb)[:, None, None]
                if np.any(sign < 0):  # reversed legs: the direction of travel is -F'
                    d1, d2 = d1 * sign, d2 * sign
                cross = d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]
                omega = np.abs(cross) / np.maximum(speed**2, fm.v_floor**2)
                u = d1 / np.maximum(speed, 1e-300)[..., None]
                cosang = np.clip(np.sum(u[1:] * u[:-1], axis=-1), -1.0, 1.0)
                turn = np.arccos(cosang)  # (m - 1, robots) between neighbouring samples
                moving = (speed[1:] > 1e-9 * peak) & (speed[:-1] > 1e-9 * peak)
                rate = np.maximum(omega[1:], omega[:-1])
                bound = _turn_bound(speed, d2, h) if coarse else None  # (dv, v)
            else:  # the follower frame: the robot's own heading, always judged
                theta, omega, limit = heading
                turn = np.abs(np.angle(np.exp(1j * np.diff(theta, axis=0))))
                moving = np.ones(turn.shape, dtype=bool)
                away = np.ones(turn.shape, dtype=bool)
                rate = np.maximum(np.abs(omega[1:]), np.abs(omega[:-1]))
                rate = rate if not coarse else np.maximum(rate, np.maximum(limit[1:], limit[:-1]))
                bound = None
            if not coarse:
                per_step = turn * (dt / h)
            else:  # a coarse grid: intervals the derivatives cannot clear are sampled again;
                # the others turn at most at the mean rate between samples (or the peak rate)
                jump = (turn > np.pi / 2) & (turn > 2 * rate * h)
                per_step = np.where(jump, np.pi, np.maximum(rate, turn / h) * dt)
            # The excuse near a rest holds while the slot moves next to nothing: no more than
            # the leader may drive there (REST_SPEEDS v_floor), twice over for the swing of
            # the slot about the heading (the examples: 1.35 times). A slot that moves more
            # there is judged as mid-leg: its turn is a turn the robot must drive.
            dF = np.diff(F, axis=0)
            moved = np.hypot(dF[..., 0], dF[..., 1])  # (m - 1, robots), m
            if away.all():
                ok = moving
            else:
                ok = moving & (away | (moved > MAX_DASH * REST_SPEEDS * fm.v_floor * h))
            ok = ok if pairs is None else ok & pairs[:, None]
            per_step = np.where(ok, per_step, 0.0)
            per_step[~np.isfinite(per_step)] = np.pi
            gaps = h > 0 if pairs is None else (h > 0) & pairs[:, None]
            dash = np.divide(moved, h, out=np.zeros_like(moved), where=gaps)  # m/s
            dash[moved <= self.tol] = 0.0  # rounding of a position at rest
            dash[np.isnan(dash)] = np.inf
        deferred = None
        if bound is not None:  # intervals the derivatives cannot clear: judged when sampled
            dv, v = bound  # again (their coarse verdict kept for later)
            over = ok & ~(dv <= v * math.sin(MAX_TURN_PER_STEP / 2))  # (nan: cannot clear)
            rows = np.flatnonzero(np.any(over, axis=1))
            if rows.size:
                cone = np.where(over[rows], _cone(dv[rows], v[rows]), 0.0)
                deferred = (tb[rows], tb[rows + 1], np.max(cone, axis=1),
                            idx[np.any(over[rows], axis=0)], idx, per_step[rows].copy())
                per_step[rows] = np.where(over[rows], 0.0, per_step[rows])
        self._keep(idx, per_step, dash, tb)
        return deferred

    def _keep(self, idx, per_step, dash, tb) -> None:
        arange = np.arange(per_step.shape[1])
        k = np.argmax(per_step, axis=0)
        top = per_step[k, arange]
        better = top > self.worst[idx]
        self.worst[idx[better]], self.when[idx[better]] = top[better], tb[k[better]] - self.tr.t0
        k = np.argmax(dash, axis=0)
        top = dash[k, arange]
        better = top > self.dash[idx]
        self.dash[idx[better]] = top[better]
        self.dash_when[idx[better]] = tb[k[better]] - self.tr.t0
        self.dash_step[idx[better]] = top[better] * self.dt  # moved in one step dt

    def raise_if_bad(self, sc, error) -> None:
        fm, dt = self.fm, self.dt
        over = np.flatnonzero(self.worst > MAX_TURN_PER_STEP)
        dashing = np.flatnonzero(self.dash > MAX_DASH * self.peak)
        if over.size:
            robot = int(over[np.argmin(fm.depth[over])])  # the first link that fails
            turn, t_bad = float(self.worst[robot]), float(self.when[robot])
            name = fm.names[robot]
            children = np.flatnonzero(fm.parent == robot)
            swings = ""
            own = fm.bearing_frame == "follower"  # there a slot hangs on its own heading
            if robot and children.size and not own:  # its followers' slots swing round with it
                swings = f", and the slot of {fm.names[children[0]]!r} with it"
                robot = int(children[0])
            key, fix = _plan_key(sc, fm, robot)
            what = ("flips round (the route turns back without stopping)" if turn > 3.0 else
                    f"turns by {turn:.3g} rad")
            if own and robot:  # the trailer: a longer lever turns slower
                what = (f"(hanging on its own heading, bearing_frame = 'follower') turns by "
                        f"{turn:.3g} rad")
                fix = ("use a longer distance or a bearing nearer 0 or pi (the heading turns at "
                       "up to the parent's speed / (distance |cos(bearing)|)), a slower leader "
                       "path, or bearing_frame = 'leader'")
            raise error(sc.source, key, f"the planned reference of {name!r} {what} in one step "
                        f"of dt = {_fmt_s(dt)} s at t = {t_bad:.4g} s{swings}: the robot would "
                        f"be asked to jump; accepted: at most {MAX_TURN_PER_STEP:g} rad per "
                        f"step; {fix}")
        if dashing.size:
            robot = int(dashing[np.argmin(fm.depth[dashing])])
            name = fm.names[robot]
            key, fix = _plan_key(sc, fm, robot)
            lead_key = _plan_key(sc, fm, 0)
            if fm.depth[robot] == 1 and lead_key[0].endswith(("_heading", "stop_at")):
                key, fix = lead_key  # the leader's heading swings at low speed: its key
            raise error(sc.source, key, f"the planned reference of {name!r} moves "
                        f"{self.dash_step[robot]:.3g} m in one step of dt = {_fmt_s(dt)} s at "
                        f"t = {self.dash_when[robot]:.4g} s ({self.dash[robot]:.3g} m/s), "
                        f"faster than its plan drives anywhere ({self.peak[robot]:.3g} m/s at "
                        f"most): the robot would be asked to jump; accepted: at most "
                        f"{MAX_DASH:g} x that speed; {fix}")


def _turn_bound(speed, d2, h):
    """Where the turn of the direction of ``F'`` between neighbouring samples may pass the bound.

    Over an interval of length ``h`` the velocity stays within ``dv = h (max |F''| at the
    ends + |F''(t_k+1) - F''(t_k)|)`` of its value at either end (exact when ``F'''`` is
    constant over the interval, i.e. a velocity quadratic in time there); while ``dv`` is
    smaller than the speed ``v`` at an end, the direction stays within a cone of half-angle
    ``asin(dv / v)`` around that end's, so no turn within the interval, in one step or
    several, exceeds twice that. Returns ``(dv, v)``, ``v`` the larger end speed (the tighter
    cone): the bound :func:`_cone` is ``2 asin(dv / v)``, ``pi`` where ``dv >= v`` (a rest or
    a flip may lie between the samples), above :data:`MAX_TURN_PER_STEP` where ``dv > v
    sin(MAX_TURN_PER_STEP / 2)``.
    """
    a = np.hypot(d2[..., 0], d2[..., 1])
    dd = np.diff(d2, axis=0)
    dv = h * (np.maximum(a[1:], a[:-1]) + np.hypot(dd[..., 0], dd[..., 1]))
    return dv, np.maximum(speed[1:], speed[:-1])


def _cone(dv, v):
    """The bound of :func:`_turn_bound`, rad."""
    with np.errstate(all="ignore"):
        ratio = dv / v
        return np.where(ratio < 1.0, 2.0 * np.arcsin(np.minimum(ratio, 1.0)), np.pi)


def _refine(fm, judged: _Judged, flagged, dt: float, own: bool) -> None:
    """Sample the intervals ``flagged`` by a coarse grid again, every ``dt``, and judge them.

    Worst bound first, within :data:`PLAN_SAMPLES` robot-samples; intervals beyond that keep
    the verdict of their end samples (as the coarse grid judges every other interval).
    ``flagged``: :meth:`_Judged.judge`'s deferred intervals, ``(t0, t1, bound, robots
    flagged, robots of the block, coarse verdicts)``.
    """
    t0 = np.concatenate([f[0] for f in flagged])
    t1 = np.concatenate([f[1] for f in flagged])
    worst = np.concatenate([f[2] for f in flagged])
    t0, first = np.unique(t0, return_index=True)  # an interval shared by blocks: once
    t1, worst = t1[first], worst[first]
    who = np.unique(np.concatenate([f[3] for f in flagged]))
    basis = fm.n_robots > 64 and np.max(fm.depth) <= 1  # slots evaluated one by one
    robots = 1 if own else len(who) if basis else fm.n_robots  # the robots evaluated
    per = np.maximum(np.ceil((t1 - t0) / dt - 1e-9).astype(int), 1) + 1
    order = np.argsort(-worst, kind="stable")
    take = np.sort(order[np.cumsum(per[order]) * robots <= PLAN_SAMPLES])
    for f in flagged:  # beyond the budget: the coarse verdict
        left = ~np.isin(f[0], t0[take])
        if left.any():
            rows = f[5][left]
            judged._keep(f[4], rows, np.zeros_like(rows), f[0][left])
    if not take.size:
        return
    pieces = [np.linspace(t0[i], t1[i], per[i]) for i in take]
    t = np.concatenate(pieces)
    piece = np.repeat(np.arange(len(pieces)), [len(p) for p in pieces])
    if own:
        flag = fm.trajectory.flag(t, 2)[:, None]  # the leader alone: (m, 1, 2, 3)
        blocks = [(t, slice(0, 1), flag[..., 0], flag[..., 1], flag[..., 2], None)]
    else:
        blocks = _planned_derivatives(fm, t, robots=who if basis else None)
    pos = 0  # where a block of time starts in t (neighbouring blocks share a sample)
    for tb, cols, F, d1, d2, _ in blocks:
        m = len(tb)
        lo = 0 if m == len(t) else pos
        pos += m - 1
        seg = piece[lo:lo + m]
        judged.judge(tb, cols, F, d1, d2, None, coarse=False, pairs=seg[1:] == seg[:-1])


def _planned_derivatives(fm, t, size: int = 200_000, robots=None):
    """``(t_block, robots, F, F', F'', None)`` over ``t`` in blocks of about ``size`` robot-samples.

    Blocks of time (neighbouring blocks share a sample) with every robot; for many slots on
    the leader (depth 1), blocks of robots over all of ``t`` from the leader's basis
    (:meth:`flatlab.formation.Formation._slot_basis`: each slot's flag is affine in it),
    there of the indices ``robots`` only if given.
    """
    if fm.n_robots > 64 and np.max(fm.depth) <= 1:
        P, CS = fm._slot_basis(t, 2)  # (n, 2, 3) each
        which = np.arange(fm.n_robots) if robots is None else np.asarray(robots, dtype=int)
        dist = np.nan_to_num(fm.distances)[which]
        bear = np.nan_to_num(fm.bearings)[which]
        a, b = dist * np.cos(bear), dist * np.sin(bear)
        step = max(1, size // len(t))
        for lo in range(0, len(which), step):
            ra, rb = a[None, lo:lo + step], b[None, lo:lo + step]
            d = []
            for m in (0, 1, 2):
                x = P[:, 0, m, None] - ra * CS[:, 0, m, None] + rb * CS[:, 1, m, None]
                y = P[:, 1, m, None] - rb * CS[:, 0, m, None] - ra * CS[:, 1, m, None]
                d.append(np.stack([x, y], -1))
            cols = slice(lo, lo + step) if robots is None else which[lo:lo + step]
            yield t, cols, d[0], d[1], d[2], None
        return
    block = max(2, size // fm.n_robots)
    for lo in range(0, len(t) - 1, block - 1):
        tb = t[lo:lo + block]
        jets = fm.planned_jets(tb, 2)  # (m, robots, 2, 3)
        yield tb, slice(None), jets[..., 0], jets[..., 1], jets[..., 2], None


def _follower_frame(sc, fm, t):
    """The planned references with ``bearing_frame = "follower"``, as :func:`_planned_derivatives`.

    A follower's slot hangs on its own heading ``theta``: ``p = p_j - l e(phi + theta)``
    (eq. 10 read literally). On its reference the robot drives along ``theta``, so
    ``p' . e_perp(theta) = 0``, which with ``p' = p_j' + l theta' (sin a, -cos a)``
    (``a = phi + theta``) gives the heading's own law, a trailer of its parent::

        theta' = (p_j' . e_perp(theta)) / (l cos(phi)) = |p_j'| sin(alpha - theta) / L

    (``alpha`` the direction of ``p_j'``, ``L = l cos(phi)``; the zero dynamics of
    :func:`flatlab.tracking.follower_frame_inputs`): with ``cos(phi) > 0`` the heading
    settles behind the parent's motion, with ``cos(phi) < 0`` it swings round. It is
    integrated from each robot's start heading (its ``initial``, else the one the run starts
    it with) step by step: over a step the parent's direction moves on, then
    ``tan((alpha - theta) / 2)`` decays by ``exp(-ds / L)`` (the exact solution for a fixed
    direction, ``ds`` the parent's distance driven; stable for any step;
    :func:`_trailer_offsets`). Yields the leader's plan, then each level's slots with their
    headings ``(theta, theta', |p_j'| / |L|)``: on a grid coarser than ``dt`` each step's
    turn is bounded by the last, the trailer's largest rate.
    """
    from .sim.continuous import formation_initial_state

    tr = fm.trajectory
    lead = tr.flag(t, 2)  # (n, 2, 3)
    yield t, slice(0, 1), lead[:, None, :, 0], lead[:, None, :, 1], lead[:, None, :, 2], None
    given = {f.name: f.initial for f in sc.followers if f.initial is not None}
    theta0 = formation_initial_state(fm)[:, 2]
    theta0 = np.array([given[nm][2] if nm in given else theta0[i]
                       for i, nm in enumerate(fm.names)])
    jets = {0: lead}
    par = fm.parent
    for level in fm.levels[1:]:
        src = np.stack([jets[int(q)] for q in par[level]], axis=1)  # (n, k, 2, 3)
        l_ref = fm.distances[level]
        L = l_ref * np.cos(fm.bearings[level])
        v1 = src[..., 1]  # (n, k, 2)
        V = np.hypot(v1[..., 0], v1[..., 1])
        alpha = np.arctan2(v1[..., 1], v1[..., 0])
        ds = 0.5 * (V[1:] + V[:-1]) * np.diff(t)[:, None]
        with np.errstate(all="ignore"):  # beyond e^-700 a step ends on the attractor anyway
            decay = np.exp(np.clip(-ds / L, -700.0, 700.0))
        theta = alpha - _trailer_offsets(alpha[0] - theta0[level], np.diff(alpha, axis=0),
                                         decay)
        e = np.stack([np.cos(theta), np.sin(theta)], -1)
        nrm = np.stack([-e[..., 1], e[..., 0]], -1)
        with np.errstate(all="ignore"):
            w = np.sum(v1 * nrm, axis=-1) / L
            wd = (np.sum(src[..., 2] * nrm, axis=-1) - np.sum(v1 * e, axis=-1) * w) / L
            limit = V / np.abs(L)
        a = fm.bearings[level] + theta
        ca, sa = np.cos(a), np.sin(a)
        side = np.stack([sa, -ca], -1)
        off = np.stack([ca, sa], -1)
        ll = l_ref[:, None]
        p = src[..., 0] - ll * off
        p1 = v1 + (ll * w[..., None]) * side
        p2 = src[..., 2] + (ll * wd[..., None]) * side + (ll * (w * w)[..., None]) * off
        out = np.stack([p, p1, p2], -1)  # (n, k, 2, 3)
        for i, r in enumerate(level):
            jets[int(r)] = out[:, i]
        yield t, level, p, p1, p2, (theta, w, limit)


def _trailer_offsets(delta0, turn, decay):
    """``delta = alpha - theta`` of :func:`_follower_frame`'s trailers at every sample.

    Step ``k`` turns ``delta`` by the parent's turn ``turn[k]``, then scales
    ``tan(delta / 2)`` by ``decay[k]``: both are linear maps of ``(sin, cos)(delta / 2)``
    (a rotation by ``turn / 2``, then ``diag(decay, 1)``), so ``delta`` after ``k`` steps is
    the product of ``k`` 2 x 2 matrices applied to the start: all products at once by a
    prefix scan (``log2(n)`` vectorised passes, each product rescaled, since only the
    direction of the vector counts).

    Parameters
    ----------
    delta0 : ndarray, shape (k,)
    turn, decay : ndarray, shape (n - 1, k)

    Returns
    -------
    ndarray, shape (n, k)
    """
    h = 0.5 * np.nan_to_num(turn)
    c, s = np.cos(h), np.sin(h)
    e = np.nan_to_num(decay, nan=1.0)
    big = np.maximum(e, 1.0)  # each map scaled to entries within 1 (only its direction counts)
    m = [e / big * c, e / big * s, -s / big, c / big]  # [[a, b], [c, d]] of each step's map
    shift = 1
    while shift < len(h):
        a, b, cc, d = (x[shift:] for x in m)
        a0, b0, c0, d0 = (x[:-shift] for x in m)  # the maps before: applied first
        prod = [a * a0 + b * c0, a * b0 + b * d0, cc * a0 + d * c0, cc * b0 + d * d0]
        with np.errstate(all="ignore"):
            size = np.maximum.reduce([np.abs(x) for x in prod])
            size = np.where(size > 0, size, 1.0)
        for x, y in zip(m, prod, strict=True):
            x[shift:] = y / size
        shift *= 2
    x0, y0 = np.sin(0.5 * delta0), np.cos(0.5 * delta0)
    a, b, cc, d = m
    out = np.empty((len(h) + 1, len(delta0)))
    out[0] = delta0
    out[1:] = 2.0 * np.arctan2(a * x0 + b * y0, cc * x0 + d * y0)
    return out


def _fmt_s(x: float) -> str:
    return f"{x:g}"


def _formation(sc):
    """The scenario's formation, as :func:`flatlab.run.scenario_formation` builds it."""
    from .formation import Follower, Formation
    from .tracking import FlatGains

    def gains(g):
        return FlatGains.from_pairs(g.x, g.y)

    return Formation(
        sc.leader.trajectory(sc.duration), gains(sc.leader.gains),
        [Follower(f.name, f.distance, f.bearing, gains(f.gains), leader=f.leader)
         for f in sc.followers],
        bearing_frame=sc.formation.bearing_frame, reference=sc.formation.reference,
        leader_name=sc.leader.name, v_floor=sc.controller.v_floor,
        rest_feedforward=sc.controller.feedforward,
        follower_frame_law="complete" if sc.plant.model == "kinematic" else "frozen")


# --------------------------------------------------------------------------- the linearised law


def _speed_block_radius(k1: float, kv: float, h: float, delay_steps: int = 0) -> float:
    """Spectral radius of the linearised law's ``e_1`` and speed loop, sampled and held.

    With ``z = v_cmd - v``: ``e_1' = -k_1 e_1 + z`` and, the acceleration ``u_bar =
    v_cmd' + k_v z`` evaluated at the samples and held (``delay_steps`` late),
    ``z' = k_1 e_1'(t) - k_1 e_1'(t_k) - k_v z(t_k)``. Within a step ``x = (e_1, z)``
    obeys ``x' = M x + c`` with ``M = [[-k_1, 1], [-k_1^2, k_1]]`` nilpotent (``M^2 = 0``),
    so the step is exact: ``x+ = (I + M h) x + (h I + M h^2 / 2) (0, k_1^2 e_1 - (k_1 +
    k_v) z)`` at the (delayed) sample. Stable for ``k_1 h, k_v h`` each below 2 only
    while they are not both large: the two modes couple.
    """
    d = int(delay_steps)
    n = 2 * (d + 1)
    A = np.zeros((n, n))
    M = np.array([[-k1, 1.0], [-k1 * k1, k1]])
    A[:2, :2] = np.eye(2) + M * h
    Q = h * np.eye(2) + M * (h * h / 2)
    B = np.array([[0.0, 0.0], [k1 * k1, -(k1 + kv)]])
    A[:2, n - 2:] += Q @ B
    for i in range(1, d + 1):  # the delay line of past samples
        A[2 * i:2 * i + 2, 2 * i - 2:2 * i] = np.eye(2)
    with np.errstate(all="ignore"):
        if not np.all(np.isfinite(A)):
            return math.inf
        r = float(np.max(np.abs(np.linalg.eigvals(A))))
    return r if math.isfinite(r) else math.inf


@functools.lru_cache(maxsize=65536)
def linearized_radius(zeta: float, a: float, kv: float, dt: float, plant: str = "kinematic",
                      delay_steps: int = 0) -> float:
    """Stability measure of the linearised law's frozen error loop at step ``dt`` (< 1: stable).

    :class:`flatlab.laws.LinearizedLaw` places the poles of the frozen error dynamics
    (constant ``v_r``, ``omega_r``) at ``-2 zeta a`` and the roots of ``s^2 + 2 zeta a s +
    a^2``, ``a = sqrt(omega_r^2 + g v_r^2)``; its speed loop adds ``-k_v``. On the kinematic
    plant the law runs in every RK4 stage, so each mode is multiplied by RK4's factor
    (:func:`rk4_factor`; exact for the frozen linear system). On the dynamic plant the law
    is sampled and held: the pair is the held double integrator of the flatness gains
    ``(a^2, 2 zeta a)`` (``e_2'' = v_r e_3'``, exact for ``omega_r = 0``), and ``e_1`` with
    the speed loop the block of :func:`_speed_block_radius`.

    Parameters
    ----------
    zeta, a, kv : float
        Damping (1), scheduled frequency (rad/s) and speed-loop gain (1/s).
    dt : float
        Step, s.
    plant : {"kinematic", "dynamic"}
    delay_steps : int
        Whole steps of input delay (dynamic plant), >= 0.

    Returns
    -------
    float
    """
    k = 2.0 * zeta * a
    if plant == "kinematic":
        first = max(abs(rk4_factor(-k * dt)), abs(rk4_factor(-kv * dt)))
        pair = error_loop_radius(a * a, k, dt, "kinematic") if a > 0 else 1.0
    else:
        first = _speed_block_radius(k, kv, dt, min(delay_steps, EXACT_DELAY_STEPS))
        pair = error_loop_radius(a * a, k, dt, plant, delay_steps) if a > 0 else 1.0
    r = max(first, pair)
    return r if math.isfinite(r) else math.inf


def _stable_zetas(a: float, kv: float, dt: float, plant: str, nd: int):
    """``(lo, hi)``: the interval of damping the frozen loop is stable in at ``dt``, or None."""
    def ok(z):
        return linearized_radius(z, a, kv, dt, plant, nd) <= 1.0

    grid = np.geomspace(1e-4, 1e4, 161)
    good = [bool(ok(float(z))) for z in grid]
    if not any(good):
        return None
    i = good.index(True)
    j = len(good) - 1 - good[::-1].index(True)

    def edge(inside, outside):
        for _ in range(60):
            mid = math.sqrt(inside * outside)
            inside, outside = (mid, outside) if ok(mid) else (inside, mid)
        return inside

    lo = edge(float(grid[i]), float(grid[i - 1])) if i > 0 else 0.0
    hi = edge(float(grid[j]), float(grid[j + 1])) if j < len(grid) - 1 else math.inf
    return lo, hi


def check_linearized(sc, fm=None) -> None:
    """Refuse ``[controller] law = "linearized"`` whose error loop the step ``dt`` cannot follow.

    The law's gains are scheduled along each robot's reference, ``a = sqrt(omega_r^2 + g
    v_r^2)``: the largest ``a`` of every robot's planned reference (where it moves faster
    than ``controller.v_floor``: slower, the law is guarded) sets the fastest modes, and
    :func:`linearized_radius` judges them with the law's ``zeta``, ``g`` and ``kv``, given
    or default (``zeta`` of the robot's slower flat output, ``g = omega_n^2 / speed^2``,
    ``kv = 4 omega_n``).

    Parameters
    ----------
    sc : flatlab.scenario.Scenario
    fm : flatlab.formation.Formation, optional

    Raises
    ------
    flatlab.scenario.ScenarioError
        Naming ``controller.linearized.zeta`` (or ``g``) when the scenario sets it, else the
        robot's gains that set the default; ``controller.linearized.kv`` (written or default)
        when the speed loop alone is too fast; with the damping accepted at this
        ``dt`` and the largest stable ``dt``.
    """
    if sc.controller.law != "linearized":
        return
    from .errors import ScenarioError
    from .laws import DEFAULT_SPEED, SPEED_LOOP_RATIO, matched_frequency

    if fm is None:
        fm = _formation(sc)
    opts = dict(sc.controller.law_options)
    dt = scenario_dt(sc)
    plant = "kinematic" if sc.plant.model == "kinematic" else "dynamic"
    nd = round(sc.plant.delay / dt) if sc.plant.delay else 0
    wn, zeta0 = matched_frequency(fm.rho0, fm.rho1)
    speed = opts.get("speed", DEFAULT_SPEED)
    zeta = np.broadcast_to(opts.get("zeta", zeta0), wn.shape)
    g = np.broadcast_to(opts.get("g", wn**2 / speed**2), wn.shape)
    kv = np.broadcast_to(opts.get("kv", SPEED_LOOP_RATIO * wn), wn.shape)
    tr = fm.trajectory
    T = float(tr.tf - tr.t0)
    n = int(min(max(math.ceil(T / dt - 1e-9), 1), max(PLAN_SAMPLES // fm.n_robots, 200)))
    t = tr.t0 + (T / n) * np.arange(n + 1)
    a_max = np.zeros(fm.n_robots)
    for _, cols, _, d1, d2, _ in _planned_derivatives(fm, t):
        with np.errstate(all="ignore"):
            v2 = d1[..., 0] ** 2 + d1[..., 1] ** 2
            cross = d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]
            w = np.abs(cross) / np.maximum(v2, fm.v_floor**2)
            a = np.sqrt(w * w + g[cols] * v2)
            a = np.where(v2 > fm.v_floor**2, a, 0.0)
        a_max[cols] = np.fmax(a_max[cols], np.nanmax(a, axis=0))
    radii = [linearized_radius(float(zeta[r]), float(a_max[r]), float(kv[r]), dt, plant, nd)
             for r in range(fm.n_robots)]
    failing = [r for r in range(fm.n_robots) if radii[r] > 1.0 + 1e-12]  # 1: rounding, at rest
    if not failing:
        return
    spans = {r: _stable_zetas(float(a_max[r]), float(kv[r]), dt, plant, nd) for r in failing}
    # one zeta serves every robot: the damping accepted is the intersection of theirs, and the
    # robot named the one whose range ends lowest
    r = min(failing, key=lambda q: (spans[q] is not None, spans[q][1] if spans[q] else 0.0))
    z, a, k, radius = float(zeta[r]), float(a_max[r]), float(kv[r]), radii[r]
    known = [spans[q] for q in failing if spans[q] is not None]
    span = None if len(known) < len(failing) else (max(q[0] for q in known),
                                                    min(q[1] for q in known))
    if span is not None and not span[0] < span[1]:
        span = None
    name = fm.names[r]
    index = {f.name: i for i, f in enumerate(sc.followers)}
    gains = "leader.gains" if r == 0 else _follower_gains_key(sc, index[name])
    if plant == "kinematic":
        kv_bad, kv_limit = abs(rk4_factor(-k * dt)) > 1.0, 2.785 / dt
    else:
        kv_bad, kv_limit = first_order_radius(k * dt, nd) > 1.0, max_stable_gain(nd) / dt
    if kv_bad:  # the speed loop alone: no damping helps; set kv (written or default)
        key = "controller.linearized.kv"
    else:
        written = [q for q in ("zeta", "g", "speed") if q in opts]  # what sets zeta and a
        key = f"controller.linearized.{written[0]}" if written else gains

    def stable_dt():
        worst = [(float(zeta[q]), float(a_max[q]), float(kv[q])) for q in failing]
        lo, hi = 0.0, 4.0 / max(max(2.0 * z_ * a_, a_, k_) for z_, a_, k_ in worst)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            n_mid = round(sc.plant.delay / mid) if sc.plant.delay else 0
            ok = all(linearized_radius(z_, a_, k_, mid, plant, n_mid) <= 1.0
                     for z_, a_, k_ in worst)
            lo, hi = (mid, hi) if ok else (lo, mid)
        return lo

    given = "" if "zeta" in opts else " (default: that of the robot's slower flat output)"
    how = ("RK4 with the law in every stage" if plant == "kinematic" else
           "the law sampled every dt and held" + (f", {nd} steps late" if nd else ""))
    if kv_bad:
        accepted = (f"kv < {kv_limit:.3g} 1/s at this dt (by default 4 omega_n, from the "
                    f"robot's gains), or dt < {stable_dt():.3g} s")
    elif span is None:
        accepted = f"no zeta at this dt; dt < {stable_dt():.3g} s"
    else:
        lo_txt = f"{span[0]:.3g} < " if span[0] > 0 else "0 < "
        hi_txt = f" < {span[1]:.3g}" if math.isfinite(span[1]) else ""
        accepted = f"{lo_txt}zeta{hi_txt} at this dt, or dt < {stable_dt():.3g} s"
    dt_src = "dt" if sc.dt is not None else "dt (default)"
    raise ScenarioError(
        sc.source, key,
        f"law 'linearized' with zeta = {z:.4g}{given}, g = {float(g[r]):.4g} 1/m^2 and kv = "
        f"{k:.4g} 1/s: the frozen error loop of {name!r} (poles -2 zeta a, s^2 + 2 zeta a s "
        f"+ a^2 and -kv, with a up to {a:.4g} rad/s along its plan) with {dt_src} = "
        f"{_fmt_s(dt)} s grows by {_growth_factor(radius)} per step ({how}); accepted: "
        f"{accepted}")


def _growth_factor(r: float) -> str:
    return f"{r:.4g}" if math.isfinite(r) else "an unbounded factor"


def _follower_gains_key(sc, i: int) -> str:
    """``followers[i].gains``, or ``formation.shape.gains`` for a follower the shape made."""
    return ("formation.shape.gains" if sc.followers[i].__dict__.get("_shape")
            else f"followers[{i}].gains")
