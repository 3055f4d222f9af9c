"""Flatness-based tracking law (eqs. 25-29), gains <-> poles, the v = 0 guard.

The law works in flat space: for each flat output with error ``e = F_d - F``
(eq. 25) the new input is ``delta = F_d'' + rho1 e' + rho0 e`` (eq. 27), so that
``e'' + rho1 e' + rho0 e = 0`` (eq. 29). The endogenous transformation inverts
eq. (20), ``F'' = [[cos, -v sin], [sin, v cos]] [u_bar, omega]``::

    u_bar = delta . e_theta,     omega = (delta . e_perp) / v

The v = 0 singularity
---------------------
The decoupling matrix of eq. (20) has determinant ``v``: at rest (the start and
the end of every rest-to-rest motion) ``omega`` is undefined. flatlab replaces
``1 / v`` by the bounded, odd, continuous ``v / max(v^2, v_floor^2)``:

- for ``|v| >= v_floor`` it is exactly ``1 / v`` (the linear error dynamics hold);
- below it the feedback part of ``omega`` fades linearly to 0 at ``v = 0`` while
  ``u_bar`` accelerates the robot along its heading, and the reference's own turn
  rate is kept as feed-forward (next section);
- ``omega`` is further clipped to ``[-omega_max, omega_max]``.

Feed-forward at rest
--------------------
With zero tracking error, ``delta . e_perp = v omega_d``, where
``omega_d = (F_d' x F_d'') / |F_d'|^2`` is the reference's heading rate. The
regularised ``1/v`` alone would give ``omega = (v / v_floor)^2 omega_d`` below
``v_floor``: a robot that tracks exactly lags its reference's heading while it
comes to rest, and ends off its reference (on the circle example about 0.7 mm
and 2 mrad, every stop on a curve). So below ``v_floor`` the law splits
``omega`` into that feed-forward and the regularised feedback,

    omega = omega_d + (delta . e_perp - v omega_d) v / v_floor^2

(:func:`reference_turn_rate`; ``config.rest_feedforward``, off by default: an option
while the planned slots it needs, exact almost to rest, make adaptive integrators such as
``solve_ivp`` crawl near rest; flatlab's fixed-step RK4 and sampled loops are unaffected). At
``|v| = v_floor`` it equals ``(delta . e_perp) / v``, so the law is continuous and
unchanged above; with zero error it is exactly ``omega_d`` at every speed, so a
robot on its reference stays on it through a rest. ``omega_d`` is itself
regularised at ``FEEDFORWARD_FLOOR v_floor``: on a rest-to-rest plan
``omega_d = v_d kappa`` vanishes with the speed (``kappa`` the path's
curvature), and the heading the plan turns by below that speed is
``kappa`` times the few micrometres it still drives.

Followers on measured references (``reference = "measured"``) run without it
(:func:`flatlab.sim.continuous.formation_stage`): their references are their
parents' actual motion, which near rest swings round to the parent's heading.

The controller's ``v`` is the state of the dynamic extension; it starts from
the speed the plan has at the initial time (0 for rest-to-rest), never from a
division. Every sample where the guard or a clip was active is recorded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .params import RobotParams, check_finite, check_positive

if TYPE_CHECKING:  # python-control loads on first use (see flatlab/__init__.py)
    import control as ct

__all__ = [
    "Gains",
    "FlatGains",
    "ControllerConfig",
    "flat_feedback",
    "endogenous_inputs",
    "reference_turn_rate",
    "FEEDFORWARD_FLOOR",
    "tracking_inputs",
    "direction_guard",
    "follower_frame_inputs",
    "follower_frame_guard",
    "FOLLOWER_FRAME_MIN_COS",
    "FOLLOWER_GUARD_TURN_RATE",
]


@dataclass(frozen=True)
class Gains:
    """Gains ``(rho0, rho1)`` of one flat output's error dynamics ``e'' + rho1 e' + rho0 e = 0``.

    Raises ``ValueError`` unless both are finite and positive (the Hurwitz
    condition for a second-order polynomial); ``rho1 = 0`` is marginally stable
    (poles on the imaginary axis) and also rejected.

    Parameters
    ----------
    rho0, rho1 : float
        Coefficients of the error polynomial ``s^2 + rho1 s + rho0``, both in (0, inf).

    Examples
    --------
    >>> g = Gains(9.0, 6.0)
    >>> g.poles()
    array([-3., -3.])
    >>> round(g.damping_ratio, 6), round(g.natural_frequency, 6)
    (1.0, 3.0)
    """

    rho0: float
    rho1: float

    def __post_init__(self) -> None:
        r0 = check_finite("rho0", self.rho0)
        r1 = check_finite("rho1", self.rho1)
        if r0 <= 0 or r1 <= 0:
            kind = "marginally stable" if (r0 >= 0 and r1 >= 0) else "unstable"
            raise ValueError(
                f"gains rho0 = {r0}, rho1 = {r1} give {kind} error dynamics "
                f"e'' + rho1 e' + rho0 e = 0 (poles {np.round(np.roots([1, r1, r0]), 4)}); "
                "both must be in (0, inf) for the poles to lie in the open left half-plane"
            )
        object.__setattr__(self, "rho0", r0)
        object.__setattr__(self, "rho1", r1)

    # --- python-control views ---------------------------------------------------------
    def error_system(self, name: str = "error_dynamics") -> ct.StateSpace:
        """Error dynamics as a state-space system.

        State ``[e, e']``; input ``w``, an acceleration disturbance entering as
        ``e'' = -rho0 e - rho1 e' - w``; output ``e``. Its autonomous part is
        eq. (29); ``dcgain() = -1 / rho0`` is the steady error per unit
        constant disturbance.
        """
        import control as ct

        A = [[0.0, 1.0], [-self.rho0, -self.rho1]]
        return ct.ss(
            A,
            [[0.0], [-1.0]],
            [[1.0, 0.0]],
            [[0.0]],
            inputs="w",
            outputs="e",
            states=["e", "e_dot"],
            name=name,
        )

    def closed_loop_tf(self, name: str = "flat_closed_loop") -> ct.TransferFunction:
        """Reference-to-output transfer function of a double integrator under this PD law.

        ``(rho1 s + rho0) / (s^2 + rho1 s + rho0)``: the flat output's response
        to the desired flat output when the feedforward ``F_d''`` is left out.
        """
        import control as ct

        return ct.tf([self.rho1, self.rho0], [1.0, self.rho1, self.rho0], name=name)

    def poles(self) -> np.ndarray:
        """Closed-loop error poles, the roots of ``s^2 + rho1 s + rho0`` (exact, sorted).

        A method, as python-control's ``sys.poles()``. Equal to
        ``control.poles(self.error_system())`` up to rounding (a double pole is
        returned exactly here, where an eigenvalue solver splits it).

        Returns
        -------
        ndarray, shape (2,)
            Real (ascending) or a complex-conjugate pair (negative imaginary part first).
        """
        half, disc = -self.rho1 / 2.0, self.rho1**2 / 4.0 - self.rho0
        if disc >= 0:
            return np.array([half - math.sqrt(disc), half + math.sqrt(disc)])
        return np.array([complex(half, -math.sqrt(-disc)), complex(half, math.sqrt(-disc))])

    @property
    def natural_frequency(self) -> float:
        """``omega_n = sqrt(rho0)``, rad/s."""
        return math.sqrt(self.rho0)

    @property
    def damping_ratio(self) -> float:
        """``zeta = rho1 / (2 sqrt(rho0))``; > 1 for real, distinct (overdamped) poles."""
        return self.rho1 / (2.0 * math.sqrt(self.rho0))

    def damp(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``control.damp`` of the error system: per-pole (wn, zeta, poles)."""
        import control as ct

        return ct.damp(self.error_system(), doprint=False)

    @property
    def decay_rate(self) -> float:
        """``-max Re(pole)``, 1/s: the error envelope decays like ``exp(-decay_rate t)``."""
        return float(-np.max(np.real(self.poles())))

    # --- constructors ---------------------------------------------------------------
    @classmethod
    def from_poles(cls, poles) -> Gains:
        """Gains placing the two error poles (a real pair or a complex-conjugate pair).

        Uses ``control.acker`` (pole placement by Ackermann's formula, exact
        for this single-input system, including double poles, where
        ``control.place`` is ill-conditioned) on the double integrator
        ``e'' = delta`` in state-space form; ``K = [rho0, rho1]``.
        """
        import control as ct

        p = np.asarray(poles, dtype=complex).ravel()
        if p.size != 2:
            raise ValueError(f"poles must be 2 values, got {p.size}")
        real_pair = np.all(np.abs(p.imag) <= 1e-12 * np.maximum(1.0, np.abs(p.real)))
        conj_pair = np.isclose(p[0], np.conj(p[1]), rtol=1e-12, atol=0.0)
        if not (real_pair or conj_pair):
            raise ValueError(f"poles must be two real values or a complex-conjugate pair, got {p}")
        if np.any(p.real >= 0):
            raise ValueError(f"poles must lie in the open left half-plane, got {p}")
        A = np.array([[0.0, 1.0], [0.0, 0.0]])
        B = np.array([[0.0], [1.0]])
        K = ct.acker(A, B, p.real if real_pair else p)
        K = np.real(np.asarray(K)).ravel()
        return cls(float(K[0]), float(K[1]))

    @classmethod
    def from_damping(cls, damping_ratio: float, natural_frequency: float) -> Gains:
        """Gains ``rho0 = wn^2``, ``rho1 = 2 zeta wn`` for ``zeta > 0``, ``wn > 0``."""
        z = check_positive("damping_ratio", damping_ratio)
        wn = check_positive("natural_frequency", natural_frequency)
        return cls(wn**2, 2 * z * wn)

    def error_response(self, t, e0: float, de0: float) -> np.ndarray:
        """Analytic solution ``e(t)`` of eq. (29) from ``e(0) = e0``, ``e'(0) = de0``.

        ``e(t) = C expm(A t) [e0, de0]`` at any times ``t`` (scalar or array).
        """
        from scipy.linalg import expm

        sys = self.error_system()
        t = np.asarray(t, dtype=float)
        x0 = np.array([e0, de0], dtype=float)
        out = [(sys.C @ expm(sys.A * ti) @ x0)[0] for ti in t.ravel()]
        return np.array(out).reshape(t.shape)


@dataclass(frozen=True)
class FlatGains:
    """Gains of both flat outputs.

    ``x`` holds the paper's ``(rho0, rho1)``, ``y`` its ``(rho0~, rho1~)``.

    Parameters
    ----------
    x, y : Gains
        Gains of the flat outputs x and y.
    """

    x: Gains
    y: Gains

    @classmethod
    def from_pairs(cls, x, y) -> FlatGains:
        """From two ``[rho0, rho1]`` pairs."""
        return cls(Gains(*map(float, x)), Gains(*map(float, y)))

    @property
    def rho0(self) -> np.ndarray:
        """``[rho0_x, rho0_y]``, shape (2,)."""
        return np.array([self.x.rho0, self.y.rho0])

    @property
    def rho1(self) -> np.ndarray:
        """``[rho1_x, rho1_y]``, shape (2,)."""
        return np.array([self.x.rho1, self.y.rho1])


@dataclass(frozen=True)
class ControllerConfig:
    """Settings of the endogenous transformation and its guards.

    Parameters
    ----------
    v_floor : float
        Speed (m/s) below which ``1/v`` is regularised (see module docstring), > 0.
    omega_max : float
        Turn-rate clip, rad/s, in (0, inf].
    saturate_wheels : bool
        Keep the commanded wheel speeds within ``RobotParams.wheel_speed_max``
        by limiting ``omega`` and stopping ``|v|`` from growing past the limit.
    keep_direction : bool
        Apply the start-up guard :func:`direction_guard` where the simulator
        supplies the plan's driving direction (default True).
    startup_rate : float
        ``k_v`` of the guard, 1/s, > 0: near rest the speed along the plan's
        direction cannot fall faster than ``exp(-k_v t)``.
    turn_gain : float
        ``k_h`` of the guard, rad/s per rad, > 0: the turn-in-place rate toward
        the direction the flat law wants to accelerate in.
    rest_feedforward : bool
        Below ``v_floor``, keep the reference's turn rate as feed-forward (see
        the module docstring; default False: the regularised law alone, with
        which robots lag their reference's heading while they come to rest).
        Use it with a formation planned for it
        (``Formation(rest_feedforward=True)``).
    """

    v_floor: float = 0.01
    omega_max: float = 5.0
    saturate_wheels: bool = False
    keep_direction: bool = True
    startup_rate: float = 2.0
    turn_gain: float = 2.0
    rest_feedforward: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.rest_feedforward, bool | np.bool_):
            raise ValueError(
                f"rest_feedforward must be True or False, got {self.rest_feedforward!r}")
        object.__setattr__(self, "v_floor", check_positive("v_floor", self.v_floor))
        if not isinstance(self.keep_direction, bool | np.bool_):
            raise ValueError(f"keep_direction must be True or False, got {self.keep_direction!r}")
        object.__setattr__(self, "startup_rate", check_positive("startup_rate", self.startup_rate))
        object.__setattr__(self, "turn_gain", check_positive("turn_gain", self.turn_gain))
        if not isinstance(self.saturate_wheels, bool | np.bool_):
            raise ValueError(f"saturate_wheels must be True or False, got {self.saturate_wheels!r}")
        object.__setattr__(
            self, "omega_max", check_positive("omega_max", self.omega_max, allow_inf=True)
        )


def flat_feedback(ref: np.ndarray, actual: np.ndarray, rho0, rho1) -> np.ndarray:
    """New inputs ``delta = F_d'' + rho1 (F_d' - F') + rho0 (F_d - F)`` (eq. 27).

    Parameters
    ----------
    ref : array_like, shape (..., 2, >=3)
        Desired flat flag ``(F_d, F_d', F_d'')``.
    actual : array_like, shape (..., 2, >=2)
        Actual flat flag ``(F, F')``.
    rho0, rho1 : array_like, broadcastable to (..., 2)

    Returns
    -------
    ndarray, shape (..., 2)
    """
    ref = np.asarray(ref, dtype=float)
    actual = np.asarray(actual, dtype=float)
    e = ref[..., 0] - actual[..., 0]
    de = ref[..., 1] - actual[..., 1]
    return ref[..., 2] + rho1 * de + rho0 * e


def endogenous_inputs(
    delta: np.ndarray,
    state: np.ndarray,
    config: ControllerConfig | None = None,
    params: RobotParams | None = None,
    ref: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Invert eq. (20): ``(u_bar, omega)`` that realise ``F'' = delta``, with the guards.

    Parameters
    ----------
    delta : array_like, shape (..., 2)
    state : array_like, shape (..., >=4)
        ``[x, y, theta, v, ...]``.
    config : ControllerConfig, optional
        Default ``ControllerConfig()``.
    params : RobotParams, optional
        Needed only for ``config.saturate_wheels``.
    ref : array_like, shape (..., 2, >=3), optional
        The desired flat flag: below ``v_floor`` its turn rate is the law's
        feed-forward (:func:`reference_turn_rate`, ``config.rest_feedforward``);
        None leaves the regularised inversion alone.

    Returns
    -------
    inputs : ndarray, shape (..., 2)
        ``[u_bar, omega]``.
    guarded : ndarray of bool, shape (...)
        ``|v| < v_floor``: the regularised ``1/v`` was in use.
    clipped : ndarray of bool, shape (...)
        ``omega`` was clipped (``omega_max`` or wheel saturation) or ``u_bar`` held.
    """
    delta = np.asarray(delta, dtype=float)
    state = np.asarray(state, dtype=float)
    theta, v = state[..., 2], state[..., 3]
    ref = None if ref is None else np.asarray(ref, dtype=float)
    return _endogenous(delta, v, np.cos(theta), np.sin(theta), config, params, ref=ref)


#: With wheel saturation, the rate (1/s) at which a robot whose wanted turn does not fit
#: within the wheels' limit slows down to make room for it (see :func:`endogenous_inputs`).
SATURATION_ROOM_RATE = 2.0
#: ... and the lowest speed, as a fraction of ``wheel_speed_max r``, it slows down to for that:
#: at that speed it can still turn at ``(1 - SATURATION_TURN_SPEED) v_max / b``.
SATURATION_TURN_SPEED = 0.5


#: ``omega_d`` of :func:`reference_turn_rate` is regularised at this fraction of ``v_floor``.
FEEDFORWARD_FLOOR = 1e-3


def reference_turn_rate(velocity, acceleration, v_floor: float) -> np.ndarray:
    """The reference's heading rate ``omega_d``, regularised at rest.

    ``omega_d = (F_d' x F_d'') / max(|F_d'|^2, (FEEDFORWARD_FLOOR v_floor)^2)``: the
    exact rate ``d/dt atan2(F_d')`` wherever the reference moves faster than
    ``FEEDFORWARD_FLOOR v_floor``, 0 where it is at rest.

    Parameters
    ----------
    velocity, acceleration : array_like, shape (..., 2)
        ``F_d'`` and ``F_d''``.
    v_floor : float
        The law's guard speed, m/s.

    Returns
    -------
    ndarray, shape (...)
        rad/s.

    Examples
    --------
    >>> float(reference_turn_rate([0.5, 0.0], [0.0, 0.25], 0.01))  # v^2 kappa / v = 0.5
    0.5
    >>> float(reference_turn_rate([0.0, 0.0], [1.0, 0.0], 0.01))
    0.0
    """
    d1 = np.asarray(velocity, dtype=float)
    d2 = np.asarray(acceleration, dtype=float)
    cross = d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]
    speed2 = d1[..., 0] * d1[..., 0] + d1[..., 1] * d1[..., 1]
    return cross / np.maximum(speed2, (FEEDFORWARD_FLOOR * v_floor) ** 2)


def _endogenous(delta, v, c, s, config, params, direction=None, ref=None):
    """:func:`endogenous_inputs` given ``cos`` and ``sin`` of the heading.

    ``ref`` (..., 2, >=3), the desired flat flag, gives the feed-forward turn rate below
    ``v_floor`` (``config.rest_feedforward``).
    """
    config = ControllerConfig() if config is None else config
    u_bar = delta[..., 0] * c + delta[..., 1] * s
    perp = delta[..., 1] * c - delta[..., 0] * s
    vf2 = config.v_floor**2
    v2 = v * v
    guarded = v2 < vf2
    omega_raw = perp * v / np.maximum(v2, vf2)
    if ref is not None and config.rest_feedforward and np.any(guarded):
        # below v_floor: the reference's turn rate plus the regularised rest (module docstring)
        ff = reference_turn_rate(ref[..., 1], ref[..., 2], config.v_floor)
        omega_raw = np.where(guarded, ff + (perp - v * ff) * v / vf2, omega_raw)
    if direction is not None and config.keep_direction:
        u_bar, omega_raw = direction_guard(u_bar, perp, omega_raw, v, direction, config)
    if config.saturate_wheels:
        p = RobotParams() if params is None else params
        v_max = p.wheel_speed_max * p.r
        limit = np.minimum(config.omega_max, np.maximum(v_max - np.abs(v), 0.0) / p.b)
        # At the limit the speed stops growing, and where the turn the law wants does not fit
        # (|v| + b |omega| > v_max) a fast robot slows down to make room for it, to no less
        # than SATURATION_TURN_SPEED v_max: without that a robot at full speed could never
        # turn (omega <= (v_max - |v|) / b = 0); a slow one (a start-up burst) keeps its speed.
        want = np.minimum(np.abs(omega_raw), config.omega_max)
        target = np.maximum(v_max - p.b * want, SATURATION_TURN_SPEED * v_max)
        excess = np.abs(v) - target
        cap = np.where(excess > 0, -SATURATION_ROOM_RATE * excess, np.inf)  # on d|v|/dt
        cap = np.where(np.abs(v) >= v_max, np.minimum(cap, 0.0), cap)
        sign = np.sign(v)
        hold = (sign != 0) & (u_bar * sign > cap)
        u_bar = np.where(hold, sign * np.where(np.isfinite(cap), cap, 0.0), u_bar)
        omega = np.clip(omega_raw, -limit, limit)
        clipped = (omega != omega_raw) | hold
    else:
        omega = np.clip(omega_raw, -config.omega_max, config.omega_max)
        clipped = omega != omega_raw
    return np.stack([u_bar, omega], axis=-1), guarded, clipped


def tracking_inputs(
    state: np.ndarray,
    ref: np.ndarray,
    rho0,
    rho1,
    config: ControllerConfig | None = None,
    params: RobotParams | None = None,
    extra: np.ndarray | None = None,
    direction: np.ndarray | float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The whole law: flat flag of ``state``, eq. (27), then :func:`endogenous_inputs`.

    ``state`` has shape ``(..., >=4)`` (``[x, y, theta, v, ...]``), ``ref`` shape
    ``(..., 2, >=3)``. ``extra`` (shape ``(..., 2)``) is added to ``delta``
    (e.g. an integral term). ``direction`` (broadcastable to ``(...)``, values
    +1, -1 or 0) is the plan's driving direction for :func:`direction_guard`;
    ``None`` leaves the law as eqs. (27)-(28). Returns
    ``(inputs, guarded, clipped)`` as :func:`endogenous_inputs`.

    Parameters
    ----------
    state : array_like, shape (..., >=4)
    ref : array_like, shape (..., 2, >=3)
        Desired flat flag.
    rho0, rho1 : array_like, broadcastable to (..., 2)
        Gains per flat output.
    config : ControllerConfig, optional
    params : RobotParams, optional
        Needed only for wheel saturation.
    extra : array_like, shape (..., 2), optional
    direction : array_like, optional
        The plan's driving sign (+1, -1 or 0) for :func:`direction_guard`.

    Returns
    -------
    inputs, guarded, clipped
        As :func:`endogenous_inputs`.
    """
    return tracking_with_velocity(state, ref, rho0, rho1, config, params, extra, direction)[:3]


def tracking_with_velocity(state, ref, rho0, rho1, config=None, params=None, extra=None,
                           direction=None):
    """:func:`tracking_inputs`, plus the flat velocity ``F' = v (cos, sin)`` (..., 2).

    ``cos`` and ``sin`` of the heading are computed once, for the flat flag and
    the endogenous transformation; ``F'`` is also the kinematic plant's
    ``(dx/dt, dy/dt)``.
    """
    state = np.asarray(state, dtype=float)
    ref = np.asarray(ref, dtype=float)
    theta, v = state[..., 2], state[..., 3]
    c, s = np.cos(theta), np.sin(theta)
    vel = np.stack([v * c, v * s], -1)
    delta = ref[..., 2] + rho1 * (ref[..., 1] - vel) + rho0 * (ref[..., 0] - state[..., :2])
    if extra is not None:
        delta = delta + extra
    return (*_endogenous(delta, v, c, s, config, params, direction, ref), vel)


#: |delta| (m/s^2) below which the start-up guard treats delta as round-off and stays off.
DELTA_TOL = 1e-9


def direction_guard(u_bar, perp, omega, v, direction, config: ControllerConfig):
    """Start-up guard: drive off in the plan's direction instead of backing along it.

    The dynamic extension ``v' = u_bar`` with ``u_bar = delta . e_theta`` is
    symmetric under ``(theta, v) -> (theta + pi, -v)``: from rest, an initial
    error that points behind the robot makes ``u_bar < 0`` and the robot can
    track the whole plan in reverse, every flat-output error converging. The
    guard breaks the symmetry near rest only, with the plan's driving sign
    ``sigma`` (+1 forward, -1 on a reversed leg, 0 free). With ``w = sigma v``
    (speed along the plan's sense), ``v_f`` the guard speed ``v_floor``,
    ``k_v = startup_rate`` and ``k_h = turn_gain``:

    - **speed**: ``sigma u_bar >= lim(w)``, ``lim(w) = -k_v w v_f / (v_f - w)``
      for ``w < v_f`` (no limit for ``w >= v_f``): ``w`` cannot cross zero (near 0
      it decays at most like ``exp(-k_v t)``) and a robot already moving the
      wrong way is brought back to rest;
    - **heading**: where that limit binds (and ``|delta| > 1e-9`` m/s^2: a
      round-off ``delta`` does not steer) the robot turns toward the direction
      ``sigma delta`` the flat law wants to accelerate in,
      ``omega <- omega + beta (k_h angle(e_theta, sigma delta) - omega)`` with
      ``beta = 1 - w / v_f`` clipped to [0, 1]. The turn is switched, not blended,
      at the binding boundary (``delta`` perpendicular to the heading): a blend that
      fades there stalls the robot at 90 degrees, where ``u_bar = 0`` and eq. (28)
      gives ``omega = 0`` at rest. Past the boundary ``u_bar > 0`` and eq. (28)
      takes over, so the switch is crossed once.

    Where ``sigma = 0`` or ``w >= v_f`` nothing changes: the inputs are exactly
    eqs. (27)-(28) and the flat errors obey eq. (29). The planners supply
    ``sigma`` = the segment's sign while the plan speeds up and 0 while it comes
    to rest (:func:`flatlab.paths.guard_direction`), so that settling at a stop
    may correct in either sense. It is the turn-then-go start of the
    posture-stabilisation literature (the robot at rest first rotates, then
    drives) grafted onto the dynamic extension, whose initial speed state the
    tracking literature sets with the sign of the desired motion (De Luca,
    Oriolo and Vendittelli, "Control of wheeled mobile robots: an experimental
    overview", 2001, Sect. on dynamic feedback linearisation).

    Parameters
    ----------
    u_bar, perp, omega, v : ndarray, shape (...)
        ``delta . e_theta``, ``delta . e_perp``, the guarded ``omega`` of eq. (28)
        and the extension state.
    direction : ndarray or float, broadcastable to (...)
    config : ControllerConfig

    Returns
    -------
    u_bar, omega : ndarray, shape (...)
    """
    sigma = np.broadcast_to(np.asarray(direction, dtype=float), np.shape(v))
    vf, kv = config.v_floor, config.startup_rate
    w = sigma * v
    near = (sigma != 0) & (w < vf)
    if not np.any(near):
        return u_bar, omega
    gap = np.where(near, vf - w, 1.0)
    lim = np.where(near, -kv * w * vf / gap, -np.inf)
    su = sigma * u_bar
    binds = near & (su < lim) & (np.hypot(u_bar, perp) > DELTA_TOL)
    if not np.any(binds):
        return u_bar, omega
    lim = np.where(binds, lim, 0.0)
    beta = np.where(binds, np.clip(1.0 - w / vf, 0.0, 1.0), 0.0)
    turn = config.turn_gain * np.arctan2(sigma * perp, su)
    u_new = np.where(binds, sigma * lim, u_bar)
    return u_new, np.where(binds, omega + beta * (turn - omega), omega)


#: Smallest ``|cos(phi_ref)|`` accepted for the complete follower-frame law: its decoupling
#: matrix has determinant ``l cos(phi_ref)`` (see :func:`follower_frame_inputs`).
FOLLOWER_FRAME_MIN_COS = 0.1


def follower_frame_inputs(parent, state, omega, distance, bearing, rho0, rho1):
    """The complete follower-frame law: eq. (10) with the follower's heading, eqs. (11)-(12) whole.

    With ``a = phi + theta_i`` the reference is ``p_r = p_j - l (cos a, sin a)``;
    its derivatives carry the follower's own turn rate ``omega = theta_i'`` and
    turn acceleration ``omega'``::

        p_r'  = p_j'  + l omega (sin a, -cos a)
        p_r'' = p_j'' + l omega' (sin a, -cos a) + l omega^2 (cos a, sin a)

    With ``p_i'' = u_bar (cos, sin)(theta) + v omega (-sin, cos)(theta)`` and
    ``e = p_r - p_i``, imposing ``e'' + rho1 e' + rho0 e = 0`` (eq. 29) gives a
    linear system in ``(u_bar, omega')``::

        [[cos th, -l sin a], [sin th, l cos a]] [u_bar, omega'] = delta
        delta = p_j'' + l omega^2 (cos a, sin a) - v omega (-sin th, cos th) + rho1 e' + rho0 e

    whose determinant is ``l cos(a - theta) = l cos(phi)`` (the sign convention
    ``[[cos th, l sin a], [sin th, -l cos a]]`` with ``-omega'`` gives ``-l cos(phi)``;
    verified in ``tests/test_follower_frame.py``). ``omega`` becomes a state of
    the controller (integrated from ``omega'``); the matrix does not involve ``v``,
    so this law has no ``v = 0`` singularity, only ``cos(phi_ref) = 0`` (a slot
    straight abeam of the parent in the follower's frame), which
    :class:`flatlab.formation.Formation` rejects below :data:`FOLLOWER_FRAME_MIN_COS`.

    The law imposes eq. (29) on two outputs of a five-state loop
    ``[x, y, theta, v, omega]``: what is left is a one-dimensional internal (zero)
    dynamics, the follower's heading. On the zero-error manifold ``v e_theta =
    p_r'``, whose ``e_perp`` component gives ``theta' = (p_j' . e_perp) /
    (l cos(phi))``: a trailer. With ``cos(phi) > 0`` (slot behind the parent) the
    heading turns toward the parent's direction of motion, the forward formation
    is the stable one; with ``cos(phi) < 0`` (slot ahead) the heading turns away
    from it and the follower ends up driving backwards, turned by pi, with every
    error of eq. (29) still converging. Near rest the start-up guard
    :func:`follower_frame_guard` makes the follower drive off in the plan's
    direction; it cannot change that internal dynamics once the parent moves.

    Parameters
    ----------
    parent : ndarray, shape (..., 2, >=3)
        Flat flag of the robot followed (planned or measured).
    state : ndarray, shape (..., >=4)
        Follower ``[x, y, theta, v]``.
    omega : ndarray, shape (...)
        The follower's turn rate (the controller state).
    distance, bearing, rho0, rho1 : array_like
        ``l_ref``, ``phi_ref`` (broadcastable to (...)) and gains (broadcastable to (..., 2)).

    Returns
    -------
    u_bar, omega_dot : ndarray, shape (...)
    reference : ndarray, shape (..., 2, 3)
        The follower's reference flag ``(p_r, p_r', p_r'')``.
    """
    parent = np.asarray(parent, dtype=float)
    state = np.asarray(state, dtype=float)
    th, v = state[..., 2], state[..., 3]
    c, s = np.cos(th), np.sin(th)
    a = np.asarray(bearing) + th
    ca, sa = np.cos(a), np.sin(a)
    l_ref = np.asarray(distance, dtype=float)
    off = np.stack([ca, sa], -1)
    side = np.stack([sa, -ca], -1)
    ref0 = parent[..., 0] - l_ref[..., None] * off
    ref1 = parent[..., 1] + (l_ref * omega)[..., None] * side
    e = ref0 - state[..., :2]
    de = ref1 - v[..., None] * np.stack([c, s], -1)
    delta = (
        parent[..., 2]
        + (l_ref * omega**2)[..., None] * off
        - (v * omega)[..., None] * np.stack([-s, c], -1)
        + rho1 * de
        + rho0 * e
    )
    det = l_ref * np.cos(np.asarray(bearing))
    u_bar = l_ref * (ca * delta[..., 0] + sa * delta[..., 1]) / det
    omega_dot = (c * delta[..., 1] - s * delta[..., 0]) / det
    ref2 = (
        parent[..., 2] + (l_ref * omega_dot)[..., None] * side + (l_ref * omega**2)[..., None] * off
    )
    return u_bar, omega_dot, np.stack([ref0, ref1, ref2], -1)


#: Rate (1/s) at which the complete follower-frame law's turn rate (a controller state)
#: is brought to the start-up guard's turn-in-place rate where the guard acts.
FOLLOWER_GUARD_TURN_RATE = 10.0


def follower_frame_guard(
    u_bar,
    omega_dot,
    state,
    omega,
    distance,
    bearing,
    direction,
    parent_velocity,
    config: ControllerConfig,
):
    """The start-up guard of :func:`direction_guard` for the complete follower-frame law.

    :func:`follower_frame_inputs` solves ``M [u_bar, omega'] = delta`` with
    ``M = [e_theta, l n_a]`` (``n_a = (-sin a, cos a)``, ``a = phi + theta``): the
    robot meets the wanted acceleration ``delta`` by driving (``u_bar e_theta``) and
    by swinging its slot (``l omega' n_a``). ``delta`` is recovered exactly as
    ``M [u_bar, omega']``. With ``sigma`` the plan's driving sign, ``w = sigma v`` and
    the same ``lim(w) = -k_v w v_f / (v_f - w)`` as the slot law, it acts near rest:
    where ``w < v_f`` **and** the robot it follows moves slower than ``v_f`` (a
    start from rest). A follower dragged by a moving parent is left to the law: in this
    frame the follower's heading is the law's internal (zero) dynamics, on the
    zero-error manifold ``theta' = (p_j' . e_perp) / (l cos(phi))``, and on tight
    turns it may have to slow down and back up briefly; blocking that mid-run
    only builds up error. There:

    - **speed**: where ``sigma u_bar < lim(w)`` (and ``|delta| > 1e-9``), ``u_bar``
      becomes ``sigma lim(w)``: the speed along the plan's sense cannot cross zero,
      and a robot moving against it is brought back to rest;
    - **heading**: there the turn rate, a state of this law, is steered to the
      slot law's turn-in-place rate ``omega_g = k_h angle(e_theta, sigma delta)``:
      ``omega' <- omega' + beta (k_w (omega_g - omega) - omega')`` with
      ``k_w = FOLLOWER_GUARD_TURN_RATE`` and ``beta = 1 - w / v_f`` clipped to [0, 1].

    Where ``sigma = 0``, ``w >= v_f``, ``|p_j'| >= v_f`` or the limit does not bind the inputs are
    returned unchanged (the same arrays' values): the law is exactly the complete
    one and its error obeys eq. (29).

    Parameters
    ----------
    u_bar, omega_dot : ndarray, shape (...)
        The complete law's inputs.
    state : ndarray, shape (..., >=4)
        ``[x, y, theta, v]``.
    omega : ndarray, shape (...)
        The turn rate (controller state).
    distance, bearing : array_like, broadcastable to (...)
        ``l_ref`` (m), ``phi_ref`` (rad).
    direction : ndarray or float, broadcastable to (...)
        The plan's driving sign (+1, -1, 0: free).
    parent_velocity : ndarray, shape (..., 2)
        ``p_j'`` of the robot followed (planned or measured), m/s.
    config : ControllerConfig

    Returns
    -------
    u_bar, omega_dot : ndarray, shape (...)
    binds : ndarray of bool, shape (...)
        Where the guard changed the inputs.
    """
    state = np.asarray(state, dtype=float)
    th, v = state[..., 2], state[..., 3]
    sigma = np.broadcast_to(np.asarray(direction, dtype=float), np.shape(v))
    vf, kv = config.v_floor, config.startup_rate
    w = sigma * v
    pv = np.asarray(parent_velocity, dtype=float)
    near = (sigma != 0) & (w < vf) & (np.hypot(pv[..., 0], pv[..., 1]) < vf)
    if not np.any(near):
        return u_bar, omega_dot, np.zeros(np.shape(v), dtype=bool)
    c, s = np.cos(th), np.sin(th)
    a = np.asarray(bearing) + th
    lw = np.asarray(distance, dtype=float) * omega_dot
    # delta = M [u_bar, omega'], in the robot's frame (along e_theta, along e_perp)
    d_par = u_bar + lw * (-np.sin(a) * c + np.cos(a) * s)
    d_perp = lw * (np.sin(a) * s + np.cos(a) * c)
    gap = np.where(near, vf - w, 1.0)
    lim = np.where(near, -kv * w * vf / gap, -np.inf)
    binds = near & (sigma * u_bar < lim) & (np.hypot(d_par, d_perp) > DELTA_TOL)
    if not np.any(binds):
        return u_bar, omega_dot, binds
    beta = np.where(binds, np.clip(1.0 - w / vf, 0.0, 1.0), 0.0)
    target = config.turn_gain * np.arctan2(sigma * d_perp, sigma * d_par)
    steer = FOLLOWER_GUARD_TURN_RATE * (target - omega)
    u_new = np.where(binds, sigma * np.where(binds, lim, 0.0), u_bar)
    return u_new, np.where(binds, omega_dot + beta * (steer - omega_dot), omega_dot), binds
