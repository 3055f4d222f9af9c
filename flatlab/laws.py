"""Tracking and formation laws beside the flatness law, for comparing them on equal terms.

Every law here takes the same inputs as :class:`flatlab.sim.parts.FlatnessLaw` (the robot's
state and the desired flat flag ``(F_d, F_d', F_d'')``) and returns the same outputs
(``[u_bar, omega]``, the acceleration along the heading and the turn rate, plus the
guard and clip flags), so the engine runs any of them on any plant, path and
disturbance (``[controller] law = NAME`` in a scenario file):

- ``"kanayama"`` -- :class:`KanayamaLaw`, the nonlinear posture-error law of Kanayama,
  Kimura, Miyazaki and Noguchi (1990);
- ``"linearized"`` -- :class:`LinearizedLaw`, the approximate-linearisation (linear
  time-varying) law with the gain schedule of De Luca, Oriolo and Vendittelli (2001);
- ``"dfl_qp"`` -- :class:`DflQpLaw`, dynamic feedback linearisation relaxed into a small
  quadratic program with a slack variable, defined at ``v = 0`` (flatlab's formulation
  after Tariq, Ali and Akhtar, IEEE CCTA 2026);

and one formation law for the followers, ``[formation] follower_law = "desai"``:
:class:`DesaiLaw`, the l-psi feedback-linearising controller of Desai, Ostrowski and
Kumar (1998, 2001), acting on the measured separation and bearing to the parent.

The reference posture
---------------------
Kanayama's and the linearised law need a reference *pose* and *velocities*, which the
flat flag gives (:func:`reference_posture`): ``theta_r = atan2(F_d')`` (turned by pi on a
reversed leg), ``v_r = +-|F_d'|``, ``u_r = F_d'' . e(theta_r)`` and
``omega_r = (F_d' x F_d'') / |F_d'|^2``. At rest (``F_d' = 0``) the heading is taken as
:func:`flatlab.flatness.flat_to_state` takes it: from the first non-zero derivative
(``F_d''``: the direction the motion starts in), and, where the flag carries no
direction at all (a plan at rest before its start or after its end), the robot's own
heading -- the flat outputs define no heading at rest, so none is imposed there (zero
heading error). The driving sense is the plan's sign ``sigma`` where the simulator gives
one (while a leg speeds up), else the sense nearer the robot's heading.

Speed commands on a plant driven by acceleration
------------------------------------------------
Kanayama's, the linearised and Desai's laws command a speed ``v_cmd``; flatlab's plants
take ``u_bar = dv/dt`` (the dynamic extension of eq. 19). A speed loop adapts them::

    u_bar = dv_cmd/dt + k_v (v_cmd - v)

with the feedforward ``dv_cmd/dt`` evaluated exactly along the error dynamics where the
law gives it (Kanayama), without the gain-schedule derivative (linearised) or with the
parent's acceleration only (Desai); ``k_v`` is the option ``kv``.

Matched bandwidth
-----------------
Unless set, each law's gains come from the robot's flatness gains, so that every law is
compared at the same closed-loop natural frequency and damping: ``(omega_n, zeta)`` of
the robot's slower flat output (the one whose error poles decay slower,
:func:`matched_frequency`). Kanayama's and the linearised law are then matched at the
reference speed ``speed`` (default: the leader's peak planned speed, set by
:func:`scenario_law`; 0.2 m/s if built without one): linearised about a straight
reference at that speed, both have the error polynomial
``(s + 2 zeta omega_n)(s^2 + 2 zeta omega_n s + omega_n^2)``, the flatness law's
``s^2 + rho1 s + rho0`` times a longitudinal pole (checked in ``tests/test_laws.py``).
The QP law uses the flatness gains themselves; Desai's two first-order loops get poles
at ``-omega_n``; every speed loop ``k_v = 4 omega_n``.
"""

from __future__ import annotations

import math

import numpy as np

from .params import RobotParams
from .sim.parts import LawContext, LawOutput, lookup, make_law, register_law
from .tracking import ControllerConfig, direction_guard, flat_feedback

__all__ = [
    "LawOptionError",
    "reference_posture",
    "posture_error",
    "matched_frequency",
    "KanayamaLaw",
    "LinearizedLaw",
    "DflQpLaw",
    "DesaiLaw",
    "FOLLOWER_LAWS",
    "DEFAULT_SPEED",
    "law_options",
    "peak_speed",
    "formation_law",
    "formation_follower_law",
    "scenario_law",
    "scenario_follower_law",
]

#: Reference speed (m/s) at which Kanayama's and the linearised law's gains are matched
#: when the context gives none (the paper's plan peaks at 0.198 m/s).
DEFAULT_SPEED = 0.2
#: Speed loop gain as a multiple of the matched natural frequency.
SPEED_LOOP_RATIO = 4.0
#: Accepted values of ``[formation] follower_law``.
FOLLOWER_LAWS: tuple[str, ...] = ("slot", "desai")


class LawOptionError(ValueError):
    """A law option that is unknown or out of range; ``key`` names it.

    Parameters
    ----------
    key : str
        The option's name.
    message : str
        What is wrong and what is accepted.
    """

    def __init__(self, key: str, message: str) -> None:
        super().__init__(f"{key}: {message}")
        self.key = key
        self.message = message


# --- the reference posture ------------------------------------------------------------


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def reference_posture(ref, theta, direction=None):
    """Reference pose and velocities from a desired flat flag.

    Parameters
    ----------
    ref : array_like, shape (..., 2, >=3)
        ``(F_d, F_d', F_d'')``.
    theta : array_like, shape (...)
        The robot's heading: picks the driving sense where ``direction`` is 0 or
        ``None``, and is the heading where the flag has no direction.
    direction : array_like, broadcastable to (...), optional
        The plan's driving sign (+1, -1; 0 or ``None``: free).

    Returns
    -------
    theta_r, v_r, u_r, omega_r : ndarray, shape (...)
        Heading (rad), signed speed (m/s), acceleration along the heading (m/s^2) and
        turn rate (rad/s) of the reference; ``omega_r = 0`` at rest (it does not enter
        the flag there), as :func:`flatlab.flatness.flat_to_state`.
    moving : ndarray of bool, shape (...)
        ``|F_d'|`` above the rest tolerance ``1e-12 + 1e-10 max(1, |F_d|)`` (the one of
        :func:`~flatlab.flatness.flat_to_state`).
    """
    ref = np.asarray(ref, dtype=float)
    theta = np.asarray(theta, dtype=float)
    d1, d2 = ref[..., 1], ref[..., 2]
    speed = np.hypot(d1[..., 0], d1[..., 1])
    tol = 1e-12 + 1e-10 * np.maximum(1.0, np.hypot(ref[..., 0, 0], ref[..., 1, 0]))
    moving = speed > tol
    accel = np.hypot(d2[..., 0], d2[..., 1]) > tol
    alpha = np.where(
        moving,
        np.arctan2(d1[..., 1], d1[..., 0]),
        np.where(accel, np.arctan2(d2[..., 1], d2[..., 0]), theta),
    )
    # ref may be shared by trials (broadcastable to the state's shape, not equal to it)
    sigma = np.zeros(()) if direction is None else np.asarray(direction, dtype=float)
    sense = np.where(sigma != 0, np.sign(sigma), np.where(np.cos(alpha - theta) >= 0, 1.0, -1.0))
    theta_r = np.where(sense < 0, _wrap(alpha + np.pi), alpha)
    c, s = np.cos(theta_r), np.sin(theta_r)
    v_r = np.where(moving, sense * speed, 0.0)
    u_r = d2[..., 0] * c + d2[..., 1] * s
    cross = d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]
    omega_r = np.where(moving, cross / np.where(moving, speed, 1.0) ** 2, 0.0)
    return theta_r, v_r, u_r, omega_r, moving


def posture_error(state, ref_xy, theta_r):
    """Kanayama's error posture: the reference pose in the robot's frame.

    ``e_x = cos(theta) dx + sin(theta) dy``, ``e_y = -sin(theta) dx + cos(theta) dy``,
    ``e_theta = wrap(theta_r - theta)`` with ``(dx, dy) = p_r - p``.

    Parameters
    ----------
    state : array_like, shape (..., >=3)
        ``[x, y, theta, ...]``.
    ref_xy : array_like, shape (..., 2)
        Reference position.
    theta_r : array_like, shape (...)

    Returns
    -------
    e_x, e_y, e_theta : ndarray, shape (...)
    """
    state = np.asarray(state, dtype=float)
    th = state[..., 2]
    c, s = np.cos(th), np.sin(th)
    dx = ref_xy[..., 0] - state[..., 0]
    dy = ref_xy[..., 1] - state[..., 1]
    return c * dx + s * dy, -s * dx + c * dy, _wrap(theta_r - th)


def matched_frequency(rho0, rho1) -> tuple[np.ndarray, np.ndarray]:
    """``(omega_n, zeta)`` of each robot's slower flat output.

    For each robot (last axis: the x and y outputs) the output whose error polynomial
    ``s^2 + rho1 s + rho0`` has the smaller decay rate ``-max Re(pole)``; its natural
    frequency ``sqrt(rho0)`` and damping ``rho1 / (2 sqrt(rho0))``
    (:class:`flatlab.tracking.Gains`).

    Parameters
    ----------
    rho0, rho1 : array_like, shape (..., 2)

    Returns
    -------
    omega_n, zeta : ndarray, shape (...)
    """
    r0 = np.atleast_1d(np.asarray(rho0, dtype=float))
    r1 = np.atleast_1d(np.asarray(rho1, dtype=float))
    disc = r1**2 / 4.0 - r0
    decay = np.where(disc >= 0, r1 / 2.0 - np.sqrt(np.maximum(disc, 0.0)), r1 / 2.0)
    k = np.argmin(decay, axis=-1)[..., None]
    w0 = np.take_along_axis(r0, k, -1)[..., 0]
    w1 = np.take_along_axis(r1, k, -1)[..., 0]
    return np.sqrt(w0), w1 / (2.0 * np.sqrt(w0))


# --- options --------------------------------------------------------------------------


#: Largest value of a law option unless its spec says otherwise: a rate of 1e6 1/s or a
#: length of 1e6 m is past any robot; beyond, products and squares of gains overflow.
MAX_OPTION = 1e6


def read_options(law: str, options: dict, spec: dict) -> dict:
    """Validate ``options`` against ``spec`` = ``{key: (description, lo, lo_closed[, hi])}``.

    Each value must be a finite number above ``lo`` (or equal to it when ``lo_closed``) and
    at most ``hi`` (default :data:`MAX_OPTION`).
    """
    out = {}
    for key, value in dict(options).items():
        if key not in spec:
            raise LawOptionError(
                key, f"law {law!r} takes no option {key!r} (accepted: {', '.join(spec)})"
            )
        desc, lo, lo_closed, *rest = spec[key]
        hi = rest[0] if rest else MAX_OPTION
        ok = (
            isinstance(value, int | float | np.integer | np.floating)
            and not isinstance(value, bool)
            and math.isfinite(value)
            and (value >= lo if lo_closed else value > lo)
            and value <= hi
        )
        if not ok:
            rng = f"[{lo:g}, {hi:g}]" if lo_closed else f"({lo:g}, {hi:g}]"
            raise LawOptionError(key, f"must be a number in {rng} ({desc}), got {value!r}")
        out[key] = float(value)
    return out


def law_options(name: str) -> dict[str, str]:
    """The options a registered law takes: ``{key: description}`` (empty for none).

    Parameters
    ----------
    name : str
        A registered law (:func:`flatlab.sim.parts.law_names`) or ``"desai"``.

    Returns
    -------
    dict of str to str
    """
    cls = DesaiLaw if name == "desai" else lookup("law", name)
    return {k: v[0] for k, v in getattr(cls, "OPTIONS", {}).items()}


def _per_robot(value, robots):
    value = np.asarray(value, dtype=float)
    if robots is None or value.ndim == 0:
        return value
    return value[robots]


def _limits(u_bar, omega, v, config: ControllerConfig, model: RobotParams):
    """Turn-rate clip (and, with wheel saturation, the wheels' limit); the clip flag."""
    if config.saturate_wheels:
        v_max = model.wheel_speed_max * model.r
        limit = np.minimum(config.omega_max, np.maximum(v_max - np.abs(v), 0.0) / model.b)
        hold = (np.abs(v) >= v_max) & (u_bar * np.sign(v) > 0)
        u_bar = np.where(hold, 0.0, u_bar)
    else:
        limit, hold = config.omega_max, False
    w = np.clip(omega, -limit, limit)
    return u_bar, w, (w != omega) | hold


class _OptionLaw:
    """Shared parts of the registered laws: validated options, limits, ``from_context``."""

    OPTIONS: dict = {}

    def __init__(self, ctx: LawContext) -> None:
        self.options = read_options(type(self).registered_name, ctx.options, self.OPTIONS)
        self.config, self.model = ctx.config, ctx.model

    @classmethod
    def from_context(cls, ctx: LawContext):
        """The law for the context's robots, gains and options.

        Parameters
        ----------
        ctx : LawContext

        Returns
        -------
        The law.
        """
        return cls(ctx)


class _SpeedLaw(_OptionLaw):
    """Shared parts of the laws that command a speed from the error posture.

    A subclass gives :meth:`_turn`, its longitudinal gain and turn-rate command; the
    speed command, the speed loop's feedforward along the error dynamics and the
    limits are common (see :class:`KanayamaLaw`).
    """

    #: The speed loop's options, shared by every such law (last in its ``OPTIONS``).
    SPEED_OPTIONS = {
        "kv": ("speed-loop gain k_v, 1/s", 0.0, False),
        "speed": ("reference speed the default gains are matched at, m/s", 0.0, False, 1e3),
    }

    def __init__(self, ctx: LawContext) -> None:
        super().__init__(ctx)
        self.omega_n, self.zeta = matched_frequency(ctx.rho0, ctx.rho1)
        self.speed = self.options.get("speed", DEFAULT_SPEED)
        self.kv = self.options.get("kv", SPEED_LOOP_RATIO * self.omega_n)

    def _turn(self, e_y, e_theta, v_r, omega_r, robots):
        """``(k_x, omega)``: the gain on ``e_x`` and the commanded turn rate."""
        raise NotImplementedError

    def __call__(self, state, ref, robots=None, direction=None, extra=None) -> LawOutput:
        if extra is not None:
            raise ValueError(
                f"law {type(self).registered_name!r} takes no flat-space term (integral action "
                "is for the flatness and dfl_qp laws)"
            )
        state = np.asarray(state, dtype=float)
        ref = np.asarray(ref, dtype=float)
        theta_r, v_r, u_r, w_r, _ = reference_posture(ref, state[..., 2], direction)
        ex, ey, eth = posture_error(state, ref[..., 0], theta_r)
        kx, omega = self._turn(ey, eth, v_r, w_r, robots)
        v = state[..., 3]
        v_cmd = v_r * np.cos(eth) + kx * ex
        dex = omega * ey - v + v_r * np.cos(eth)
        dv_ff = u_r * np.cos(eth) - v_r * np.sin(eth) * (w_r - omega) + kx * dex
        u_bar = dv_ff + _per_robot(self.kv, robots) * (v_cmd - v)
        u_bar, omega, clipped = _limits(u_bar, omega, v, self.config, self.model)
        u_bar, omega, clipped = np.broadcast_arrays(u_bar, omega, clipped)
        guarded = np.broadcast_to(np.abs(v_r) < self.config.v_floor, clipped.shape)
        return np.stack([u_bar, omega], -1), guarded, clipped


@register_law("kanayama")
class KanayamaLaw(_SpeedLaw):
    """Kanayama's posture-error tracking law, with a speed loop onto ``u_bar``.

    Kanayama, Kimura, Miyazaki and Noguchi, "A stable tracking control method for an
    autonomous mobile robot", Proc. IEEE ICRA 1990, pp. 384-389: with the error posture
    ``(e_x, e_y, e_theta)`` of :func:`posture_error` (the reference pose in the robot's
    frame) and the reference pose and velocities of :func:`reference_posture`::

        v_cmd = v_r cos(e_theta) + k_x e_x
        omega = omega_r + v_r k_y e_y + |v_r| k_theta sin(e_theta)

    (for ``v_r >= 0`` exactly Kanayama's ``omega_r + v_r (k_y e_y + k_theta sin e_theta)``;
    the ``|v_r|`` keeps the heading term damping on reversed legs, where the original
    form's linearisation ``e_y'' + v_r k_theta e_y' + v_r^2 k_y e_y = 0`` is unstable for
    ``v_r < 0`` -- the same sign rule as the linearised law's ``k_2``)

    Along the unicycle the error obeys ``e_x' = omega e_y - v + v_r cos e_theta``,
    ``e_y' = -omega e_x + v_r sin e_theta``, ``e_theta' = omega_r - omega`` (checked with
    sympy in ``tests/test_laws.py``), so the speed loop's feedforward is exact::

        dv_cmd/dt = u_r cos e_theta - v_r sin(e_theta) (omega_r - omega) + k_x e_x'
        u_bar = dv_cmd/dt + k_v (v_cmd - v)

    Kanayama et al. prove asymptotic stability for ``k_x, k_y, k_theta > 0`` when
    ``v_r > 0`` (a Lyapunov function); the lateral and heading corrections scale with
    ``v_r`` and vanish at rest. ``guarded`` flags ``|v_r| < v_floor`` (the reference at
    or near rest: no lateral correction); ``omega`` is clipped as in
    :class:`~flatlab.tracking.ControllerConfig`.

    Options (``ctx.options``, ``[controller.kanayama]``; defaults matched to the
    flatness gains at ``speed``, see the module docstring):

    - ``kx`` (1/s): ``2 zeta omega_n``;
    - ``ky`` (1/m^2): ``omega_n^2 / speed^2``;
    - ``ktheta`` (1/m): ``2 zeta omega_n / speed``;
    - ``kv`` (1/s): ``4 omega_n``;
    - ``speed`` (m/s): the matching speed (:data:`DEFAULT_SPEED`).

    Parameters
    ----------
    ctx : LawContext
    """

    OPTIONS = {
        "kx": ("longitudinal gain k_x, 1/s", 0.0, False),
        "ky": ("lateral gain k_y, 1/m^2", 0.0, False),
        "ktheta": ("heading gain k_theta, 1/m", 0.0, False),
        **_SpeedLaw.SPEED_OPTIONS,
    }

    def __init__(self, ctx: LawContext) -> None:
        super().__init__(ctx)
        wn, z, V = self.omega_n, self.zeta, self.speed
        self.kx = self.options.get("kx", 2.0 * z * wn)
        self.ky = self.options.get("ky", wn**2 / V**2)
        self.ktheta = self.options.get("ktheta", 2.0 * z * wn / V)

    def _turn(self, e_y, e_theta, v_r, omega_r, robots):
        kx, ky, kt = (_per_robot(k, robots) for k in (self.kx, self.ky, self.ktheta))
        return kx, omega_r + v_r * ky * e_y + np.abs(v_r) * kt * np.sin(e_theta)


@register_law("linearized")
class LinearizedLaw(_SpeedLaw):
    """The approximate-linearisation (linear time-varying) tracking law.

    De Luca, Oriolo and Vendittelli, "Control of wheeled mobile robots: an experimental
    overview", in *RAMSETE*, LNCIS 270, Springer 2001, Sect. 4.1 (after Samson and
    Ait-Abderrahim, ICRA 1991): the error posture of :func:`posture_error`,
    ``e = (e_1, e_2, e_3)``, linearised about the reference, obeys::

        e' = [[0, omega_r, 0], [-omega_r, 0, v_r], [0, 0, 0]] e + [[1, 0], [0, 0], [0, 1]] w

    with ``w_1 = v_r cos e_3 - v`` and ``w_2 = omega_r - omega``. The linear feedback
    ``w_1 = -k_1 e_1``, ``w_2 = -k_2 e_2 - k_3 e_3`` with the gain schedule::

        a = sqrt(omega_r^2 + g v_r^2),   k_1 = k_3 = 2 zeta a,   k_2 = g v_r

    places the poles of the frozen (constant ``v_r``, ``omega_r``) linear system at
    ``-2 zeta a`` and the roots of ``s^2 + 2 zeta a s + a^2`` (checked with sympy in
    ``tests/test_laws.py``); it is the common form of ``k_2 = (a^2 - omega_r^2) / v_r``
    that stays bounded at ``v_r = 0`` (DLOV 2001, eq. for ``k_2 = b |v_d|``, with the sign
    of ``v_r`` for reversing). So::

        v_cmd = v_r cos e_3 + k_1 e_1,   omega = omega_r + k_2 e_2 + k_3 e_3

    and the speed loop ``u_bar = dv_cmd/dt + k_v (v_cmd - v)`` with
    ``dv_cmd/dt = u_r cos e_3 - v_r sin(e_3) (omega_r - omega) + k_1 e_1'`` (the
    derivative of the schedule ``k_1' e_1`` is left out: it needs the reference's jerk,
    and vanishes with ``e_1``). The law is local (valid near the reference) and every
    gain vanishes when the reference rests: after the plan ends it no longer corrects.
    ``guarded`` flags ``|v_r| < v_floor``.

    Options (``[controller.linearized]``):

    - ``zeta`` (1): the damping of the flatness gains' slower output;
    - ``g`` (1/m^2): ``omega_n^2 / speed^2`` (so that ``a = omega_n`` at ``speed``);
    - ``kv``, ``speed``: as for :class:`KanayamaLaw`.

    Parameters
    ----------
    ctx : LawContext
        The robots' flatness gains (for the defaults), limits and these options.
    """

    OPTIONS = {
        "zeta": ("damping zeta of the frozen linear error dynamics", 0.0, False),
        "g": ("gain-schedule constant g in a = sqrt(omega_r^2 + g v_r^2), 1/m^2", 0.0, False),
        **_SpeedLaw.SPEED_OPTIONS,
    }

    def __init__(self, ctx: LawContext) -> None:
        super().__init__(ctx)
        self.zeta = self.options.get("zeta", self.zeta)
        self.g = self.options.get("g", self.omega_n**2 / self.speed**2)

    def gains(self, v_r, omega_r, robots=None):
        """``(k_1, k_2, k_3)`` of the schedule at reference ``v_r``, ``omega_r``.

        Parameters
        ----------
        v_r, omega_r : array_like, shape (...)
        robots : index, optional

        Returns
        -------
        k1, k2, k3 : ndarray, shape (...)
        """
        g, z = _per_robot(self.g, robots), _per_robot(self.zeta, robots)
        a = np.sqrt(omega_r**2 + g * v_r**2)
        return 2.0 * z * a, g * v_r, 2.0 * z * a

    def _turn(self, e_y, e_theta, v_r, omega_r, robots):
        k1, k2, k3 = self.gains(v_r, omega_r, robots)
        return k1, omega_r + k2 * e_y + k3 * e_theta


@register_law("dfl_qp")
class DflQpLaw(_OptionLaw):
    """Dynamic feedback linearisation relaxed into a QP with a slack: defined at ``v = 0``.

    After the idea of Tariq, Ali and Akhtar, "A Relaxed Quadratic-Program-based
    Framework for Trajectory Tracking of Unicycle Robots with Singularity Avoidance",
    IEEE CCTA 2026 (relax the exact inversion of the dynamic-extension decoupling matrix
    into a quadratic program with a slack variable, so that the law stays defined where
    that matrix is singular). **This is flatlab's own formulation of that idea**, not a
    transcription of the paper. With the flatness law's flat-space input
    ``delta = F_d'' + rho1 e' + rho0 e`` (eq. 27) and ``e_theta``, ``e_perp`` the
    robot's heading and its normal, it solves at every evaluation, per robot::

        minimise over (u_bar, omega, s):  |s|^2 + eps (omega - omega_r)^2
        subject to  u_bar e_theta + v omega e_perp + s = delta       (eq. 20 with slack)
                    |omega| <= omega_bar

    ``s`` (m/s^2) is the part of ``delta`` left unrealised, ``eps = v_eps^2``
    ((m/s)^2) prices a turn rate away from the reference's ``omega_r``
    (:func:`reference_posture`), ``omega_bar`` is ``omega_max`` (and the wheels' room
    ``(v_max - |v|) / b`` with wheel saturation). The objective is separable: the
    component along the heading is met exactly, ``u_bar = delta . e_theta``, and the
    normal one is a one-dimensional convex quadratic, so the box-constrained minimiser is
    the clipped stationary point (closed form, vectorised over robots and trials)::

        omega = clip((v (delta . e_perp) + eps omega_r) / (v^2 + eps), -omega_bar, omega_bar)

    The determinant of the relaxed problem is ``v^2 + eps > 0``: no singularity at
    ``v = 0``, where ``omega = omega_r``. For ``v^2 >> eps`` it is the exact inversion
    (eq. 28) and the flat errors obey eq. (29) up to the slack
    ``s_perp = eps (delta_perp - v omega_r) / (v^2 + eps)``; on the reference
    (``delta_perp = v_r omega_r``, ``v = v_r``) the slack is 0 and the inputs are the
    feedforward for every ``eps``. The start-up guard
    :func:`flatlab.tracking.direction_guard` acts near rest as in the flatness law.
    ``guarded`` flags ``|v| < v_eps`` (the slack carries a noticeable share);
    ``extra`` (integral action) is added to ``delta``.

    Options (``[controller.dfl_qp]``): ``v_eps`` (m/s, default 0.02). The PD gains are
    the robot's flatness gains.

    Parameters
    ----------
    ctx : LawContext
    """

    # v_eps^2 must neither underflow nor overflow: the bounds of controller.v_floor
    OPTIONS = {"v_eps": ("slack price speed v_eps (eps = v_eps^2), m/s", 1e-6, True, 1e3)}

    def __init__(self, ctx: LawContext) -> None:
        super().__init__(ctx)
        self.rho0 = np.asarray(ctx.rho0, dtype=float)
        self.rho1 = np.asarray(ctx.rho1, dtype=float)
        self.v_eps = self.options.get("v_eps", 0.02)

    def __call__(self, state, ref, robots=None, direction=None, extra=None) -> LawOutput:
        state = np.asarray(state, dtype=float)
        ref = np.asarray(ref, dtype=float)
        r0, r1 = (
            (self.rho0, self.rho1)
            if robots is None or self.rho0.ndim == 1
            else (self.rho0[robots], self.rho1[robots])
        )
        th, v = state[..., 2], state[..., 3]
        c, s = np.cos(th), np.sin(th)
        actual = np.stack([state[..., :2], np.stack([v * c, v * s], -1)], -1)
        delta = flat_feedback(ref, actual, r0, r1)
        if extra is not None:
            delta = delta + extra
        _, _, _, w_r, _ = reference_posture(ref, th, direction)
        eps = self.v_eps**2
        u_bar = delta[..., 0] * c + delta[..., 1] * s
        perp = delta[..., 1] * c - delta[..., 0] * s
        omega = (v * perp + eps * w_r) / (v * v + eps)
        if direction is not None and self.config.keep_direction:
            u_bar, omega = direction_guard(u_bar, perp, omega, v, direction, self.config)
        u_bar, w, clipped = _limits(u_bar, omega, v, self.config, self.model)
        return np.stack([u_bar, w], -1), np.abs(v) < self.v_eps, clipped


class DesaiLaw:
    """Desai, Ostrowski and Kumar's l-psi formation controller for followers.

    Desai, Ostrowski and Kumar, "Controlling formations of multiple mobile robots",
    Proc. IEEE ICRA 1998, pp. 2864-2869, and "Modeling and control of formations of
    nonholonomic mobile robots", IEEE Trans. Robotics and Automation 17(6), 2001,
    pp. 905-908 (the l-psi controller). A follower regulates the separation ``l`` and
    bearing ``psi`` of its *off-axis point* ``q = p + d e(theta)`` (``d`` ahead of the
    axle, where the unicycle is feedback linearisable with ``(v, omega)``) to its
    parent, measured in flatlab's slot convention
    ``q = p_parent - l (cos(psi + theta_parent), sin(psi + theta_parent))``, to
    first-order dynamics ``l' = a_1 (l_d - l)``, ``psi' = a_2 (psi_d - psi)``. Solved in
    vector form (instead of the paper's scalar equations; that the commands give exactly these
    ``l'`` and ``psi'`` is checked by finite differences in ``tests/test_laws.py``)
    with ``r = p_parent - q = l u``, ``u = (cos, sin)(psi + theta_parent)``::

        r'_d = a_1 (l_d - l) u + l (a_2 wrap(psi_d - psi) + omega_parent) u_perp
        q'   = v_parent e(theta_parent) - r'_d
        v_cmd = q' . e(theta),   omega = (q' . e_perp(theta)) / d

    The parent's speed and turn rate are measured (its state; on the kinematic plant its
    turn rate is its commanded one). ``(l_d, psi_d)`` place ``q`` so that the *axle
    midpoint* sits on flatlab's slot ``(l_ref, phi_ref)`` when the follower heads as its
    parent: ``(l_d cos psi_d, l_d sin psi_d) = l_ref (cos phi_ref, sin phi_ref) - (d, 0)``;
    where the headings differ (turning) the midpoint is off its slot by up to
    ``d |theta - theta_parent|``. The speed loop ``u_bar = dv_cmd/dt + k_v (v_cmd - v)``
    has the parent's acceleration as feedforward,
    ``dv_cmd/dt ~ u_parent cos(theta_parent - theta)`` (exact in formation on a straight
    line), or with ``exact_ff = 1`` the derivative of ``v_cmd`` along the two loops::

        dv_cmd/dt = q'' . e(theta) + d omega^2
        q''  = u_p e(theta_p) + v_p omega_p e_perp(theta_p) - r''_d
        r''_d = (-a_1 R - l W^2) u + (2 R W - l a_2 P) u_perp

    with ``R = a_1 (l_d - l)``, ``P = a_2 wrap(psi_d - psi)``, ``W = P + omega_p`` and the
    parent's turn-rate derivative (not measured) taken as 0: exact whenever the parent turns
    at a constant rate. Followers only; the leader keeps its tracking law. No ``v = 0`` singularity:
    the decoupling matrix has determinant ``d``; ``guarded`` is never set.

    Options (``[controller.desai]``; defaults matched to the flatness gains):

    - ``a1``, ``a2`` (1/s): ``omega_n`` of the follower's flatness gains;
    - ``d`` (m): off-axis distance, 0.1;
    - ``kv`` (1/s): ``4 omega_n``;
    - ``exact_ff``: 0 (the parent's acceleration) or 1 (exact, above); default 0.

    The law regulates the off-axis point, so where the follower's heading differs from its
    parent's (a turning formation) its axle midpoint sits ``2 d sin(|theta - theta_p| / 2)``
    from the slot even with ``l = l_d``, ``psi = psi_d``.

    Parameters
    ----------
    ctx : LawContext
        Gains of every robot (the leader's are unused), options, limits.
    distance, bearing : array_like, shape (robots,)
        Each robot's slot ``l_ref``, ``phi_ref`` (the leader's are unused).
    """

    OPTIONS = {
        "a1": ("separation-loop rate a_1, 1/s", 0.0, False),
        "a2": ("bearing-loop rate a_2, 1/s", 0.0, False),
        "d": ("off-axis point distance d ahead of the axle, m", 0.0, False),
        "kv": ("speed-loop gain k_v, 1/s", 0.0, False),
        "exact_ff": ("speed-loop feedforward: 0 the parent's acceleration, 1 exact", 0.0, True),
    }
    registered_name = "desai"

    def __init__(self, ctx: LawContext, distance, bearing) -> None:
        self.options = read_options("desai", ctx.options, self.OPTIONS)
        self.config, self.model = ctx.config, ctx.model
        wn, _ = matched_frequency(ctx.rho0, ctx.rho1)
        self.a1 = self.options.get("a1", wn)
        self.a2 = self.options.get("a2", wn)
        self.d = self.options.get("d", 0.1)
        self.kv = self.options.get("kv", SPEED_LOOP_RATIO * wn)
        self.exact_ff = self.options.get("exact_ff", 0.0)
        if self.exact_ff not in (0.0, 1.0):
            raise LawOptionError("exact_ff", f"must be 0 or 1, got {self.exact_ff!r}")
        dist = np.nan_to_num(np.asarray(distance, dtype=float))
        bear = np.nan_to_num(np.asarray(bearing, dtype=float))
        wx, wy = dist * np.cos(bear) - self.d, dist * np.sin(bear)
        self.l_d, self.psi_d = np.hypot(wx, wy), np.arctan2(wy, wx)

    def separation(self, follower, parent):
        """Measured ``(l, psi)`` of the follower's off-axis point to its parent.

        Parameters
        ----------
        follower, parent : array_like, shape (..., >=3)
            ``[x, y, theta, ...]``.

        Returns
        -------
        l, psi : ndarray, shape (...)
        """
        follower = np.asarray(follower, dtype=float)
        parent = np.asarray(parent, dtype=float)
        th = follower[..., 2]
        rx = parent[..., 0] - follower[..., 0] - self.d * np.cos(th)
        ry = parent[..., 1] - follower[..., 1] - self.d * np.sin(th)
        return np.hypot(rx, ry), _wrap(np.arctan2(ry, rx) - parent[..., 2])

    def commands(self, follower, parent, parent_inputs, robots=None):
        """The speed loop's ``v_cmd``, its feedforward ``dv_cmd/dt`` and ``omega``.

        Parameters are those of :meth:`__call__`.

        Returns
        -------
        v_cmd, dv_cmd, omega : ndarray, shape (..., n)
            m/s, m/s^2 (the option ``exact_ff`` chooses which), rad/s.
        """
        follower = np.asarray(follower, dtype=float)
        parent = np.asarray(parent, dtype=float)
        pin = np.asarray(parent_inputs, dtype=float)
        th = follower[..., 2]
        thp, vp = parent[..., 2], parent[..., 3]
        wp = parent[..., 4] if parent.shape[-1] > 4 else pin[..., 1]
        sep, psi = self.separation(follower, parent)
        a1, a2, l_d, psi_d = (
            _per_robot(k, robots) for k in (self.a1, self.a2, self.l_d, self.psi_d)
        )
        ang = psi + thp
        ux, uy = np.cos(ang), np.sin(ang)
        radial = a1 * (l_d - sep)
        tangential = sep * (a2 * _wrap(psi_d - psi) + wp)
        qx = vp * np.cos(thp) - (radial * ux - tangential * uy)
        qy = vp * np.sin(thp) - (radial * uy + tangential * ux)
        c, s = np.cos(th), np.sin(th)
        v_cmd = qx * c + qy * s
        omega = (qy * c - qx * s) / self.d
        up = pin[..., 0]
        if not self.exact_ff:
            return v_cmd, up * np.cos(thp - th), omega
        # exact dv_cmd/dt along the loops l' = a1 (l_d - l), psi' = a2 wrap(psi_d - psi):
        # d/dt (q' . e(theta)) = q'' . e(theta) + d omega^2 (q' . e_perp = d omega), with
        # q'' = u_p e(theta_p) + v_p omega_p e_perp(theta_p) - r''_d and
        # r''_d = (-a1 R - l W^2) u + (2 R W - l a2 P) u_perp  (R = l', P = psi', W = P + omega_p;
        # the parent's turn-rate derivative is not measured and taken as 0)
        P = a2 * _wrap(psi_d - psi)
        W = P + wp
        along = -a1 * radial - sep * W**2
        across = 2.0 * radial * W - sep * a2 * P
        qdx = up * np.cos(thp) - vp * wp * np.sin(thp) - (along * ux - across * uy)
        qdy = up * np.sin(thp) + vp * wp * np.cos(thp) - (along * uy + across * ux)
        return v_cmd, qdx * c + qdy * s + self.d * omega**2, omega

    def __call__(self, follower, parent, parent_inputs, robots=None) -> LawOutput:
        """``[u_bar, omega]`` of the followers ``robots`` from their parents' measurements.

        Parameters
        ----------
        follower : array_like, shape (..., n, >=4)
            The followers' ``[x, y, theta, v, ...]``.
        parent : array_like, shape (..., n, >=4)
            Their parents' measured ``[x, y, theta, v, (omega)]``.
        parent_inputs : array_like, shape (..., n, 2)
            The parents' ``[u_bar, omega]`` commands this instant.
        robots : index, optional
            The followers' indices (per-robot slots and gains).

        Returns
        -------
        inputs, guarded, clipped
            As :data:`flatlab.sim.parts.LawOutput`.
        """
        v = np.asarray(follower, dtype=float)[..., 3]
        v_cmd, dv_cmd, omega = self.commands(follower, parent, parent_inputs, robots)
        u_bar = dv_cmd + _per_robot(self.kv, robots) * (v_cmd - v)
        u_bar, omega, clipped = _limits(u_bar, omega, v, self.config, self.model)
        return np.stack([u_bar, omega], -1), np.zeros(np.shape(v), dtype=bool), clipped


# --- building laws for a scenario or a formation --------------------------------------


def _context(
    formation,
    config: ControllerConfig | None,
    model: RobotParams | None,
    options: dict | None,
    speed: float | None = None,
) -> LawContext:
    """The formation's law context; defaults for ``config``/``model``, ``speed`` if given."""
    config = ControllerConfig(v_floor=formation.v_floor) if config is None else config
    model = RobotParams() if model is None else model
    opts = dict(options or {})
    if speed is not None and "speed" not in opts:
        opts["speed"] = float(speed)
    return LawContext(formation.rho0, formation.rho1, config, model, opts, formation.names)


def peak_speed(formation, samples: int = 2001) -> float:
    """The leader's peak planned speed ``max |F_d'|``, m/s (on ``samples`` times).

    Parameters
    ----------
    formation : flatlab.formation.Formation
    samples : int

    Returns
    -------
    float
    """
    tr = formation.trajectory
    t = np.linspace(tr.t0, tr.tf, samples)
    d1 = tr.flag(t, 1)[..., 1]
    return float(np.max(np.hypot(d1[..., 0], d1[..., 1])))


def formation_law(
    name: str,
    formation,
    config: ControllerConfig | None = None,
    model: RobotParams | None = None,
    options: dict | None = None,
):
    """The law ``name`` for a formation's robots, matched at the leader's peak speed.

    Parameters
    ----------
    name : str
        A registered law (:func:`flatlab.sim.parts.law_names`).
    formation : flatlab.formation.Formation
    config : ControllerConfig, optional
        Default ``ControllerConfig(v_floor=formation.v_floor)``.
    model : RobotParams, optional
    options : dict, optional
        The law's options; ``speed`` defaults to :func:`peak_speed`.

    Returns
    -------
    TrackingLaw or None
        ``None`` for ``"flatness"`` without options (the simulators' default, which may
        use the fused kernel).
    """
    if name == "flatness" and not options:
        return None
    takes = "speed" in getattr(lookup("law", name), "OPTIONS", {})
    speed = peak_speed(formation) if takes else None
    return make_law(name, _context(formation, config, model, options, speed))


def formation_follower_law(name: str, formation, config=None, model=None, options=None):
    """The follower law ``name`` (``"slot"``: ``None``, ``"desai"``: :class:`DesaiLaw`).

    Parameters
    ----------
    name : {"slot", "desai"}
    formation : flatlab.formation.Formation
    config, model : optional
        As :func:`formation_law`.
    options : dict, optional
        Desai's options.

    Returns
    -------
    DesaiLaw or None
    """
    if name not in FOLLOWER_LAWS:
        raise ValueError(f"follower_law must be one of {FOLLOWER_LAWS}, got {name!r}")
    if name == "slot":
        if options:
            raise ValueError("follower_law 'slot' takes no options")
        return None
    if formation.bearing_frame != "leader":
        raise ValueError(
            "follower_law 'desai' measures the bearing in the parent's frame: "
            "it needs bearing_frame = 'leader'"
        )
    ctx = _context(formation, config, model, options)
    return DesaiLaw(ctx, formation.distances, formation.bearings)


def scenario_law(sc, formation, config: ControllerConfig):
    """The tracking law a scenario's ``[controller]`` names (``None``: the default).

    Parameters
    ----------
    sc : flatlab.scenario.Scenario
    formation : flatlab.formation.Formation
    config : ControllerConfig

    Returns
    -------
    TrackingLaw or None
    """
    c = sc.controller
    return formation_law(c.law, formation, config, sc.robot, dict(c.law_options))


def scenario_follower_law(sc, formation, config: ControllerConfig):
    """The follower law a scenario's ``[formation] follower_law`` names (``None``: slots).

    Parameters
    ----------
    sc, formation, config
        As :func:`scenario_law`.

    Returns
    -------
    DesaiLaw or None
    """
    return formation_follower_law(
        sc.formation.follower_law, formation, config, sc.robot, dict(sc.controller.desai_options)
    )
