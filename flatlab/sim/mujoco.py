"""A contact-physics plant: the robots as MuJoCo rigid bodies on a ground plane.

flatlab's own dynamic plant (:class:`flatlab.robust.DynamicPlant`) integrates the same
equations the controller was designed from. This module builds, from
:class:`~flatlab.params.RobotParams`, a MuJoCo model (MJCF) of every robot of a run --
a chassis on a free joint, two hinge wheels that touch the ground through frictional
contacts, a passive caster -- and steps it under the law's wheel torques, so the
formation loop closes through wheel-ground contact: slip, normal-load transfer, the
caster's drag and the soft contact model are whatever MuJoCo makes of them.

The robot (body frame: origin at the axle midpoint at axle height, x forward, z up)
--------------------------------------------------------------------------------
- **chassis**: mass ``m - 2 m_w - m_caster`` with its centre of mass placed so that the
  whole robot's centre of mass lies ``d`` ahead of the axle, and its yaw inertia chosen so
  that the whole robot's yaw inertia about that centre of mass is ``I``
  (:func:`robot_inertia` checks it on the compiled model); its geometry is a round
  bumper (a vertical cylinder around the wheels), which touches other robots only with
  ``collisions = True``;
- **wheels**: of radius ``r`` (per wheel, radius errors included) at ``y = -b`` (right)
  and ``y = +b`` (left) on hinges about the body's y axis (positive = rolling forward),
  mass ``wheel_mass`` each, with the inertia of a disc of width ``0.4 r``; the tyre's
  contact geometry is a sphere of the wheel's radius (a rounded tread touching the ground
  in one point; a flat cylinder would scrub across its width in every turn and resist
  it), with the ``friction`` of the options; the hinges carry flatlab's
  wheel friction: ``viscous`` as joint damping, ``coulomb`` as MuJoCo's dry joint
  friction (``frictionloss``);
- **caster**: ahead of the centre of mass (so the robot stands on three points), either
  a ``"ball"`` (a small sphere on a ball joint that rolls in every direction, with the
  ground's contact friction) or a ``"slider"`` (a frictionless sphere fixed to the chassis);
- **motors**: one torque actuator per wheel, ``ctrlrange = +-torque_max``.

MuJoCo runs with the implicit-fast integrator and elliptic friction cones (``impratio =
10``, which keeps gripping tyres from creeping). A wheel pushed beyond its grip
(:func:`traction_torque`, :func:`slip_torque`) spins; the encoders then report speeds the
robot does not have, and a run that MuJoCo finds unstable raises ``FloatingPointError``
(a diverged run for ``flatlab simulate``).

Everything of flatlab's torque model is there except what contact adds: the wheels' own
spin inertia (``m_w r^2 / 2`` each; flatlab's wheels are massless), the caster, and the
contact's compliance and slip. Notebook 15 measures each difference.

All robots of all trials are one model; robots of different trials overlap in space but
never touch (bumper contacts exist only as explicit pairs within a trial, and wheels
only touch the ground). MuJoCo is an optional dependency: ``pip install
'flatlab[mujoco]'``. Importing this module does not need it; building a plant does.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass, field, fields

import numpy as np

from ..params import RobotParams
from .parts import register_plant
from .sampled import MonteCarloResult, RobustSetup, sampled_sweep

__all__ = [
    "CASTERS",
    "MIN_TIMESTEP",
    "MAX_SUBSTEPS",
    "MujocoOptions",
    "MujocoSetup",
    "MujocoPlant",
    "MujocoUnavailable",
    "require_mujoco",
    "traction_torque",
    "slip_torque",
    "robot_mjcf",
    "robot_inertia",
    "open_loop",
    "wheel_slip",
    "monte_carlo_mujoco",
    "on_both_plants",
]

#: Accepted values of ``MujocoOptions.caster``.
CASTERS: tuple[str, ...] = ("ball", "slider")
#: Time the robots settle onto their wheels (zero torque) before the run starts, s.
SETTLE_TIME = 0.2
#: Smallest accepted ``[plant.mujoco] timestep``, s: a hundred times below the default, and
#: still 20,000 MuJoCo steps to settle the robots (:data:`SETTLE_TIME`).
MIN_TIMESTEP = 1e-5
#: Most MuJoCo steps in one control period ``dt`` (``dt / timestep``): the default is 10.
MAX_SUBSTEPS = 1000
#: MuJoCo steps per call into MuJoCo: Python handles signals (Ctrl-C, SIGTERM) between calls,
#: so a run stops within this many steps of one.
STEP_CHUNK = 50

_EXTRA_HINT = (
    "the MuJoCo plant needs the optional dependency 'mujoco': install it with "
    "pip install 'flatlab[mujoco]' (or pip install 'mujoco>=3')"
)


class MujocoUnavailable(ImportError):
    """MuJoCo is not installed; the message names the extra that installs it.

    Parameters
    ----------
    *args
        As for :class:`ImportError`; in flatlab one argument, the message.
    **kwargs
        As for :class:`ImportError` (none are used).
    """


def require_mujoco():
    """The ``mujoco`` module, or :class:`MujocoUnavailable` naming the extra.

    Returns
    -------
    module
    """
    try:
        import mujoco
    except ImportError as err:
        raise MujocoUnavailable(_EXTRA_HINT) from err
    return mujoco


def _number(key, value, lo, hi=math.inf, lo_open=True, unit=""):
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError(f"{key}: must be a number{unit and ' in ' + unit}, got {value!r}")
    x = float(value)
    ok = math.isfinite(x) and (x > lo if lo_open else x >= lo) and x <= hi
    if not ok:
        interval = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{']' if hi < math.inf else ')'}"
        raise ValueError(
            f"{key}: must be a finite number in {interval}"
            f"{' ' + unit if unit else ''}, got {value!r}"
        )
    return x


@dataclass(frozen=True)
class MujocoOptions:
    """How the robots are modelled in MuJoCo (``[plant.mujoco]`` in a scenario).

    Parameters
    ----------
    timestep : float, default 0.001
        MuJoCo's integration step, s, in [:data:`MIN_TIMESTEP`, 0.01]; the control period
        (the scenario's ``dt``) must be a whole number of steps, at most
        :data:`MAX_SUBSTEPS` of them.
    friction : (float, float, float), default (1.0, 0.0, 0.0)
        Wheel-ground contact friction ``[sliding, torsional, rolling]``: the sliding
        coefficient (dimensionless) in (0, 10], torsional and rolling (m) in [0, 1].
        MuJoCo uses the torsional term only when it is > 0 and the rolling term only
        when it is > 0 (contact dimension 3, 4 or 6).
    caster : {"ball", "slider"}, default "ball"
        The passive third support.
    collisions : bool, default False
        Whether robots of one trial push each other (bumper contacts). Either way,
        overlapping bumpers are counted (:attr:`MujocoPlant.collisions`).
    wheel_mass : float, default 0.1
        Mass of each wheel, kg, in (0, inf); the chassis gets the rest of ``m``.

    Raises
    ------
    ValueError
        Naming the field (``plant.mujoco.<field>: ...``) and the accepted range.
    """

    timestep: float = 0.001
    friction: tuple[float, float, float] = (1.0, 0.0, 0.0)
    caster: str = "ball"
    collisions: bool = False
    wheel_mass: float = 0.1

    def __post_init__(self) -> None:
        key = "plant.mujoco."
        object.__setattr__(
            self,
            "timestep",
            _number(key + "timestep", self.timestep, MIN_TIMESTEP, 0.01, lo_open=False, unit="s"),
        )
        fr = self.friction
        if isinstance(fr, str | bytes) or not hasattr(fr, "__len__") or len(fr) != 3:
            raise ValueError(
                f"{key}friction: must be an array of 3 numbers [sliding, "
                f"torsional, rolling], got {fr!r}"
            )
        fr = (
            _number(key + "friction[0]", fr[0], 0.0, 10.0, unit="(sliding coefficient)"),
            _number(key + "friction[1]", fr[1], 0.0, 1.0, lo_open=False, unit="m (torsional)"),
            _number(key + "friction[2]", fr[2], 0.0, 1.0, lo_open=False, unit="m (rolling)"),
        )
        object.__setattr__(self, "friction", fr)
        if self.caster not in CASTERS:
            raise ValueError(
                f"{key}caster: must be one of {', '.join(map(repr, CASTERS))}, got {self.caster!r}"
            )
        if not isinstance(self.collisions, bool | np.bool_):
            raise ValueError(f"{key}collisions: must be a boolean, got {self.collisions!r}")
        object.__setattr__(self, "collisions", bool(self.collisions))
        object.__setattr__(
            self, "wheel_mass", _number(key + "wheel_mass", self.wheel_mass, 0.0, unit="kg")
        )

    @property
    def condim(self) -> int:
        """MuJoCo's contact dimension for these friction terms (3, 4 or 6)."""
        return 6 if self.friction[2] > 0 else 4 if self.friction[1] > 0 else 3

    def substeps(self, h: float) -> int:
        """Whole MuJoCo steps in a control period ``h`` (at least 1)."""
        return max(1, int(round(h / self.timestep)))


@dataclass(frozen=True)
class MujocoSetup(RobustSetup):
    """A :class:`~flatlab.robust.RobustSetup` with the MuJoCo model's options.

    Parameters
    ----------
    formation, nominal, true, uncertainty, pose_noise, delay, actuation
        As in :class:`~flatlab.robust.RobustSetup`.
    omega_bandwidth, wheel_pi, integral, config, dt, duration, tolerance, estimation
        As in :class:`~flatlab.robust.RobustSetup`.
    mujoco : MujocoOptions
        How the robots are modelled.
    """

    mujoco: MujocoOptions = field(default_factory=MujocoOptions)

    @classmethod
    def from_setup(cls, setup: RobustSetup, mujoco: MujocoOptions | None = None) -> MujocoSetup:
        """``setup`` with MuJoCo options added.

        Parameters
        ----------
        setup : RobustSetup
        mujoco : MujocoOptions, optional

        Returns
        -------
        MujocoSetup
        """
        base = {f.name: getattr(setup, f.name) for f in fields(RobustSetup)}
        return cls(**base, mujoco=MujocoOptions() if mujoco is None else mujoco)


# --- the model -----------------------------------------------------------------------------


def _f(x) -> str:
    return " ".join(f"{float(v):.12g}" for v in np.atleast_1d(x))


@dataclass(frozen=True)
class _Layout:
    """Masses and positions of one robot's parts (body frame), from its parameters."""

    m_chassis: float
    x_chassis: float
    izz_chassis: float
    m_wheel: float
    width: float
    x_caster: float
    r_caster: float
    m_caster: float
    bumper: float


def _layout(p: dict, radii, opt: MujocoOptions, name: str) -> _Layout:
    """Place the chassis so that the whole robot has mass m, CoM offset d, yaw inertia I."""
    m, d, b, inertia = p["m"], p["d"], p["b"], p["I"]
    r = float(np.mean(radii))
    mw = opt.wheel_mass
    width = 0.4 * r
    rc = 0.4 * r
    xc = max(b, d + 0.5 * b)  # ahead of the centre of mass: a stable tripod (traction_torque)
    mc = 0.5 * mw if opt.caster == "ball" else 0.0
    m_ch = m - 2 * mw - mc
    if m_ch <= 0.05 * m:
        raise ValueError(
            f"plant.mujoco.wheel_mass: {mw:g} kg per wheel leaves the chassis of "
            f"{name} {m_ch:.3g} kg of m = {m:g} kg; accepted: wheel_mass < "
            f"{0.95 * m / 2.5:.3g} kg"
        )
    x_ch = (m * d - mc * xc) / m_ch
    izz_w = [mw * (3 * ri**2 + width**2) / 12 for ri in radii]
    izz_c = 0.4 * mc * rc**2
    rest = m_ch * (x_ch - d) ** 2 + sum(izz_w) + 2 * mw * (d**2 + b**2) + izz_c + mc * (xc - d) ** 2
    izz = inertia - rest
    if izz <= 1e-3 * inertia:
        raise ValueError(
            f"plant.mujoco.wheel_mass: wheels of {mw:g} kg at +-b = {b:g} m carry "
            f"a yaw inertia of {rest:.3g} kg m^2, above I = {inertia:g} kg m^2 of "
            f"{name}; use lighter wheels"
        )
    return _Layout(m_ch, x_ch, izz, mw, width, xc, rc, mc, b + 0.5 * width + 0.02)


def _robot_xml(k: int, p: dict, radii, opt: MujocoOptions, pose, name: str) -> str:
    L = _layout(p, radii, opt, name)
    r = float(np.mean(radii))
    x, y, th = pose
    fr = _f(opt.friction)
    wheel = f'contype="2" conaffinity="1" condim="{opt.condim}" friction="{fr}"'
    damp, fl = p["viscous"], p["coulomb"]
    # a disc-like chassis: roll and pitch inertia 0.6 of its yaw inertia (a valid tensor)
    ixy = 0.6 * L.izz_chassis
    parts = [
        f'<body name="robot{k}" pos="{_f([x, y, r])}" euler="0 0 {float(th):.12g}">',
        f'<freejoint name="free{k}"/>',
        f'<inertial pos="{_f([L.x_chassis, 0, 0])}" mass="{L.m_chassis:.12g}" '
        f'diaginertia="{_f([ixy, ixy, L.izz_chassis])}"/>',
        f'<geom name="bumper{k}" type="cylinder" size="{_f([L.bumper, 0.5 * r])}" '
        f'pos="0 0 {0.3 * r:.12g}" contype="0" conaffinity="0" rgba="0.3 0.5 0.8 0.5"/>',
    ]
    for side, y_w, rw in (("right", -p["b"], radii[0]), ("left", p["b"], radii[1])):
        iw = L.m_wheel * (3 * rw**2 + L.width**2) / 12
        parts += [
            f'<body name="{side}{k}" pos="0 {float(y_w):.12g} {float(rw) - r:.12g}">',
            f'<joint name="{side}{k}" type="hinge" axis="0 1 0" damping="{damp:.12g}" '
            f'frictionloss="{fl:.12g}"/>',
            f'<inertial pos="0 0 0" mass="{L.m_wheel:.12g}" '
            f'diaginertia="{_f([iw, 0.5 * L.m_wheel * rw**2, iw])}"/>',
            # the tyre touches the ground in one point (a rounded tread): a sphere of the
            # wheel's radius; a flat cylinder would scrub across its width when turning
            f'<geom type="sphere" size="{float(rw):.12g}" {wheel}/>',
            "</body>",
        ]
    zc = L.r_caster - r
    if opt.caster == "ball":
        ic = 0.4 * L.m_caster * L.r_caster**2
        parts += [
            f'<body name="caster{k}" pos="{_f([L.x_caster, 0, zc])}">',
            '<joint type="ball" damping="1e-5"/>',
            f'<inertial pos="0 0 0" mass="{L.m_caster:.12g}" diaginertia="{_f([ic] * 3)}"/>',
            f'<geom type="sphere" size="{L.r_caster:.12g}" {wheel}/>',
            "</body>",
        ]
    else:
        # frictionless: priority makes MuJoCo use this geom's condim, not the ground's
        parts.append(
            f'<geom type="sphere" size="{L.r_caster:.12g}" '
            f'pos="{_f([L.x_caster, 0, zc])}" contype="2" conaffinity="1" condim="1" '
            'priority="1"/>'
        )
    parts.append("</body>")
    return "\n".join(parts)


def traction_torque(params, options: MujocoOptions | None = None, accel=0.0) -> np.ndarray:
    """Wheel torque above which a wheel slips, N m: ``mu N r`` with the wheel's normal load.

    The wheels (at the axle) and the caster (at ``x_c = max(b, d + b/2)`` ahead of it)
    share the weight so that the centre of mass, ``d`` ahead of the axle at axle height
    ``h = r``, is balanced; accelerating at ``accel`` moves ``m accel h / x_c`` of load from
    the caster onto the wheels::

        N_wheels = m (g (x_c - d) + accel h) / x_c,   per wheel N_wheels / 2.

    Parameters
    ----------
    params : RobotParams or ParamArrays
    options : MujocoOptions, optional
        The sliding friction ``mu`` is ``options.friction[0]``.
    accel : float or ndarray
        Forward acceleration, m/s^2 (0: standing still).

    Returns
    -------
    ndarray
        Per robot (the shape of the parameters).
    """
    opt = MujocoOptions() if options is None else options
    m, d, b, r = (np.asarray(getattr(params, k), dtype=float) for k in ("m", "d", "b", "r"))
    xc = np.maximum(b, d + 0.5 * b)
    load = m * (9.81 * (xc - d) + np.asarray(accel, dtype=float) * r) / xc
    return opt.friction[0] * load / 2.0 * r


def slip_torque(params, options: MujocoOptions | None = None) -> np.ndarray:
    """Equal torque on both wheels at which a robot starting from rest slips, N m.

    The torque accelerates the robot at ``a = 2 tau / (r m)`` (massless wheels), which
    loads the wheels (:func:`traction_torque`); solving ``tau = traction_torque(accel=a)``
    gives ``tau* = traction_torque(accel=0) / (1 - mu h / x_c)`` with ``h = r`` (infinite:
    the wheels never slip, when ``mu h >= x_c``).

    Parameters
    ----------
    params : RobotParams or ParamArrays
    options : MujocoOptions, optional

    Returns
    -------
    ndarray
    """
    opt = MujocoOptions() if options is None else options
    d, b, r = (np.asarray(getattr(params, k), dtype=float) for k in ("d", "b", "r"))
    xc = np.maximum(b, d + 0.5 * b)
    gain = 1.0 - opt.friction[0] * r / xc
    with np.errstate(divide="ignore"):
        return np.where(gain > 0, traction_torque(params, opt) / np.maximum(gain, 1e-300), np.inf)


def _param_dict(true, index) -> dict:
    return {
        name: float(
            np.asarray(getattr(true, name))[index]
            if np.ndim(getattr(true, name))
            else getattr(true, name)
        )
        for name in ("m", "I", "d", "b", "viscous", "coulomb", "torque_max")
    }


def robot_mjcf(true, r_wheels, poses, options: MujocoOptions | None = None, names=None) -> str:
    """The MJCF text of ``trials x robots`` robots on a ground plane.

    Parameters
    ----------
    true : RobotParams or ParamArrays
        Each robot's parameters (fields scalar or broadcastable to ``(trials, robots)``).
    r_wheels : array_like, shape (trials, robots, 2)
        Right and left wheel radii, m.
    poses : array_like, shape (trials, robots, 3)
        Start poses ``[x, y, theta]``.
    options : MujocoOptions, optional
    names : sequence of str, optional
        Robot names (for error messages).

    Returns
    -------
    str
        The model; robot ``k = trial * robots + robot`` has bodies ``robot{k}``,
        ``right{k}``, ``left{k}``, hinges ``right{k}``/``left{k}``, motors
        ``motor_right{k}``/``motor_left{k}`` and bumper geom ``bumper{k}``.
    """
    opt = MujocoOptions() if options is None else options
    poses = np.asarray(poses, dtype=float)
    B, R = poses.shape[:2]
    r_wheels = np.broadcast_to(np.asarray(r_wheels, dtype=float), (B, R, 2))
    bodies, motors, pairs = [], [], []
    for j in range(B):
        for i in range(R):
            k = j * R + i
            p = _param_dict(true, (j, i)) if _has_arrays(true) else _param_dict(true, ())
            label = names[i] if names is not None else f"robot {i}"
            bodies.append(_robot_xml(k, p, r_wheels[j, i], opt, poses[j, i], label))
            tm = p["torque_max"]
            rng = (
                f'ctrllimited="true" ctrlrange="{-tm:.12g} {tm:.12g}"'
                if math.isfinite(tm)
                else 'ctrllimited="false"'
            )
            for side in ("right", "left"):
                motors.append(f'<motor name="motor_{side}{k}" joint="{side}{k}" gear="1" {rng}/>')
            if opt.collisions:
                for i2 in range(i):
                    pairs.append(
                        f'<pair geom1="bumper{j * R + i2}" geom2="bumper{k}" '
                        'condim="3" friction="0.5 0.5 0.005 0.0001 0.0001"/>'
                    )
    contact = f"<contact>{''.join(pairs)}</contact>" if pairs else ""
    return f"""<mujoco model="flatlab-robots">
<compiler angle="radian" inertiafromgeom="false"/>
<option timestep="{opt.timestep:.12g}" integrator="implicitfast" cone="elliptic" impratio="10"/>
<worldbody>
<geom name="ground" type="plane" size="0 0 1" contype="1" conaffinity="2" condim="{opt.condim}"
 friction="{_f(opt.friction)}"/>
{chr(10).join(bodies)}
</worldbody>
<actuator>{"".join(motors)}</actuator>
{contact}
</mujoco>"""


def _has_arrays(true) -> bool:
    return any(np.ndim(getattr(true, n)) for n in ("m", "I", "d", "b"))


def robot_inertia(model, data, k: int) -> dict:
    """Mass, centre-of-mass offset and yaw inertia of robot ``k`` of a compiled model.

    Computed from MuJoCo's own body masses and inertias (after ``mj_forward``), so
    it checks what the model really is against :class:`~flatlab.params.RobotParams`.

    Parameters
    ----------
    model, data : mujoco.MjModel, mujoco.MjData
    k : int
        Robot index.

    Returns
    -------
    dict
        ``m`` (kg), ``d`` (m, the centre of mass ahead of the axle midpoint, along the
        heading), ``lateral`` (m, its sideways offset), ``I`` (kg m^2, yaw inertia
        about the vertical through the centre of mass, wheel spin included as it is).
    """
    mujoco = require_mujoco()
    root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"robot{k}")
    ids = [b for b in range(model.nbody) if b == root or model.body_rootid[b] == root]
    masses = model.body_mass[ids]
    com = (masses[:, None] * data.xipos[ids]).sum(0) / masses.sum()
    izz = 0.0
    for b, mb in zip(ids, masses, strict=True):
        rot = data.ximat[b].reshape(3, 3)
        inertia = rot @ np.diag(model.body_inertia[b]) @ rot.T
        off = data.xipos[b] - com
        izz += inertia[2, 2] + mb * (off[0] ** 2 + off[1] ** 2)
    origin = data.xpos[root]
    heading = data.xmat[root].reshape(3, 3)[:, 0]
    rel = com - origin
    return {
        "m": float(masses.sum()),
        "d": float(rel @ heading),
        "lateral": float(heading[0] * rel[1] - heading[1] * rel[0]),
        "I": float(izz),
    }


# --- the plant -----------------------------------------------------------------------------


def _chunked_steps(mj, model, data, n: int) -> None:
    """``n`` MuJoCo steps in calls of at most :data:`STEP_CHUNK` (signals are handled between)."""
    for done in range(0, n, STEP_CHUNK):
        mj.mj_step(model, data, nstep=min(STEP_CHUNK, n - done))


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


@register_plant("mujoco")
class MujocoPlant:
    """The sampled-data plant of :func:`flatlab.robust.simulate_robust` on MuJoCo.

    ``simulate_robust(setup, ..., plant="mujoco")`` builds it with
    :meth:`from_setup`; the engine's sensor, law and actuator are unchanged. The
    state handed back and forth is the plant itself (MuJoCo's data lives in it).

    Parameters
    ----------
    true : RobotParams or ParamArrays
        The real robots, fields broadcastable to ``(trials, robots)``.
    r_wheels : ndarray, shape (trials, robots, 2)
        Right and left wheel radii, m.
    options : MujocoOptions, optional
    names : sequence of str, optional
        Robot names.

    Attributes
    ----------
    collisions : ndarray of int, shape (trials, robots, robots)
        How many times each pair's bumpers started to overlap (counted at the control
        samples; symmetric). With ``collisions = False`` the bumpers pass through each
        other and this counts where they would have touched.
    contact_time : ndarray, shape (trials, robots, robots)
        Time each pair's bumpers spent overlapping, s.
    """

    def __init__(self, true, r_wheels, options: MujocoOptions | None = None, names=None) -> None:
        self.mujoco = require_mujoco()
        self.true, self.options, self.names = true, options or MujocoOptions(), names
        self.r_wheels = np.asarray(r_wheels, dtype=float)
        self.shape = self.r_wheels.shape[:2]
        self.model = None
        self.data = None
        self.theta = None
        B, R = self.shape
        self.collisions = np.zeros((B, R, R), dtype=int)
        self.contact_time = np.zeros((B, R, R))
        self._touching = np.zeros((B, R, R), dtype=bool)
        tm = np.broadcast_to(np.asarray(true.torque_max, dtype=float), self.shape)
        self._limit = tm[..., None]
        self._friction = bool(
            np.any(np.asarray(true.viscous) > 0) or np.any(np.asarray(true.coulomb) > 0)
        )

    @classmethod
    def from_setup(cls, setup: RobustSetup, true, r_wheels: np.ndarray) -> MujocoPlant:
        """The plant of a robustness setup (a :class:`MujocoSetup` carries the options).

        Parameters
        ----------
        setup : RobustSetup or MujocoSetup
        true : RobotParams or ParamArrays
        r_wheels : ndarray, shape (trials, robots, 2)

        Returns
        -------
        MujocoPlant
        """
        opt = getattr(setup, "mujoco", None)
        return cls(true, r_wheels, opt, setup.formation.names)

    # -- protocol ----------------------------------------------------------------------------

    def start(self, x0: np.ndarray) -> MujocoPlant:
        """Build the model with every robot at ``x0 (trials, robots, 5)``, settle it, set speeds.

        The robots first settle onto their wheels for :data:`SETTLE_TIME` s under zero
        torque; then their planar pose is reset to ``x0`` (height, roll and pitch kept)
        and their speeds set to ``v, omega`` with rolling wheels.

        Parameters
        ----------
        x0 : ndarray, shape (trials, robots, 5)

        Returns
        -------
        MujocoPlant
            ``self``: the state is the plant.
        """
        mj = self.mujoco
        x0 = np.asarray(x0, dtype=float)
        xml = robot_mjcf(self.true, self.r_wheels, x0[..., :3], self.options, self.names)
        self.xml = xml
        self.model = mj.MjModel.from_xml_string(xml)
        self.data = mj.MjData(self.model)
        m = self.model
        n = self.shape[0] * self.shape[1]
        free = [mj.mj_name2id(m, mj.mjtObj.mjOBJ_JOINT, f"free{k}") for k in range(n)]
        self._qpos = np.asarray(m.jnt_qposadr[free])[:, None] + np.arange(7)
        self._qvel = np.asarray(m.jnt_dofadr[free])[:, None] + np.arange(6)
        hinges = [
            [mj.mj_name2id(m, mj.mjtObj.mjOBJ_JOINT, f"{s}{k}") for s in ("right", "left")]
            for k in range(n)
        ]
        self._wheel_dofs = np.asarray(m.jnt_dofadr[np.asarray(hinges)])  # (n, 2)
        mj.mj_forward(m, self.data)
        with self._quiet():
            _chunked_steps(mj, m, self.data, max(1, int(round(SETTLE_TIME / m.opt.timestep))))
        self._check()
        q = self.data.qpos[self._qpos]  # settled height, roll, pitch
        yaw0 = self._yaw(q[:, 3:])
        flat = x0.reshape(n, 5)
        # rotate the settled attitude by the yaw change to the wanted heading
        dq = np.stack(
            [np.cos((flat[:, 2] - yaw0) / 2), 0 * yaw0, 0 * yaw0, np.sin((flat[:, 2] - yaw0) / 2)],
            -1,
        )
        quat = _quat_mul(dq, q[:, 3:])
        q[:, 0], q[:, 1], q[:, 3:] = flat[:, 0], flat[:, 1], quat
        self.data.qpos[self._qpos] = q
        self.data.qvel[:] = 0.0
        if m.nu:
            self.data.ctrl[:] = 0.0
        vel = np.zeros((n, 6))
        vel[:, 0], vel[:, 1] = flat[:, 3] * np.cos(flat[:, 2]), flat[:, 3] * np.sin(flat[:, 2])
        vel[:, 3:] = self._world_z_to_local(quat) * flat[:, 4:5]
        self.data.qvel[self._qvel] = vel
        rw = self.r_wheels.reshape(n, 2)
        b = np.broadcast_to(np.asarray(self.true.b, dtype=float), self.shape).reshape(n)
        self.data.qvel[self._wheel_dofs] = (
            np.stack([flat[:, 3] + b * flat[:, 4], flat[:, 3] - b * flat[:, 4]], -1) / rw
        )
        self.data.time = 0.0
        self._t = 0.0  # control time (MuJoCo resets its own clock when it finds a bad state)
        mj.mj_forward(m, self.data)
        self.theta = flat[:, 2].reshape(self.shape).copy()
        self._bumper = _layout_bumper(self)
        self._count(0.0, x0[..., :2])
        return self

    def pose(self, state) -> np.ndarray:
        """True ``[x, y, theta, v, omega]`` of every robot, shape ``(trials, robots, 5)``.

        ``theta`` is the chassis yaw, continued across +-pi (it does not wrap); ``v``
        the axle midpoint's velocity along the heading and ``omega`` the yaw rate
        (``state`` is the plant itself, as :meth:`start` returns it).
        """
        q = self.data.qpos[self._qpos]
        qv = self.data.qvel[self._qvel]
        yaw = self._yaw(q[:, 3:])
        theta = self.theta.reshape(-1)
        theta = theta + _wrap(yaw - theta)
        c, s = np.cos(theta), np.sin(theta)
        v = c * qv[:, 0] + s * qv[:, 1]
        w, x, y, z = q[:, 3:].T
        row = np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)
        omega = (row * qv[:, 3:]).sum(-1)  # world-z component of the body's angular velocity
        out = np.stack([q[:, 0], q[:, 1], theta, v, omega], -1)
        return out.reshape(self.shape + (5,))

    def wheel_rates(self, state) -> np.ndarray:
        """Hinge velocities ``(trials, robots, 2)`` (right, left), rad/s, of ``state`` (self)."""
        return self.data.qvel[self._wheel_dofs].reshape(self.shape + (2,))

    @property
    def torque_limit(self) -> np.ndarray:
        """``torque_max`` of every robot, ``(trials, robots, 1)``, N m."""
        return self._limit

    def step(self, state, tau: np.ndarray, h: float):
        """Hold the wheel torques ``tau`` for ``h`` s of MuJoCo steps.

        Parameters
        ----------
        state : MujocoPlant
        tau : ndarray, shape (trials, robots, 2)
            Motor torques, N m (clipped to ``ctrlrange`` by MuJoCo as well).
        h : float
            Control period, s; ``round(h / timestep)`` MuJoCo steps (the step is
            stretched to fit a last, shorter period).

        Returns
        -------
        state : MujocoPlant
        tau_f : ndarray, shape (trials, robots, 2)
            Hinge friction torque (damping plus dry friction) of the period's last MuJoCo
            step, opposing the wheel speeds, N m.
        """
        mj, m, d = self.mujoco, self.model, self.data
        d.ctrl[:] = np.asarray(tau, dtype=float).reshape(-1)
        n = self.options.substeps(h)
        ts = self.options.timestep
        stretch = abs(n * ts - h) > 1e-9 * h
        if stretch:
            m.opt.timestep = h / n
        tau_f = np.zeros(self.shape + (2,))
        with self._quiet():
            _chunked_steps(mj, m, d, n)
        if self._friction:  # read once per period: reading MuJoCo's constraints is not cheap
            tau_f = self._hinge_friction().reshape(self.shape + (2,))
        if stretch:
            m.opt.timestep = ts
        self._t += h
        self._check()
        x = self.pose(self)
        self.theta = x[..., 2]
        self._count(h, x[..., :2])
        return self, tau_f

    # -- helpers -----------------------------------------------------------------------------

    @contextlib.contextmanager
    def _quiet(self):
        """Keep MuJoCo's warnings off stderr while stepping (:meth:`_check` reports them)."""
        mj = self.mujoco
        old = mj.get_mju_user_warning()
        mj.set_mju_user_warning(lambda _msg: None)
        try:
            yield
        finally:
            mj.set_mju_user_warning(old)

    def _check(self) -> None:
        """Raise ``FloatingPointError`` if MuJoCo found the simulation unstable."""
        w = self.data.warning
        bad = [
            self.mujoco.mjtWarning.mjWARN_BADQACC,
            self.mujoco.mjtWarning.mjWARN_BADQPOS,
            self.mujoco.mjtWarning.mjWARN_BADQVEL,
        ]
        if any(w[int(k)].number for k in bad) or not np.all(np.isfinite(self.data.qpos)):
            grip = float(np.min(traction_torque(self.true, self.options)))
            raise FloatingPointError(
                f"MuJoCo found the simulation unstable by t = {getattr(self, '_t', 0.0):.4g} s "
                "(non-finite or huge accelerations): wheels driven beyond their grip spin and "
                "the encoders then misreport v and omega; limit robot.torque_max below the "
                f"traction torque of about {grip:.3g} N m per wheel, or use a smaller "
                f"plant.mujoco.timestep (now {self.options.timestep:g} s)"
            )

    def _hinge_friction(self) -> np.ndarray:
        """Friction torques on the hinges in the last step, opposing the motion (n, 2)."""
        d = self.data
        q = -np.asarray(d.qfrc_damper)
        if d.nefc:
            kind = np.asarray(d.efc_type[: d.nefc])
            sel = kind == self.mujoco.mjtConstraint.mjCNSTR_FRICTION_DOF
            if np.any(sel):
                q = q.copy()
                np.add.at(
                    q, np.asarray(d.efc_id[: d.nefc])[sel], -np.asarray(d.efc_force[: d.nefc])[sel]
                )
        return q[self._wheel_dofs]

    @staticmethod
    def _yaw(quat):
        w, x, y, z = np.asarray(quat).T
        return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))

    @staticmethod
    def _world_z_to_local(quat):
        w, x, y, z = np.asarray(quat).T
        return np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)

    def _count(self, h, xy):
        """Bumper overlaps of robots of one trial: onsets and time in contact."""
        B, R = self.shape
        if R < 2:
            return
        dist = np.linalg.norm(xy[:, :, None, :] - xy[:, None, :, :], axis=-1)
        reach = self._bumper[:, :, None] + self._bumper[:, None, :]
        touching = (dist < reach) & ~np.eye(R, dtype=bool)
        self.collisions += touching & ~self._touching
        self.contact_time += h * (touching & self._touching)
        self._touching = touching

    def extras(self) -> dict:
        """What the run reports besides the states: ``{"collisions": [one per trial]}``.

        Returns
        -------
        dict
            ``"collisions"``: :meth:`collision_summary` of every trial.
        """
        return {"collisions": [self.collision_summary(j) for j in range(self.shape[0])]}

    def collision_summary(self, trial: int = 0) -> dict:
        """The ``"collisions"`` object of a run's JSON for one trial.

        Parameters
        ----------
        trial : int

        Returns
        -------
        dict
            ``enabled`` (robots push each other), ``count`` (bumper contacts begun),
            ``contact_time`` (s, summed over pairs) and ``pairs`` (``[name, name,
            count, time]`` for each pair that touched).
        """
        names = self.names or tuple(f"robot{i}" for i in range(self.shape[1]))
        c, t = self.collisions[trial], self.contact_time[trial]
        iu = np.triu_indices(self.shape[1], 1)
        pairs = [
            [names[i], names[j], int(c[i, j]), float(t[i, j])]
            for i, j in zip(*iu, strict=True)
            if c[i, j]
        ]
        return {
            "enabled": self.options.collisions,
            "count": int(c[iu].sum()),
            "contact_time": float(t[iu].sum()),
            "pairs": pairs,
        }


def _layout_bumper(plant: MujocoPlant) -> np.ndarray:
    m = plant.model
    n = plant.shape[0] * plant.shape[1]
    mj = plant.mujoco
    ids = [mj.mj_name2id(m, mj.mjtObj.mjOBJ_GEOM, f"bumper{k}") for k in range(n)]
    return np.asarray(m.geom_size[ids, 0]).reshape(plant.shape)


def _quat_mul(a, b):
    w1, x1, y1, z1 = a.T
    w2, x2, y2, z2 = b.T
    return np.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        -1,
    )


# --- open-loop comparison -------------------------------------------------------------------


def open_loop(
    params: RobotParams,
    torques: np.ndarray,
    dt: float,
    start=(0.0, 0.0, 0.0),
    options: MujocoOptions | None = None,
    plant: str = "mujoco",
    wheels: bool = False,
):
    """Drive one robot with a torque sequence, open loop, on MuJoCo or flatlab's model.

    Both plants get the same held torques, control period and start, so their
    trajectories differ only by what the models differ in.

    Parameters
    ----------
    params : RobotParams
    torques : array_like, shape (n, 2)
        Right and left wheel torques of each period, N m.
    dt : float
        Control period, s.
    start : (x, y, theta)
        Start pose (at rest).
    options : MujocoOptions, optional
    plant : {"mujoco", "dynamic"}
        The plant driven.
    wheels : bool
        Also return the wheel rates.

    Returns
    -------
    states : ndarray, shape (n + 1, 5)
        ``[x, y, theta, v, omega]`` at the start and after each period.
    wheel_rates : ndarray, shape (n + 1, 2)
        Right and left wheel rates, rad/s (only with ``wheels=True``).
    """
    from .parts import SAMPLED_PLANTS

    tau = np.asarray(torques, dtype=float)
    true = params.perturbed({}, (1, 1))
    r_wheels = np.full((1, 1, 2), params.r)
    if plant == "mujoco":
        body = MujocoPlant(true, r_wheels, options)
    else:
        body = SAMPLED_PLANTS[plant](true, r_wheels)
    x0 = np.zeros((1, 1, 5))
    x0[0, 0, :3] = start
    state = body.start(x0)
    out = [body.pose(state)[0, 0].copy()]
    rates = [body.wheel_rates(state)[0, 0].copy()]
    for k in range(len(tau)):
        state, _ = body.step(state, tau[k].reshape(1, 1, 2), dt)
        out.append(body.pose(state)[0, 0].copy())
        rates.append(body.wheel_rates(state)[0, 0].copy())
    return (np.array(out), np.array(rates)) if wheels else np.array(out)


def wheel_slip(states: np.ndarray, wheel_rates: np.ndarray, params: RobotParams) -> np.ndarray:
    """Longitudinal slip of each wheel: rim speed minus ground speed of its hub, m/s.

    ``r w - (v +- b omega)`` (right +, left -): zero for a wheel that rolls without
    slipping (flatlab's model, by construction), positive for a wheel that spins.

    Parameters
    ----------
    states : ndarray, shape (..., 5)
        ``[x, y, theta, v, omega]``.
    wheel_rates : ndarray, shape (..., 2)
    params : RobotParams
        The robot's true ``r`` and ``b``.

    Returns
    -------
    ndarray, shape (..., 2)
    """
    v, om = states[..., 3], states[..., 4]
    hub = np.stack([v + params.b * om, v - params.b * om], -1)
    return params.r * wheel_rates - hub


# --- scenario runs --------------------------------------------------------------------------


def monte_carlo_mujoco(
    setup: MujocoSetup, trials: int, *, seed: int = 0, chunk_size: int = 500, initial=None
) -> MonteCarloResult:
    """:func:`flatlab.robust.monte_carlo` on the MuJoCo plant (local, chunk by chunk).

    Each chunk of trials is one MuJoCo model; trial ``i`` draws from
    ``default_rng([seed, i])`` as on the dynamic plant, so the two plants see the same
    perturbed robots.

    Parameters
    ----------
    setup : MujocoSetup
    trials : int
        >= 1.
    seed : int
    chunk_size : int
        Trials per model, >= 1.
    initial : array_like, optional
        Start states shared by all trials.

    Returns
    -------
    MonteCarloResult
    """
    return sampled_sweep(
        setup, trials, seed=seed, chunk_size=chunk_size, initial=initial, plant="mujoco"
    )


def on_both_plants(
    setup: RobustSetup,
    options: MujocoOptions | None = None,
    trials=1,
    *,
    seed: int = 0,
    initial=None,
    record: bool = True,
    monte_carlo: bool = False,
):
    """The same setup (robots, errors, noise, controller) on flatlab's dynamic plant and MuJoCo.

    Parameters
    ----------
    setup : RobustSetup
    options : MujocoOptions, optional
    trials : int or sequence of int
        For :func:`~flatlab.robust.simulate_robust`, or the count of a sweep.
    seed : int
    initial : array_like, optional
    record : bool
        Keep the histories (single runs).
    monte_carlo : bool
        Run sweeps (:func:`flatlab.robust.monte_carlo`, :func:`monte_carlo_mujoco`)
        of ``trials`` trials instead.

    Returns
    -------
    dict
        ``{"dynamic": result, "mujoco": result}`` (:class:`~flatlab.robust.RobustResult`
        or :class:`~flatlab.robust.MonteCarloResult`).
    """
    from .loop import Setup, run, sweep

    out = {}
    for name, sampled in (("dynamic", setup), ("mujoco", MujocoSetup.from_setup(setup, options))):
        loop = Setup(setup.formation, plant=name, sampled=sampled, seed=seed)
        out[name] = (sweep(loop, trials, initial=initial) if monte_carlo
                     else run(loop, initial=initial, trials=trials, record=record))
    return out
