"""The fused closed-loop kernel: RK4 of kinematic robots under the flat law, all agents at once.

The common case of :func:`flatlab.simulate.simulate_formation` and
:func:`~flatlab.simulate.simulate_tracking` -- kinematic plant, references known in
advance, no wheel saturation -- runs through one specialised RK4 loop instead of
``rk4(closed_loop_rhs(...))``. The reference enters only through
``K = F_d'' + rho1 F_d' + rho0 F_d``, the part of eq. (27) that does not depend on the
state; the law is eqs. (27)-(28) with the ``1/v`` guard, the reference's turn rate as
feed-forward below ``v_floor`` (:func:`flatlab.tracking.reference_turn_rate`, from the
references' own ``F_d'`` and ``F_d''``), the start-up direction guard
(:func:`flatlab.tracking.direction_guard`) and the ``omega_max`` clip, exactly as in
:func:`flatlab.tracking.tracking_inputs`.

Two implementations give the same numbers to rounding:

- **numba** (``pip install 'flatlab[fast]'``): one compiled loop per agent with its state
  in registers, agents spread over the cores by numba's own threads (``prange``);
  compiled once and cached on disk (``cache=True``).
- **numpy** (always available, the fallback): the state held transposed, ``(4, agents)``,
  every operation an in-place ufunc into preallocated rows, agents in cache-sized chunks;
  cos and sin of the heading from one ``tan`` of the half angle (numpy's ``tan`` is
  vectorised, its ``cos`` and ``sin`` are not).

:func:`kernel_backend` says which one runs: numba when it can be imported, else numpy
(``FLATLAB_KERNEL=numpy`` or ``numba`` forces one; asking for numba without it installed
is an error saying how to install it).
"""

from __future__ import annotations

import dataclasses
import math
import os

import numpy as np

from ..tracking import DELTA_TOL, FEEDFORWARD_FLOOR, ControllerConfig, direction_guard

__all__ = [
    "BACKENDS",
    "default_law",
    "fusable",
    "kernel_backend",
    "numba_available",
    "recorded_indices",
    "thin_result",
]

#: The kernel implementations, see :func:`kernel_backend`.
BACKENDS = ("numba", "numpy")

#: Agents (robots x trials) per chunk of the numpy kernel: enough to amortise numpy's
#: per-call overhead, few enough for the chunk's ~50 rows of work arrays to stay in a
#: 2 MB L2 cache.
CHUNK = 8192
#: Agent-steps from which the numba kernel runs on all cores (threads cost ~10-50 us).
_PARALLEL_FROM = 200_000

_NUMBA = None  # whether numba is installed; None before the first look


#: Agent-steps from which the compiled kernel is chosen by default: below, importing numba
#: and loading its cached kernel (0.3-1 s) costs more than it saves, and the numpy kernel
#: runs (the numbers are the same to rounding).
NUMBA_FROM = 2_000_000


def numba_available() -> bool:
    """Whether the compiled kernel can run (numba installed; not imported here).

    Returns
    -------
    bool
    """
    global _NUMBA
    if _NUMBA is None:
        import importlib.util

        _NUMBA = importlib.util.find_spec("numba") is not None
    return _NUMBA is not False


def kernel_backend(requested: str | None = None, work: float | None = None) -> str:
    """The implementation the fused kernel uses: ``"numba"`` or ``"numpy"``.

    Parameters
    ----------
    requested : {"numba", "numpy"}, optional
        Default: the environment variable ``FLATLAB_KERNEL`` if set, else numba when it
        is installed and the run has at least :data:`NUMBA_FROM` agent-steps (``work``;
        ``None``: large), numpy otherwise.
    work : float, optional
        Agents (robots x trials) times steps of the run.

    Returns
    -------
    str

    Raises
    ------
    ValueError
        If ``requested`` (or ``FLATLAB_KERNEL``) is not a backend, or is ``"numba"``
        without numba installed.
    """
    source = "backend"
    if requested is None:
        requested = os.environ.get("FLATLAB_KERNEL", "").strip().lower() or None
        source = "FLATLAB_KERNEL"
    if requested is None:
        large = work is None or work >= NUMBA_FROM
        return "numba" if large and numba_available() else "numpy"
    if requested not in BACKENDS:
        raise ValueError(f"{source}: must be one of 'numba', 'numpy', got {requested!r}")
    if requested == "numba" and not numba_available():
        raise ValueError(
            f"{source}: 'numba' needs the numba package, which is not installed; "
            "pip install 'flatlab[fast]' (or use 'numpy')"
        )
    return requested


def default_law(law, follower_law, rho0, rho1, config: ControllerConfig) -> bool:
    """Whether ``law`` / ``follower_law`` are the fused kernel's law: the flatness law.

    ``None`` (the simulators' default) or a law whose class declares ``fusable = True``
    (:class:`flatlab.sim.parts.FlatnessLaw`) with exactly the gains ``rho0, rho1`` and the
    settings ``config`` of the loop; and no follower law (slot tracking).

    Parameters
    ----------
    law : flatlab.sim.parts.TrackingLaw or None
    follower_law : callable or None
    rho0, rho1 : ndarray
        The loop's gains, ``(robots, 2)`` or ``(2,)``.
    config : ControllerConfig
        The loop's settings.

    Returns
    -------
    bool
    """
    if follower_law is not None:
        return False
    if law is None:
        return True
    if not getattr(law, "fusable", False):
        return False
    r0, r1 = law.gains(None)
    same = np.array_equal(np.broadcast_to(r0, np.shape(rho0)), rho0) and np.array_equal(
        np.broadcast_to(r1, np.shape(rho1)), rho1)
    return same and getattr(law, "config", config) == config


def fusable(*, plant: str, reference: str = "planned", bearing_frame: str = "leader",
            saturate_wheels: bool = False, default: bool = True) -> bool:
    """The one test of whether the fused kernel (numpy or numba) can run a loop.

    The simulators, the streamed runner and the memory estimate
    (:func:`flatlab.limits.streams`) all ask this function.

    Parameters
    ----------
    plant : str
        ``"kinematic"`` (the only plant the kernel integrates) or another.
    reference : {"planned", "measured"}
    bearing_frame : {"leader", "follower"}
    saturate_wheels : bool
        Wheel-speed saturation (not in the kernel).
    default : bool
        The law is the kernel's own (:func:`default_law`).

    Returns
    -------
    bool
    """
    return (default and plant == "kinematic" and reference == "planned"
            and bearing_frame == "leader" and not saturate_wheels)  # fmt: skip


def _turn_floor2(config: ControllerConfig) -> float:
    """Square of the speed at which the feed-forward turn rate is regularised; 0: off."""
    return (FEEDFORWARD_FLOOR * config.v_floor) ** 2 if config.rest_feedforward else 0.0


def _gain_weights(r0: np.ndarray, r1: np.ndarray) -> np.ndarray:
    """``(agents, 2, 3)`` weights of ``(F_d, F_d', F_d'')`` in ``K``: ``(rho0, rho1, 1)``."""
    return np.stack([r0, r1, np.ones_like(r0)], axis=-1)


class TableReferences:
    """``K`` tabulated per robot on the half-step grid, shape ``(2 n - 1, 2, robots)``."""

    def __init__(
        self,
        refs: np.ndarray,
        r0: np.ndarray,
        r1: np.ndarray,
        robot: np.ndarray,
        keep_positions: bool = False,
    ):
        # refs (m, robots, 2, 3); r0, r1 (robots, 2); robot: robot index of every agent
        self.K = np.ascontiguousarray(np.einsum("mrok,rok->mor", refs, _gain_weights(r0, r1)))
        self.robot = robot
        self.positions = refs[..., 0] if keep_positions else None  # (m, robots, 2)
        # F_d' x F_d'' and |F_d'|^2, for the feed-forward turn rate (tracking.reference_turn_rate)
        d1, d2 = refs[..., 1], refs[..., 2]
        self.turn = np.ascontiguousarray(np.stack([
            d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0],
            d1[..., 0] * d1[..., 0] + d1[..., 1] * d1[..., 1]], -1))  # (m, robots, 2)

    def chunk(self, lo: int, hi: int):
        idx = self.robot[lo:hi]
        K = self.K

        def fill(j0: int, j1: int, out: np.ndarray) -> None:
            np.take(K[j0:j1], idx, axis=2, out=out)

        return fill

    def turn_rates(self, lo: int, hi: int, floor2: float):
        """``rate(j)``: the feed-forward turn rate of agents ``lo:hi`` at half-step ``j``."""
        idx = self.robot[lo:hi]
        turn = self.turn

        def rate(j: int) -> np.ndarray:
            cs = turn[j, idx]
            return cs[:, 0] / np.maximum(cs[:, 1], floor2)

        return rate

    def compiled(self):
        """``(mode, Q, W, table)`` for the numba kernel: the table robot-major, (robots, m, 2)."""
        table = np.ascontiguousarray(self.K.transpose(2, 0, 1))
        return 0, np.zeros((1, 1)), np.zeros((1, 1, 2)), table

    def compiled_turns(self):
        """``(AB, turn)`` for the numba kernel's feed-forward: ``turn`` (robots, m, 2)."""
        return np.zeros((1, 2)), np.ascontiguousarray(self.turn.transpose(1, 0, 2))

    def compiled_positions(self):
        """``(Wp, ptable)``: the planned positions, robot-major (robots, m, 2)."""
        if self.positions is None:
            raise ValueError("these references were built without their positions")
        return np.zeros((1, 1, 2)), np.ascontiguousarray(self.positions.transpose(1, 0, 2))


class SlotReferences:
    """``K`` of depth-1 leader-frame slots from the leader's basis (see Formation._slot_basis).

    ``K(j)`` of every agent is ``Q[j] @ W``: ``Q`` (half-steps, 12) holds the leader's
    ``P_x, P_y`` and the ``cos, sin`` jets of its heading (orders 0-2), ``W`` (12, 2, robots)
    each robot's slot ``a = l cos(phi)``, ``b = l sin(phi)`` and gains.
    """

    def __init__(self, P, CS, distance, bearing, r0, r1, robot):
        self.Q = np.ascontiguousarray(np.concatenate([P[:, 0], P[:, 1], CS[:, 0], CS[:, 1]], -1))
        a, b = distance * np.cos(bearing), distance * np.sin(bearing)
        g = _gain_weights(r0, r1)  # (robots, 2, 3)
        gx, gy = g[:, 0], g[:, 1]
        z = np.zeros_like(gx)
        wx = np.concatenate([gx, z, -a[:, None] * gx, b[:, None] * gx], -1)
        wy = np.concatenate([z, gy, -b[:, None] * gy, -a[:, None] * gy], -1)
        self.W = np.stack([wx, wy], axis=1).transpose(2, 1, 0)  # (12, 2, robots)
        self.robot = robot
        self.AB = np.ascontiguousarray(np.stack([a, b], -1))  # (robots, 2)
        # the positions F_d: the same basis with the weights of order 0 only
        one, zero = np.ones_like(a), np.zeros_like(a)
        px = np.stack([one, zero, zero, zero, zero, zero, -a, zero, zero, b, zero, zero], -1)
        py = np.stack([zero, zero, zero, one, zero, zero, -b, zero, zero, -a, zero, zero], -1)
        self.Wp = np.ascontiguousarray(np.stack([px, py], -1))  # (robots, 12, 2)

    def chunk(self, lo: int, hi: int):
        W = np.ascontiguousarray(self.W[:, :, self.robot[lo:hi]]).reshape(12, -1)
        Q = self.Q

        def fill(j0: int, j1: int, out: np.ndarray) -> None:
            np.dot(Q[j0:j1], W, out=out.reshape(j1 - j0, -1))

        return fill

    def turn_rates(self, lo: int, hi: int, floor2: float):
        """``rate(j)``: the feed-forward turn rate of agents ``lo:hi`` at half-step ``j``.

        The slot's ``F_d'`` and ``F_d''`` from the basis (orders 1 and 2 of ``Q``).
        """
        ab = self.AB[self.robot[lo:hi]]
        a, b = ab[:, 0], ab[:, 1]
        Q = self.Q

        def rate(j: int) -> np.ndarray:
            q = Q[j]
            d1x = (q[1] - a * q[7]) + b * q[10]
            d1y = (q[4] - b * q[7]) - a * q[10]
            d2x = (q[2] - a * q[8]) + b * q[11]
            d2y = (q[5] - b * q[8]) - a * q[11]
            return (d1x * d2y - d1y * d2x) / np.maximum(d1x * d1x + d1y * d1y, floor2)

        return rate

    def compiled(self):
        """``(mode, Q, W, table)`` for the numba kernel: ``W`` robot-major, (robots, 12, 2)."""
        W = np.ascontiguousarray(self.W.transpose(2, 0, 1))
        return 1, self.Q, W, np.zeros((1, 1, 2))

    def compiled_positions(self):
        """``(Wp, ptable)``: weights of the planned positions in ``Q``, (robots, 12, 2)."""
        return self.Wp, np.zeros((1, 1, 2))

    def compiled_turns(self):
        """``(AB, turn)`` for the numba kernel's feed-forward: each robot's ``a``, ``b``."""
        return self.AB, np.zeros((1, 1, 2))


def fused_references(formation, th: np.ndarray, robot: np.ndarray, keep_positions: bool = False):
    """The fused kernel's references of a planned, leader-frame formation on the grid ``th``.

    ``robot`` the robot of every agent; ``keep_positions`` keeps the planned positions
    (the compiled kernel's formation summaries need them; slots of the leader have them).
    """
    if formation.depth.max() <= 1:  # slots of the leader: affine in its heading's cos, sin
        P, CS = formation._slot_basis(th, 3)
        return SlotReferences(P[..., :3], CS[..., :3], np.nan_to_num(formation.distances),
                              np.nan_to_num(formation.bearings), formation.rho0, formation.rho1,
                              robot)
    return TableReferences(formation.planned_jets(th, 3)[..., :3], formation.rho0,
                           formation.rho1, robot, keep_positions)


def fused_rk4(
    x0,
    t,
    references,
    r0,
    r1,
    config: ControllerConfig,
    *,
    workers=None,
    chunk: int = CHUNK,
    out: np.ndarray | None = None,
    record_inputs: bool = False,
    direction: np.ndarray | None = None,
    backend: str | None = None,
):
    """RK4 of kinematic robots under the flat law: the fused equivalent of ``rk4(closed_loop_rhs)``.

    Parameters
    ----------
    x0 : ndarray, shape (agents, 4)
    t : ndarray, shape (n,)
    references : TableReferences or SlotReferences
    r0, r1 : ndarray, shape (agents, 2)
        Gains of every agent.
    workers : int, optional
        Threads of the numba kernel (default: all of numba's, one process; small runs
        one thread). The numpy kernel runs in the calling thread.
    chunk : int
        Agents per chunk of the numpy kernel (upper bound).
    out : ndarray, shape (n, agents, 4), optional
        Where to write the states, e.g. a buffer reused across runs (the first write to
        fresh memory costs page faults, on some machines more than the arithmetic).
    record_inputs : bool
        Also return the law's inputs at every sample.
    direction : ndarray, shape (2 n - 1, 1) or (2 n - 1, agents), optional
        The plan's driving sign on the half-step grid, for the law's start-up
        guard (:func:`flatlab.tracking.direction_guard`); None: eqs. (27)-(28).
    backend : {"numba", "numpy"}, optional
        Default :func:`kernel_backend`.

    Returns
    -------
    states : ndarray, shape (n, agents, 4)
    inputs : ndarray, shape (n, agents, 2)
        ``[u_bar, omega]`` (with ``record_inputs``).
    omega_raw : ndarray, shape (n, agents)
        ``omega`` before the ``omega_max`` clip (with ``record_inputs``).

    Raises
    ------
    FloatingPointError
        If a state becomes non-finite (the step is named).
    """
    N = x0.shape[0]
    x0 = np.asarray(x0, dtype=float)
    out = np.empty((len(t), N, 4)) if out is None else out
    inputs = np.empty((len(t), N, 2)) if record_inputs else None
    raw = np.empty((len(t), N)) if record_inputs else None
    guard = direction is not None and config.keep_direction and bool(np.any(direction))
    floor2 = _turn_floor2(config)
    if kernel_backend(backend, N * (len(t) - 1)) == "numba":
        _numba_rk4(
            x0,
            t,
            references,
            r0,
            r1,
            config,
            out,
            inputs,
            raw,
            direction if guard else None,
            workers,
        )
    else:
        size = -(-N // -(-N // chunk)) if N else 1  # equal chunks of at most `chunk`
        for a in range(0, N, size):
            b = min(a + size, N)
            sig = None
            if guard:
                sig = direction if direction.shape[1] == 1 else direction[:, a:b]
            _fused_chunk(
                x0[a:b],
                t,
                references.chunk(a, b),
                references.turn_rates(a, b, floor2) if floor2 else None,
                r0[a:b],
                r1[a:b],
                config,
                out[:, a:b],
                None if inputs is None else inputs[:, a:b],
                None if raw is None else raw[:, a:b],
                sig,
            )
    if not np.all(np.isfinite(out[-1])):
        bad = int(np.argmax(~np.all(np.isfinite(out.reshape(len(t), -1)), axis=1)))
        raise FloatingPointError(f"simulation state became non-finite at step {bad}, t = {t[bad]}")
    return (out, inputs, raw) if record_inputs else out


def recorded_law(X, inputs, raw, config: ControllerConfig):
    """``(inputs, guarded, clipped)`` of a fused run, as :func:`tracking_inputs` flags them."""
    v = X[..., 3]
    return inputs, v * v < config.v_floor**2, inputs[..., 1] != raw


def _fused_chunk(
    x0, t, fill, rates, r0, r1, config: ControllerConfig, out, inputs=None, raw=None,
    direction=None
) -> None:
    """Integrate one chunk of agents; ``out`` (n, agents, 4) receives the states.

    ``rates(j)`` gives the feed-forward turn rates at half-step ``j`` (None: off).
    ``inputs`` (n, agents, 2), optional, receives the law's ``[u_bar, omega]`` at every
    sample (the first RK4 stage evaluates them there) and ``raw`` (n, agents) ``omega``
    before the clip.
    """
    mul, add, sub, div, tan = np.multiply, np.add, np.subtract, np.divide, np.tan
    C = x0.shape[0]
    S = np.array(np.asarray(x0, dtype=float).T, order="C")  # (4, C) x, y, theta, v: a copy
    Sst = np.empty_like(S)  # RK stage state
    acc = np.empty_like(S)  # k1 + 2 k2 + 2 k3 + k4; derivative rows: vx, vy, omega, u_bar
    kb = np.empty_like(S)  # k2, k3, k4
    cs = np.empty((2, C))
    c, s = cs
    t1, t2 = np.empty((2, C))
    dxy, txy = np.empty((2, 2, C))
    dx, dy = dxy
    R0 = np.ascontiguousarray(r0.T)
    R1 = np.ascontiguousarray(r1.T)
    Kb = np.empty((3, 2, C))  # K at half-steps 2k, 2k + 1, 2k + 2
    vf2 = config.v_floor**2
    vf = config.v_floor
    wmax = config.omega_max
    clip = np.isfinite(wmax)

    def law(src, dst):
        xy, th, v = src[:2], src[2], src[3]
        vxy, vx, vy, om, ub = dst[:2], dst[0], dst[1], dst[2], dst[3]

        def rhs(K, j, raw=None, sig=None):
            # cos, sin from tau = tan(theta / 2): c = 2 / (1 + tau^2) - 1, s = tau (1 + c)
            mul(th, 0.5, out=t1)
            tan(t1, out=s)
            mul(s, s, out=t1)
            add(t1, 1.0, out=t1)
            div(2.0, t1, out=t1)
            sub(t1, 1.0, out=c)
            mul(s, t1, out=s)
            mul(v, c, out=vx)  # F' = v (cos, sin): also the plant's (dx/dt, dy/dt)
            mul(v, s, out=vy)
            # delta = K - rho1 F' - rho0 F  (eq. 27)
            mul(R1, vxy, out=txy)
            sub(K, txy, out=dxy)
            mul(R0, xy, out=txy)
            sub(dxy, txy, out=dxy)
            # u_bar = delta . e_theta, omega = (delta . e_perp) v / max(v^2, v_floor^2)
            mul(dx, c, out=ub)
            mul(dy, s, out=t1)
            add(ub, t1, out=ub)
            mul(dy, c, out=t2)
            mul(dx, s, out=t1)
            sub(t2, t1, out=t2)
            mul(v, v, out=t1)
            slow = None
            if rates is not None and t1.min() < vf2:  # below v_floor: feed-forward + regularised
                slow = t1 < vf2
                ff = rates(j)[slow]
                vs = v[slow]
                perp_s = t2[slow]
            mul(t2, v, out=t2)
            np.maximum(t1, vf2, out=t1)
            div(t2, t1, out=om)
            if slow is not None:
                om[slow] = ff + (perp_s - vs * ff) * vs / vf2
            if sig is not None and np.any((sig != 0) & (sig * v < vf)):  # start-up guard
                perp = dy * c - dx * s
                ub_g, om_g = direction_guard(ub, perp, om, v, sig, config)
                if ub_g is not ub:
                    np.copyto(ub, ub_g)
                    np.copyto(om, om_g)
            if raw is not None:
                np.copyto(raw, om)
            if clip:
                np.minimum(om, wmax, out=om)
                np.maximum(om, -wmax, out=om)

        return rhs

    first = law(S, acc)
    stage = law(Sst, kb)
    out[0] = x0
    fill(0, 1, Kb[0:1])
    K0, K1, K2 = Kb
    record = inputs is not None

    def keep(k):  # acc holds [.., .., omega, u_bar] at sample k
        inputs[k, :, 0] = acc[3]
        inputs[k, :, 1] = acc[2]

    def sg(j):
        return None if direction is None else direction[j]

    for k in range(len(t) - 1):
        h = float(t[k + 1] - t[k])
        fill(2 * k + 1, 2 * k + 3, Kb[1:3])
        if record:
            first(K0, 2 * k, raw[k], sg(2 * k))
            keep(k)
        else:
            first(K0, 2 * k, None, sg(2 * k))
        mul(acc, 0.5 * h, out=Sst)
        add(Sst, S, out=Sst)
        stage(K1, 2 * k + 1, None, sg(2 * k + 1))
        add(acc, kb, out=acc)
        add(acc, kb, out=acc)
        mul(kb, 0.5 * h, out=Sst)
        add(Sst, S, out=Sst)
        stage(K1, 2 * k + 1, None, sg(2 * k + 1))
        add(acc, kb, out=acc)
        add(acc, kb, out=acc)
        mul(kb, h, out=Sst)
        add(Sst, S, out=Sst)
        stage(K2, 2 * k + 2, None, sg(2 * k + 2))
        add(acc, kb, out=acc)
        mul(acc, h / 6.0, out=acc)
        add(S, acc, out=S)
        K0[...] = K2
        out[k + 1] = S.T
    if record:
        first(K0, 2 * (len(t) - 1), raw[-1], sg(2 * (len(t) - 1)))
        keep(len(t) - 1)


# --- the compiled kernel ------------------------------------------------------------------
#
# Plain Python below, compiled by numba on first use (:func:`_compiled`). Agents go in
# blocks of _BLOCK, one block per thread at a time, their states in small local arrays
# (structure of arrays) so that each RK4 stage is one loop over the block that LLVM turns
# into SIMD code; the start-up guard, which needs atan2 and acts near rest only, is a second
# scalar pass over the agents it concerns. The arithmetic is the numpy kernel's, in the same
# order, so the two agree to rounding: the law of ``_fused_chunk.law`` and the guard of
# :func:`flatlab.tracking.direction_guard`, written for one agent.
#
# cos and sin of the heading: libm's are scalar calls that stop the loop from being
# vectorised (and numpy's vectorised ones cannot be called from compiled code), so
# _py_sincos evaluates them branch-free: Cody-Waite reduction by pi/2 in three parts and
# fdlibm's minimax polynomials (__kernel_sin, __kernel_cos), within 1 ulp of the true value
# for |theta| < 1e5 rad, checked against numpy in tests/test_kernel.py.

_PIO2_1 = 1.57079632673412561417e00  # first 33 bits of pi/2
_PIO2_2 = 6.07710050630396597660e-11  # next 33 bits
_PIO2_3 = 2.02226624871116645580e-21  # the rest
_S = (
    -1.66666666666666324348e-01,
    8.33333333332248946124e-03,
    -1.98412698298579493134e-04,
    2.75573137070700676789e-06,
    -2.50507602534068634195e-08,
    1.58969099521155010221e-10,
)
_C = (
    4.16666666666666019037e-02,
    -1.38888888888741095749e-03,
    2.48015872894767294178e-05,
    -2.75573143513906633035e-07,
    2.08757232129817482790e-09,
    -1.13596475577881948265e-11,
)


def _py_sincos(a):
    """``(sin a, cos a)`` without branches (see the comment above)."""
    n = math.floor(a * 0.63661977236758134308 + 0.5)  # nearest multiple of pi/2
    r = ((a - n * _PIO2_1) - n * _PIO2_2) - n * _PIO2_3
    z = r * r
    sr = r + r * z * (_S[0] + z * (_S[1] + z * (_S[2] + z * (_S[3] + z * (_S[4] + z * _S[5])))))
    hz = 0.5 * z
    w = 1.0 - hz
    cr = w + (
        ((1.0 - w) - hz)
        + z * z * (_C[0] + z * (_C[1] + z * (_C[2] + z * (_C[3] + z * (_C[4] + z * _C[5])))))
    )
    q = np.int64(n)
    odd = (q & 1) != 0  # quadrants 1, 3: sin a = +-cos r, cos a = -+sin r
    sign = 1.0 - (q & 2)  # quadrants 2, 3: both negated
    sn = cr if odd else sr
    cs = -sr if odd else cr
    return sign * sn, sign * cs


def _py_stage(B, S, D, cc, kx, ky, ff, R, sgrow, guard, vf, wmax, kv, kh, out, raw):
    """One RK4 stage of a block: derivatives of ``S + cc D`` into ``out`` (4, B).

    ``R`` (4, B) holds the gains ``rho0_x, rho0_y, rho1_x, rho1_y``, ``ff`` (B) the
    feed-forward turn rates (zeros when off); ``raw`` (B) receives ``omega`` before the
    clip. Rows of ``out``: ``vx, vy, omega, u_bar``.
    """
    vf2 = vf * vf
    near = 0
    for b in range(B):
        x = S[0, b] + cc * D[0, b]
        y = S[1, b] + cc * D[1, b]
        th = S[2, b] + cc * D[2, b]
        v = S[3, b] + cc * D[3, b]
        s, c = _sincos(th)
        vx = v * c
        vy = v * s
        dx = (kx[b] - R[2, b] * vx) - R[0, b] * x
        dy = (ky[b] - R[3, b] * vy) - R[1, b] * y
        ub = dx * c + dy * s
        perp = dy * c - dx * s
        v2 = v * v
        # numpy.maximum: a NaN stays NaN; below v_floor the feed-forward (tracking._endogenous)
        om = ff[b] + ((perp - v * ff[b]) * v) / vf2 if v2 < vf2 else (perp * v) / v2
        sig = sgrow[b]
        near += (sig != 0.0) & (sig * v < vf)
        out[0, b] = vx
        out[1, b] = vy
        out[2, b] = om
        out[3, b] = ub
        raw[b] = perp  # kept for the guard pass
    if guard and near:  # the start-up guard, as tracking.direction_guard, where it acts
        for b in range(B):
            sig = sgrow[b]
            v = S[3, b] + cc * D[3, b]
            w = sig * v
            if sig != 0.0 and w < vf:
                ub = out[3, b]
                perp = raw[b]
                lim = -kv * w * vf / (vf - w)
                su = sig * ub
                if su < lim and math.hypot(ub, perp) > DELTA_TOL:
                    om = out[2, b]
                    beta = min(max(1.0 - w / vf, 0.0), 1.0)
                    turn = kh * math.atan2(sig * perp, su)
                    out[3, b] = sig * lim
                    out[2, b] = om + beta * (turn - om)
    for b in range(B):
        om = out[2, b]
        raw[b] = om
        om = wmax if om > wmax else om
        out[2, b] = -wmax if om < -wmax else om


def _py_references(mode, Q, Wb, table, robot, idx, lo, B, j, kx, ky):
    """``K`` of the block's agents at half-step ``j`` into ``kx``, ``ky``."""
    if mode == 0:
        for b in range(B):
            kx[b] = table[robot[idx[lo + b]], j, 0]
            ky[b] = table[robot[idx[lo + b]], j, 1]
        return
    for b in range(B):
        kx[b] = 0.0
        ky[b] = 0.0
    for p in range(Q.shape[1]):
        q = Q[j, p]
        for b in range(B):
            kx[b] += q * Wb[p, 0, b]
            ky[b] += q * Wb[p, 1, b]


def _py_turns(mode, Q, ABb, turn, robot, idx, lo, B, j, floor2, ff):
    """The feed-forward turn rates of the block's agents at half-step ``j`` into ``ff``."""
    if floor2 == 0.0:
        return
    if mode == 0:
        for b in range(B):
            r = robot[idx[lo + b]]
            sp = turn[r, j, 1]
            ff[b] = turn[r, j, 0] / (floor2 if sp < floor2 else sp)  # as numpy.maximum
        return
    for b in range(B):
        a = ABb[0, b]
        c = ABb[1, b]
        d1x = (Q[j, 1] - a * Q[j, 7]) + c * Q[j, 10]
        d1y = (Q[j, 4] - c * Q[j, 7]) - a * Q[j, 10]
        d2x = (Q[j, 2] - a * Q[j, 8]) + c * Q[j, 11]
        d2y = (Q[j, 5] - c * Q[j, 8]) - a * Q[j, 11]
        sp = d1x * d1x + d1y * d1y
        ff[b] = (d1x * d2y - d1y * d2x) / (floor2 if sp < floor2 else sp)


def _py_sample(
    k,
    B,
    lo,
    idx,
    robot,
    S,
    D1,
    mode,
    Q,
    Wpb,
    ptable,
    t,
    vf,
    wr,
    wb,
    stream,
    pslot,
    PX,
    PO,
    IS,
    LR,
    CPH,
    SPH,
    ST,
    RX,
    RY,
    n,
):
    """Streaming summaries at sample ``k`` (state ``S``, the law's inputs in ``D1``).

    Block-local accumulators ``ST`` (9, B): 0 final tracking error, 1 its max, 2 its sum
    of squares, 3 guard time, 4 peak wheel speed, 5 final distance error, 6 max
    ``|distance error|``, 7 final bearing error, 8 max ``|bearing error|`` as the
    pseudo-angle of :func:`bearing_from_pseudo`. The main loop has no calls or branches
    (SIMD); the robot each agent follows (its row ``PO`` of ``PX``, ``IS`` 1 for a
    follower) is read from ``PX``.
    """
    if pslot.shape[0] > 1:  # robots followed by others: their pose at every sample
        for b in range(B):
            ps = pslot[idx[lo + b]]
            if ps >= 0:
                PX[k, ps, 0] = S[0, b]
                PX[k, ps, 1] = S[1, b]
                PX[k, ps, 2] = S[2, b]
    if not stream:
        return
    j = 2 * k
    if mode == 0:
        for b in range(B):
            RX[b] = ptable[robot[idx[lo + b]], j, 0]
            RY[b] = ptable[robot[idx[lo + b]], j, 1]
    else:
        for b in range(B):
            RX[b] = 0.0
            RY[b] = 0.0
        for p in range(Q.shape[1]):
            q = Q[j, p]
            for b in range(B):
                RX[b] += q * Wpb[p, 0, b]
                RY[b] += q * Wpb[p, 1, b]
    dtk = t[k + 1] - t[k] if k < n - 1 else 0.0  # forward rectangles, as flatlab.sim.summary
    vf2 = vf * vf
    PXb = np.empty((3, B))  # the followed robots' poses, gathered first
    for b in range(B):
        ps = PO[b]
        PXb[0, b] = PX[k, ps, 0]
        PXb[1, b] = PX[k, ps, 1]
        PXb[2, b] = PX[k, ps, 2]
    T = np.empty((7, B))  # this sample's values, then folded into the accumulators
    for b in range(B):
        x, y, v = S[0, b], S[1, b], S[3, b]
        ex = RX[b] - x
        ey = RY[b] - y
        T[0, b] = math.sqrt(ex * ex + ey * ey)
        T[1, b] = dtk if v * v < vf2 else 0.0
        om = D1[2, b]
        w1 = abs((v + wb * om) / wr)
        w2 = abs((v - wb * om) / wr)
        T[2, b] = w1 if w1 > w2 else w2
        # formation errors against the robot followed (zero for the leader)
        dx = PXb[0, b] - x
        dy = PXb[1, b] - y
        dist = math.sqrt(dx * dx + dy * dy)
        T[3, b] = IS[b] * (dist - LR[b])
        dist = dist if dist > 0.0 else 1.0  # (on top of the robot followed: no bearing)
        sp, cp = _sincos(PXb[2, b])
        ux = cp * CPH[b] - sp * SPH[b]  # the slot's direction: parent heading + phi_ref
        uy = sp * CPH[b] + cp * SPH[b]
        sn = (ux * dy - uy * dx) / dist  # sin, cos of the bearing error
        cs = (ux * dx + uy * dy) / dist
        asn = abs(sn)
        pseudo = asn if asn <= cs else (1.5 - cs if asn > abs(cs) else 3.0 - asn)
        T[4, b] = IS[b] * pseudo
        T[5, b] = sn
        T[6, b] = cs
    for b in range(B):
        e = T[0, b]
        m = ST[1, b]
        ST[1, b] = e if ((e > m) | (e != e)) else m
        ST[2, b] += e * e
        ST[3, b] += T[1, b]
        w = T[2, b]
        m = ST[4, b]
        ST[4, b] = w if ((w > m) | (w != w)) else m
        ad = abs(T[3, b])
        m = ST[6, b]
        ST[6, b] = ad if ((ad > m) | (ad != ad)) else m
        pseudo = T[4, b]
        m = ST[8, b]
        ST[8, b] = pseudo if ((pseudo > m) | (pseudo != pseudo)) else m
        ST[0, b] = e  # the last sample's values remain
        ST[5, b] = T[3, b]
        ST[7, b] = T[5, b]  # the signed bearing error of the last sample: below
        RX[b] = T[6, b]
    if k == n - 1:
        for b in range(B):
            ST[7, b] = IS[b] * math.atan2(ST[7, b], RX[b])


def bearing_from_pseudo(p: np.ndarray) -> np.ndarray:
    """``|bearing error|`` from the monotone pseudo-angle of :func:`_py_sample`.

    ``p = |sin|`` up to 45 degrees, ``1.5 - cos`` up to 135, ``3 - |sin|`` beyond: each
    range inverted where it is well conditioned (asin, acos, asin).
    """
    with np.errstate(invalid="ignore"):
        return np.where(
            p <= 0.75,
            np.arcsin(np.clip(p, 0, 1)),
            np.where(
                p <= 2.25,
                np.arccos(np.clip(1.5 - p, -1, 1)),
                np.pi - np.arcsin(np.clip(3.0 - p, 0, 1)),
            ),
        )


def _py_kernel(
    x0,
    t,
    mode,
    Q,
    W,
    table,
    robot,
    r0,
    r1,
    sig,
    guard,
    vf,
    wmax,
    kv,
    kh,
    out,
    inputs,
    raw,
    record,
    bad,
    idx,
    every,
    stream,
    Wp,
    ptable,
    pslot,
    PX,
    pofs,
    isf,
    lref,
    cphi,
    sphi,
    wr,
    wb,
    stats,
    AB,
    turn,
    floor2,
):
    """Integrate the agents ``idx`` over ``t``; see :func:`numba_run`.

    ``out`` (rows, agents, 4) receives the state at every ``every``-th sample and at the
    last, ``inputs`` / ``raw`` (with ``record``) the law's inputs there.
    """
    n = t.shape[0]
    N = idx.shape[0]
    last = out.shape[0] - 1
    shared = sig.shape[0] == 1  # one row of signs for all agents, or one each
    blocks = (N + _BLOCK - 1) // _BLOCK
    for ib in _prange(blocks):
        lo = np.int64(ib) * _BLOCK
        B = min(lo + _BLOCK, N) - lo
        S = np.empty((4, B))
        Z = np.zeros((4, B))
        D1 = np.empty((4, B))
        D2 = np.empty((4, B))
        D3 = np.empty((4, B))
        D4 = np.empty((4, B))
        R = np.empty((4, B))
        K = np.empty((6, B))  # K at half-steps 2k (rows 0-1), 2k + 1 (2-3), 2k + 2 (4-5)
        FF = np.zeros((3, B))  # feed-forward turn rates at the same half-steps
        ABb = np.zeros((2, B))
        RAW = np.empty(B)
        SG = np.zeros((3, B))
        Wb = np.empty((W.shape[1], 2, B))
        first_bad = np.full(B, -1)
        Wpb = np.empty((Wp.shape[1], 2, B))
        ST = np.zeros((9, B))
        RX = np.empty(B)
        RY = np.empty(B)
        PO = np.zeros(B, dtype=np.int64)
        IS = np.zeros(B)
        LR = np.zeros(B)
        CPH = np.zeros(B)
        SPH = np.zeros(B)
        for b in range(B):
            a = idx[lo + b]
            if stream:
                PO[b], IS[b], LR[b], CPH[b], SPH[b] = pofs[a], isf[a], lref[a], cphi[a], sphi[a]
                if mode == 1:
                    for p in range(Wp.shape[1]):
                        Wpb[p, 0, b] = Wp[robot[a], p, 0]
                        Wpb[p, 1, b] = Wp[robot[a], p, 1]
            for q in range(4):
                S[q, b] = x0[a, q]
                out[0, a, q] = x0[a, q]
            R[0, b], R[1, b], R[2, b], R[3, b] = r0[a, 0], r0[a, 1], r1[a, 0], r1[a, 1]
            if mode == 1:
                for p in range(W.shape[1]):
                    Wb[p, 0, b] = W[robot[a], p, 0]
                    Wb[p, 1, b] = W[robot[a], p, 1]
                if floor2 != 0.0:
                    ABb[0, b] = AB[robot[a], 0]
                    ABb[1, b] = AB[robot[a], 1]
        _references(mode, Q, Wb, table, robot, idx, lo, B, 0, K[0], K[1])
        _turns(mode, Q, ABb, turn, robot, idx, lo, B, 0, floor2, FF[0])
        for k in range(n - 1):
            h = t[k + 1] - t[k]
            hh = 0.5 * h
            h6 = h / 6.0
            _references(mode, Q, Wb, table, robot, idx, lo, B, 2 * k + 1, K[2], K[3])
            _references(mode, Q, Wb, table, robot, idx, lo, B, 2 * k + 2, K[4], K[5])
            _turns(mode, Q, ABb, turn, robot, idx, lo, B, 2 * k + 1, floor2, FF[1])
            _turns(mode, Q, ABb, turn, robot, idx, lo, B, 2 * k + 2, floor2, FF[2])
            for b in range(B):
                a = 0 if shared else idx[lo + b]
                SG[0, b] = sig[a, 2 * k]
                SG[1, b] = sig[a, 2 * k + 1]
                SG[2, b] = sig[a, 2 * k + 2]
            _stage(B, S, Z, 0.0, K[0], K[1], FF[0], R, SG[0], guard, vf, wmax, kv, kh, D1, RAW)
            _sample(
                k,
                B,
                lo,
                idx,
                robot,
                S,
                D1,
                mode,
                Q,
                Wpb,
                ptable,
                t,
                vf,
                wr,
                wb,
                stream,
                pslot,
                PX,
                PO,
                IS,
                LR,
                CPH,
                SPH,
                ST,
                RX,
                RY,
                n,
            )
            if record and k % every == 0:
                row = k // every
                for b in range(B):
                    a = idx[lo + b]
                    inputs[row, a, 0] = D1[3, b]
                    inputs[row, a, 1] = D1[2, b]
                    raw[row, a] = RAW[b]
            _stage(B, S, D1, hh, K[2], K[3], FF[1], R, SG[1], guard, vf, wmax, kv, kh, D2, RAW)
            _stage(B, S, D2, hh, K[2], K[3], FF[1], R, SG[1], guard, vf, wmax, kv, kh, D3, RAW)
            _stage(B, S, D3, h, K[4], K[5], FF[2], R, SG[2], guard, vf, wmax, kv, kh, D4, RAW)
            for b in range(B):
                for q in range(4):
                    S[q, b] = (
                        S[q, b]
                        + (D1[q, b] + D2[q, b] + D2[q, b] + D3[q, b] + D3[q, b] + D4[q, b]) * h6
                    )
                K[0, b] = K[4, b]
                K[1, b] = K[5, b]
                FF[0, b] = FF[2, b]
            if (k + 1) % every == 0 or k + 1 == n - 1:
                row = last if k + 1 == n - 1 else (k + 1) // every
                for b in range(B):
                    a = idx[lo + b]
                    out[row, a, 0] = S[0, b]
                    out[row, a, 1] = S[1, b]
                    out[row, a, 2] = S[2, b]
                    out[row, a, 3] = S[3, b]
            for b in range(B):
                if first_bad[b] < 0 and not math.isfinite(S[0, b] + S[1, b] + S[2, b] + S[3, b]):
                    first_bad[b] = k + 1
        for b in range(B):
            bad[idx[lo + b]] = first_bad[b]
        for b in range(B):
            SG[0, b] = sig[0 if shared else idx[lo + b], 2 * (n - 1)]
        _stage(B, S, Z, 0.0, K[0], K[1], FF[0], R, SG[0], guard, vf, wmax, kv, kh, D1, RAW)
        _sample(
            n - 1,
            B,
            lo,
            idx,
            robot,
            S,
            D1,
            mode,
            Q,
            Wpb,
            ptable,
            t,
            vf,
            wr,
            wb,
            stream,
            pslot,
            PX,
            PO,
            IS,
            LR,
            CPH,
            SPH,
            ST,
            RX,
            RY,
            n,
        )
        if stream:
            for b in range(B):
                for c in range(9):
                    stats[idx[lo + b], c] = ST[c, b]
        if record:
            for b in range(B):
                a = idx[lo + b]
                inputs[last, a, 0] = D1[3, b]
                inputs[last, a, 1] = D1[2, b]
                raw[last, a] = RAW[b]


#: Agents per block of the numba kernel (a block's ~40 rows of work stay in L1 cache).
_BLOCK = 128

_COMPILED = None


def _compiled():
    """The numba kernel, compiled (or loaded from numba's cache) on first use."""
    global _COMPILED, _sincos, _stage, _references, _prange, _sample, _turns
    if _COMPILED is None:
        import numba

        _sincos = numba.njit(cache=True, inline="always", error_model="numpy")(_py_sincos)
        _stage = numba.njit(cache=True, error_model="numpy")(_py_stage)
        _references = numba.njit(cache=True, inline="always", error_model="numpy")(_py_references)
        _turns = numba.njit(cache=True, inline="always", error_model="numpy")(_py_turns)
        _sample = numba.njit(cache=True, error_model="numpy")(_py_sample)
        _prange = numba.prange
        _COMPILED = numba.njit(cache=True, parallel=True, nogil=True, error_model="numpy")(
            _py_kernel
        )
    return _COMPILED


_sincos = _py_sincos
_stage = _py_stage
_references = _py_references
_turns = _py_turns
_sample = _py_sample
_prange = range


def threads_for(workers, work: int) -> int:
    import numba

    most = numba.config.NUMBA_NUM_THREADS
    if workers is None:
        return most if work >= _PARALLEL_FROM else 1
    return max(1, min(int(workers), most))


def _numba_rk4(
    x0, t, references, r0, r1, config: ControllerConfig, out, inputs, raw, direction, workers
) -> None:
    """The numba kernel: states into ``out`` (n, agents, 4), inputs and raw omega if given."""
    N = x0.shape[0]
    numba_run(
        x0,
        t,
        references,
        r0,
        r1,
        config,
        out,
        inputs,
        raw,
        direction,
        threads_for(workers, N * (len(t) - 1)),
        [np.arange(N)],
        1,
        None,
    )


def numba_run(
    x0,
    t,
    references,
    r0,
    r1,
    config,
    out,
    inputs,
    raw,
    direction,
    threads,
    levels,
    every,
    formation,
):
    """Run the compiled kernel level by level (each level's agents in parallel).

    ``formation``: None, or ``(parent, pslot, PX, lref, phiref, wheel_r, wheel_b, stats)``
    (``parent`` and ``pslot`` per agent: the agent followed, -1 for none; its row in ``PX``)
    for the streaming summaries (see :func:`_py_sample`); ``levels``: agent indices, each
    array after the agents its agents follow. Returns the first non-finite step per agent.
    """
    import numba

    kernel = _compiled()
    N = x0.shape[0]
    mode, Q, W, table = references.compiled()
    AB, turn = references.compiled_turns()
    floor2 = float(_turn_floor2(config))
    m = 2 * len(t) - 1
    if direction is None:
        sig, guard = np.zeros((1, m)), False
    else:
        sig, guard = np.ascontiguousarray(np.asarray(direction, dtype=float).T), True
    record = inputs is not None
    if not record:
        inputs, raw = np.empty((1, 1, 2)), np.empty((1, 1))
    if formation is None:
        stream = False
        pslot = pofs = np.full(1, -1, dtype=np.int64)
        PX, lref, wr, wb = np.empty((1, 1, 3)), np.empty(1), 1.0, 1.0
        isf = cphi = sphi = np.empty(1)
        stats, Wp, ptable = np.empty((1, 9)), np.empty((1, 1, 2)), np.empty((1, 1, 2))
    else:
        stream = True
        parent, pslot, PX, lref, phiref, wr, wb, stats = formation
        follower = parent >= 0
        pofs = np.where(follower, pslot[np.where(follower, parent, 0)], 0).astype(np.int64)
        if pslot.shape[0] <= 1:
            pofs[:] = 0
        isf = follower.astype(float)
        cphi, sphi = np.cos(phiref), np.sin(phiref)
        Wp, ptable = references.compiled_positions()
    bad = np.full(N, -1, dtype=np.int64)
    before = numba.get_num_threads()
    numba.set_num_threads(max(1, min(threads, N)))
    x0 = np.ascontiguousarray(x0, dtype=float)
    t = np.ascontiguousarray(t, dtype=float)
    robot = np.ascontiguousarray(references.robot, dtype=np.int64)
    r0 = np.ascontiguousarray(r0, dtype=float)
    r1 = np.ascontiguousarray(r1, dtype=float)
    try:
        for idx in levels:
            kernel(
                x0,
                t,
                mode,
                Q,
                W,
                table,
                robot,
                r0,
                r1,
                sig,
                guard,
                float(config.v_floor),
                float(config.omega_max),
                float(config.startup_rate),
                float(config.turn_gain),
                out,
                inputs,
                raw,
                record,
                bad,
                np.ascontiguousarray(idx, dtype=np.int64),
                int(every),
                stream,
                Wp,
                ptable,
                pslot,
                PX,
                pofs,
                isf,
                lref,
                cphi,
                sphi,
                float(wr),
                float(wb),
                stats,
                AB,
                turn,
                floor2,
            )
    finally:
        numba.set_num_threads(before)
    return bad


# --- streaming runs ---------------------------------------------------------------------


def recorded_indices(n: int, every: int) -> np.ndarray:
    """Sample indices kept when recording every ``every``-th of ``n`` samples (and the last).

    Parameters
    ----------
    n : int
        Samples of the run.
    every : int
        Steps between recorded samples.

    Returns
    -------
    ndarray of int
    """
    idx = np.arange(0, n, max(1, int(every)))
    return idx if idx[-1] == n - 1 else np.append(idx, n - 1)


def thin_result(result, every: int):
    """``result`` (a FormationResult) at :func:`recorded_indices` only.

    Parameters
    ----------
    result : flatlab.simulate.FormationResult
    every : int
        Steps between recorded samples (1: ``result`` itself).

    Returns
    -------
    flatlab.simulate.FormationResult
        At the kept samples, with ``summary`` (the summaries over every step) and
        ``dt`` (the run's step) set.
    """
    if every <= 1:
        return result
    keep = recorded_indices(len(result.t), every)
    n = len(result.t)
    # the summaries and the step stay those of every step: output_dt changes only what is kept
    changes = {"summary": result.metrics, "dt": result.step}
    for f in dataclasses.fields(result):
        value = getattr(result, f.name)
        if (
            isinstance(value, np.ndarray)
            and value.ndim >= 1
            and value.shape[0] == n
            and (f.name != "parent")
        ):
            changes[f.name] = np.ascontiguousarray(value[keep])
    return dataclasses.replace(result, **changes)
