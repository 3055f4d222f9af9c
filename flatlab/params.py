"""Physical parameters of a differential-drive robot, validated on construction.

The paper (Sect. 2) names the parameters but gives no values; the defaults below
describe a small laboratory robot and are an assumption of flatlab, stated here
once. Every consumer (models, controllers, scenarios) reads them from a
:class:`RobotParams` instance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

__all__ = [
    "RobotParams",
    "ParamArrays",
    "PERTURBABLE",
    "check_finite",
    "check_positive",
    "check_nonnegative",
]

#: Parameters that :meth:`RobotParams.perturbed` may scale.
PERTURBABLE = ("r", "b", "d", "m", "I", "viscous", "coulomb")


def _real(name: str, value, accepted: str) -> float:
    """``value`` as float; ``ValueError`` naming ``accepted`` for bools, strings and non-numbers."""
    if isinstance(value, str | bytes | bool | np.bool_):
        raise ValueError(f"{name} must be {accepted}, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {accepted}, got {value!r}") from None


def check_finite(name: str, value: float) -> float:
    """Return ``value`` as float, or raise ``ValueError`` if it is not a finite real.

    Parameters
    ----------
    name : str
        Parameter name used in the error message.
    value : float
        Value to check (bools and strings are rejected).

    Returns
    -------
    float
    """
    x = _real(name, value, "a finite real number")
    if not math.isfinite(x):
        raise ValueError(f"{name} must be a finite real number, got {value!r}")
    return x


def check_positive(name: str, value: float, *, allow_inf: bool = False) -> float:
    """Return ``value`` as float, or raise ``ValueError`` unless ``0 < value`` (``< inf``).

    Parameters
    ----------
    name : str
        Parameter name used in the error message.
    value : float
        Value to check.
    allow_inf : bool
        Accept ``inf`` (the range becomes ``(0, inf]``).

    Returns
    -------
    float
    """
    if allow_inf:
        x = _real(name, value, "a real number in (0, inf]")
        if math.isnan(x) or x <= 0:
            raise ValueError(f"{name} must be in (0, inf], got {value!r}")
        return x
    x = check_finite(name, value)
    if x <= 0:
        raise ValueError(f"{name} must be in (0, inf), got {value!r}")
    return x


def check_nonnegative(name: str, value: float) -> float:
    """Return ``value`` as float, or raise ``ValueError`` unless ``0 <= value < inf``.

    Parameters
    ----------
    name, value : str, float
        As :func:`check_finite`.

    Returns
    -------
    float
    """
    x = check_finite(name, value)
    if x < 0:
        raise ValueError(f"{name} must be in [0, inf), got {value!r}")
    return x


@dataclass(frozen=True)
class RobotParams:
    """Parameters of one differential-drive robot (SI units).

    Parameters
    ----------
    r : float
        Wheel radius, m, in (0, inf).
    b : float
        Half the axle length (wheel-to-centre distance), m, in (0, inf).
    d : float
        Distance from the axle midpoint (the point (x, y)) forward to the centre
        of mass, m, in [0, inf).
    m : float
        Mass, kg, in (0, inf).
    I : float
        Yaw moment of inertia about the centre of mass, kg m^2, in (0, inf).
    wheel_speed_max : float
        Wheel angular-speed limit, rad/s, in (0, inf]; ``inf`` means unlimited.
    torque_max : float
        Motor torque limit per wheel, N m, in (0, inf].
    viscous : float
        Viscous friction coefficient per wheel, N m s/rad, in [0, inf).
    coulomb : float
        Coulomb friction torque per wheel, N m, in [0, inf).
    coulomb_smoothing : float
        Wheel speed, rad/s, over which Coulomb friction is smoothed by
        ``tanh(omega / coulomb_smoothing)``, in (0, inf).

    Examples
    --------
    >>> p = RobotParams(r=0.05, b=0.2)
    >>> p.r, p.b
    (0.05, 0.2)
    >>> RobotParams(r=0.0)
    Traceback (most recent call last):
    ...
    ValueError: RobotParams.r (wheel radius, m) must be in (0, inf), got 0.0
    """

    r: float = 0.05
    b: float = 0.15
    d: float = 0.05
    m: float = 10.0
    I: float = 0.2  # noqa: E741 - the paper's symbol
    wheel_speed_max: float = 20.0
    torque_max: float = math.inf
    viscous: float = 0.0
    coulomb: float = 0.0
    coulomb_smoothing: float = 0.05

    _DESCRIPTIONS = {
        "r": "wheel radius, m",
        "b": "half axle length, m",
        "d": "centre-of-mass offset, m",
        "m": "mass, kg",
        "I": "yaw inertia, kg m^2",
        "wheel_speed_max": "wheel-speed limit, rad/s",
        "torque_max": "wheel torque limit, N m",
        "viscous": "viscous friction, N m s/rad",
        "coulomb": "Coulomb friction torque, N m",
        "coulomb_smoothing": "Coulomb smoothing speed, rad/s",
    }

    def __post_init__(self) -> None:
        for f in fields(self):
            name = f"RobotParams.{f.name} ({self._DESCRIPTIONS[f.name]})"
            value = getattr(self, f.name)
            if isinstance(value, bool):
                raise ValueError(f"{name} must be a real number, got {value!r}")
            if f.name in ("d", "viscous", "coulomb"):
                x = check_nonnegative(name, value)
            elif f.name in ("wheel_speed_max", "torque_max"):
                x = check_positive(name, value, allow_inf=True)
            else:
                x = check_positive(name, value)
            object.__setattr__(self, f.name, x)

    @property
    def yaw_inertia_axle(self) -> float:
        """Inertia about the axle midpoint, ``I + m d^2`` (kg m^2)."""
        return self.I + self.m * self.d**2

    def with_(self, **changes: float) -> RobotParams:
        """Return a copy with some fields changed (validated again)."""
        return replace(self, **changes)

    def scaled(self, **factors: float) -> RobotParams:
        """Return a copy with fields multiplied by factors, e.g. ``scaled(r=1.02)``."""
        return replace(self, **{k: getattr(self, k) * v for k, v in factors.items()})

    def perturbed(self, relative: dict[str, np.ndarray], shape: tuple[int, ...]) -> ParamArrays:
        """Parameters as arrays of ``shape`` with relative errors applied.

        ``relative[name]`` (broadcastable to ``shape``) multiplies parameter
        ``name`` by ``1 + relative[name]``; names must be in :data:`PERTURBABLE`
        and every result must stay valid (r, b, m, I > 0; d, friction >= 0).
        """
        values = {}
        for f in fields(self):
            base = np.full(shape, getattr(self, f.name), dtype=float)
            if f.name in relative:
                if f.name not in PERTURBABLE:
                    raise ValueError(
                        f"cannot perturb RobotParams.{f.name}; perturbable: {PERTURBABLE}"
                    )
                base = base * (1.0 + np.asarray(relative[f.name], dtype=float))
            values[f.name] = base
        for name in relative:
            if name not in values:
                raise ValueError(f"unknown parameter {name!r}; perturbable: {PERTURBABLE}")
        pa = ParamArrays(**values)
        for name in ("r", "b", "m", "I"):
            if not np.all(getattr(pa, name) > 0):
                raise ValueError(
                    f"perturbed RobotParams.{name} ({self._DESCRIPTIONS[name]}) must stay in "
                    f"(0, inf); relative errors of -100% or less are not accepted"
                )
        for name in ("d", "viscous", "coulomb"):
            if not np.all(getattr(pa, name) >= 0):
                raise ValueError(f"perturbed RobotParams.{name} must stay in [0, inf)")
        return pa


@dataclass(frozen=True)
class ParamArrays:
    """:class:`RobotParams` fields as arrays, one value per robot/trial.

    Built by :meth:`RobotParams.perturbed`; accepted wherever the models take
    parameters (attribute access broadcasts over the leading axes).

    Parameters
    ----------
    r, b, d, m, I : ndarray
        Wheel radius (m), half axle length (m), centre-of-mass offset (m),
        mass (kg) and yaw inertia (kg m^2), as for :class:`RobotParams`.
    wheel_speed_max, torque_max : ndarray
        Wheel-speed (rad/s) and torque (N m) limits.
    viscous, coulomb, coulomb_smoothing : ndarray
        Friction: N m s/rad, N m and rad/s.

    All arrays share one shape, e.g. ``(trials, robots)``; the fields are not
    validated here (:meth:`RobotParams.perturbed` checks the perturbed values).
    """

    r: np.ndarray
    b: np.ndarray
    d: np.ndarray
    m: np.ndarray
    I: np.ndarray  # noqa: E741
    wheel_speed_max: np.ndarray
    torque_max: np.ndarray
    viscous: np.ndarray
    coulomb: np.ndarray
    coulomb_smoothing: np.ndarray

    @property
    def yaw_inertia_axle(self) -> np.ndarray:
        return self.I + self.m * self.d**2

    def take(self, index) -> ParamArrays:
        """Select along the leading axes (e.g. a chunk of trials)."""
        return ParamArrays(**{f.name: getattr(self, f.name)[index] for f in fields(self)})
