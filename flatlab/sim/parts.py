"""The closed-loop engine: the parts every simulation is made of, and where to add new ones.

Every run of flatlab -- one robot tracking a plan, a formation, a robustness trial, a
Monte Carlo sweep, a scenario file from the CLI -- is the same loop::

    reference source -> sensor -> law -> actuator -> plant -> recorder
          ^                                             |
          +---------------------------------------------+   (measured references)

This module defines the interfaces of those parts (:class:`typing.Protocol` classes:
anything with the right methods fits, no subclassing needed) and the two registries that
map a scenario's names to them:

- :data:`LAWS` -- tracking laws, ``[controller] law = NAME`` in a scenario file;
- :data:`SAMPLED_PLANTS` -- sampled-data plants, ``[plant] model = NAME``.

Two schedules drive the parts (``docs/architecture.md`` explains them in full):

- **continuous feedback** (:func:`flatlab.simulate.simulate_formation`,
  :func:`flatlab.simulate.simulate_tracking`): ideal sensor and actuator; the law is
  evaluated inside every RK4 stage of a :class:`ContinuousPlant` (the kinematic unicycle
  with dynamic extension, or the torque model under computed torque). When the law is
  the flatness law on the kinematic plant with planned references, the same loop runs
  through a fused kernel (:mod:`flatlab.simulate`'s ``fused_rk4``), tested equal to the
  general path to round-off.
- **sampled data** (:func:`flatlab.robust.simulate_robust`, :func:`flatlab.robust.monte_carlo`):
  the law runs once per control period on the sensor's measurement, the actuator turns its
  command into wheel torques, held over the period while a :class:`SampledPlant` advances
  (flatlab's torque model with per-trial true parameters and stick-slip friction, or an
  external physics engine).

Both schedules take their law from :data:`LAWS` (default :class:`FlatnessLaw`) and build
the reference of every robot level by level (:func:`flatlab.simulate.formation_stage`).

Adding a law
------------
Write a class with the :class:`TrackingLaw` call signature and a ``from_context``
classmethod, and register it::

    from flatlab.sim.parts import register_law

    @register_law("my_law")
    class MyLaw:
        def __init__(self, ctx): ...
        @classmethod
        def from_context(cls, ctx): return cls(ctx)
        def __call__(self, state, ref, robots, direction=None, extra=None): ...

``docs/architecture.md`` has a complete worked example (a test runs it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ..params import RobotParams
from ..tracking import ControllerConfig, tracking_inputs

__all__ = [
    "OPTIONAL_PARTS",
    "ENTRY_POINT_GROUPS",
    "load_object",
    "lookup",
    "LawOutput",
    "LawContext",
    "TrackingLaw",
    "ContinuousPlant",
    "SampledPlant",
    "Sensor",
    "Actuator",
    "Recorder",
    "ReferenceSource",
    "FlatnessLaw",
    "LAWS",
    "SAMPLED_PLANTS",
    "register_law",
    "register_plant",
    "make_law",
    "law_names",
    "plant_names",
]

#: ``(inputs, guarded, clipped)``: ``inputs`` (..., 2) is ``[u_bar, omega]`` (the
#: acceleration along the heading, m/s^2, and the turn rate, rad/s); ``guarded`` and
#: ``clipped`` (...) flag where the law's near-rest regularisation was active and where a
#: limit (turn rate, wheel speed) cut the command.
LawOutput = tuple[np.ndarray, np.ndarray, np.ndarray]


@dataclass(frozen=True)
class LawContext:
    """What a law is built from: the robots' gains, the controller settings, the model.

    Parameters
    ----------
    rho0, rho1 : ndarray, shape (robots, 2)
        The flatness law's PD gains of every robot (x and y); other laws derive
        their gains from these (matched bandwidth) unless ``options`` sets them.
    config : ControllerConfig
        Guards and limits (``v_floor``, ``omega_max``, wheel saturation, start-up guard).
    model : RobotParams
        The controller's model of the robots (axle half-length for wheel limits).
    options : dict
        Law-specific settings from the scenario's ``[controller]`` table.
    names : tuple of str
        Robot names (for error messages).
    """

    rho0: np.ndarray
    rho1: np.ndarray
    config: ControllerConfig = field(default_factory=ControllerConfig)
    model: RobotParams = field(default_factory=RobotParams)
    options: dict = field(default_factory=dict)
    names: tuple[str, ...] = ()


@runtime_checkable
class TrackingLaw(Protocol):
    """A tracking law: state and desired flat flag in, ``[u_bar, omega]`` out.

    ``state`` is ``(..., n, >=4)`` = ``[x, y, theta, v, ...]`` of the robots ``robots``
    (an index array or slice into the formation's robot axis, so the law can pick their
    gains), ``ref`` the desired flat flag ``(..., n, 2, 3)`` = ``(F_d, F_d', F_d'')``.
    ``direction`` (broadcastable to ``(..., n)``: +1, -1 or 0) is the plan's driving
    sign, for a start-up guard; ``extra`` (``(..., n, 2)``) an additive term on the
    law's flat-space input (an integral action). Returns :data:`LawOutput`.
    """

    def __call__(self, state: np.ndarray, ref: np.ndarray, robots: Any,
                 direction: np.ndarray | None = None,
                 extra: np.ndarray | None = None) -> LawOutput: ...


@runtime_checkable
class ContinuousPlant(Protocol):
    """A plant for continuous feedback (the law is evaluated in every RK4 stage).

    :class:`flatlab.simulate.Plant` is the built-in one (``"kinematic"``, ``"dynamic"``).
    """

    #: The plant's name (``"kinematic"``, ``"dynamic"``).
    kind: str
    #: The simulated robot.
    params: RobotParams

    @property
    def model(self) -> RobotParams:
        """The robot the law is given (the nominal one)."""

    @property
    def n_states(self) -> int:
        """Length of the state vector ``[x, y, theta, v, (omega)]``."""

    def rhs(self, x: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """State derivative under the law's ``inputs = [u_bar, omega]``."""

    def end_of_step(self, saturate_wheels: bool = False):
        """``project(x, h)`` applied after every step, or ``None``."""

    def speed_limit(self, x: np.ndarray) -> np.ndarray:
        """``x`` with the wheel speeds within their limit."""

    def torques(self, x: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """Wheel torques ``[tau_r, tau_l]`` that realise ``inputs`` (dynamic plant)."""


@runtime_checkable
class SampledPlant(Protocol):
    """A plant for sampled-data control: wheel torques held over each control period.

    State arrays are ``(trials, robots, 5)`` = ``[x, y, theta, v, omega]``; what the
    plant keeps internally (an external engine's data) is its own business.
    :class:`flatlab.robust.DynamicPlant` is the built-in one; a physics engine is
    another. Instances are made by ``from_setup(setup, true, r_wheels)`` (see
    :func:`register_plant`).
    """

    def start(self, x0: np.ndarray) -> Any:
        """Internal state from the start states ``(trials, robots, 5)``."""

    def pose(self, state: Any) -> np.ndarray:
        """True ``[x, y, theta, v, omega]``, shape ``(trials, robots, 5)``."""

    def wheel_rates(self, state: Any) -> np.ndarray:
        """True wheel angular rates ``(trials, robots, 2)``, rad/s (what encoders see)."""

    @property
    def torque_limit(self) -> np.ndarray:
        """Motor torque limit, broadcastable to ``(trials, robots, 2)``, N m."""

    def step(self, state: Any, tau: np.ndarray, h: float) -> tuple[Any, np.ndarray]:
        """Advance ``h`` s under wheel torques ``tau``; returns the new state and the
        wheel friction torques ``(trials, robots, 2)`` that acted."""


@runtime_checkable
class Sensor(Protocol):
    """What the law sees at control sample ``k``: ``measure(k, pose, wheels) -> (meas, wheels)``.

    ``meas`` is ``(trials, robots, 5)`` = ``[x, y, theta, v, omega]`` as measured.
    """

    def measure(self, k: int, pose: np.ndarray, wheels: np.ndarray) -> tuple[np.ndarray,
                                                                            np.ndarray]: ...


@runtime_checkable
class Actuator(Protocol):
    """Turns the law's ``[u_bar, omega]`` into wheel torques ``(trials, robots, 2)``.

    ``torques(inputs, meas, wheels, h)`` is called once per control period, in order.
    """

    def torques(self, inputs: np.ndarray, meas: np.ndarray, wheels: np.ndarray,
                h: float) -> np.ndarray: ...


@runtime_checkable
class Recorder(Protocol):
    """Takes a run's samples as they are made: ``record(samples)``, one block at a time.

    ``samples`` is a :class:`flatlab.sim.summary.Samples` (times, states, references,
    errors, inputs, wheel speeds, guard flags, formation errors, torques) of every step;
    :class:`flatlab.sim.summary.Summary` is the recorder every run's ``metrics`` come
    from, and :func:`flatlab.sim.loop.run` feeds the caller's own (``recorders=``).
    """

    def record(self, samples) -> None: ...


@runtime_checkable
class ReferenceSource(Protocol):
    """References of every robot at one instant: ``stage(planned, theta_dd, x, extra, direction)``.

    :func:`flatlab.simulate.formation_stage` builds it for a formation: planned slots
    (from the leader's plan) or measured ones (from the simulated parent), in the
    leader's or the follower's bearing frame, level by level; it returns
    ``(refs, inputs, guarded, clipped)`` with the law applied to each level. A law with
    states of its own (``n_states`` of them per robot, after the plant's in ``x``:
    :class:`flatlab.sim.continuous.FollowerFrameStage`) returns their derivative fifth
    and has a ``speed_limit(x)`` of the whole state.
    """

    def __call__(self, planned, theta_dd, x, extra=None, direction=None): ...


# --- registries ----------------------------------------------------------------------------

#: Tracking laws by scenario name: ``name -> class`` with ``from_context(LawContext)``.
LAWS: dict[str, type] = {}
#: Sampled-data plants by scenario name: ``name -> class`` with
#: ``from_setup(setup, true, r_wheels)`` (see :class:`SampledPlant`).
SAMPLED_PLANTS: dict[str, type] = {}


def _register(table: dict, kind: str, name: str, factory: str) -> Callable[[type], type]:
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"{kind} name must be an identifier string, got {name!r}")

    def deco(cls: type) -> type:
        if not callable(getattr(cls, factory, None)):
            raise TypeError(f"{kind} {name!r}: {cls.__name__} needs a classmethod {factory}()")
        if name in table and table[name] is not cls:
            raise ValueError(f"{kind} {name!r} is already registered ({table[name].__name__})")
        table[name] = cls
        cls.registered_name = name
        return cls

    return deco


def register_law(name: str) -> Callable[[type], type]:
    """Class decorator: register a tracking law under ``name`` (``[controller] law``).

    Parameters
    ----------
    name : str
        The scenario name; an identifier, not yet taken.

    Returns
    -------
    callable
        The decorator; it returns the class unchanged (with ``registered_name``).
    """
    return _register(LAWS, "law", name, "from_context")


def register_plant(name: str) -> Callable[[type], type]:
    """Class decorator: register a sampled-data plant under ``name`` (``[plant] model``).

    As :func:`register_law`, for a class with ``from_setup(setup, true, r_wheels)``.

    Parameters
    ----------
    name : str

    Returns
    -------
    callable
    """
    return _register(SAMPLED_PLANTS, "plant", name, "from_setup")


def law_names() -> tuple[str, ...]:
    """Names of the registered tracking laws.

    Returns
    -------
    tuple of str
    """
    return tuple(LAWS)


def plant_names() -> tuple[str, ...]:
    """Names of the registered sampled-data plants.

    Returns
    -------
    tuple of str
    """
    return tuple(SAMPLED_PLANTS)


#: flatlab's own parts that live in optional modules (their extras), loaded on first use.
OPTIONAL_PARTS = {"law": {}, "plant": {"mujoco": "flatlab.sim.mujoco:MujocoPlant"}}
#: The entry-point groups through which another package adds laws and plants.
ENTRY_POINT_GROUPS = {"law": "flatlab.laws", "plant": "flatlab.plants"}


def load_object(spec: str) -> Any:
    """The object a ``"package.module:Name"`` string names (``Name`` may be dotted).

    Parameters
    ----------
    spec : str

    Returns
    -------
    object

    Raises
    ------
    ValueError
        If ``spec`` is not of that form, or the module or the name cannot be loaded.
    """
    import importlib

    module, sep, attr = spec.partition(":")
    if not sep or not module or not attr:
        raise ValueError(f"expected 'package.module:Class', got {spec!r}")
    try:
        obj = importlib.import_module(module)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except ImportError as exc:
        raise ValueError(f"cannot import {module!r} ({exc})") from None
    except AttributeError:
        raise ValueError(f"module {module!r} has no {attr!r}") from None
    return obj


def lookup(kind: str, name: str) -> type:
    """The law or sampled plant class of a scenario name, loading it if it is a plug-in.

    In this order: a registered name (:func:`register_law`, :func:`register_plant`);
    one of flatlab's optional parts (:data:`OPTIONAL_PARTS`: ``"mujoco"``); an entry
    point of the group :data:`ENTRY_POINT_GROUPS` (``flatlab.laws`` /
    ``flatlab.plants``) of an installed package; a ``"package.module:Class"`` string.
    A class loaded so is registered under ``name``; it must have the factory
    classmethod of its kind (``from_context`` for a law, ``from_setup`` for a plant).

    Parameters
    ----------
    kind : {"law", "plant"}
    name : str

    Returns
    -------
    type

    Raises
    ------
    ValueError
        If nothing of that name can be found or loaded (the message lists the
        registered names and the other ways).
    """
    table, factory = (LAWS, "from_context") if kind == "law" else (SAMPLED_PLANTS, "from_setup")
    if not isinstance(name, str):
        raise ValueError(f"{kind} must be a string, got {type(name).__name__}")
    if name in table:
        return table[name]
    group = ENTRY_POINT_GROUPS[kind]
    target = OPTIONAL_PARTS[kind].get(name)
    if target is None and ":" not in name:
        from importlib.metadata import entry_points

        target = next((ep.value for ep in entry_points(group=group) if ep.name == name), None)
    if target is None and ":" in name:
        target = name
    if target is None:
        raise ValueError(f"{kind} must be one of {tuple(table)}, an entry point of the group "
                         f"{group!r} or 'package.module:Class', got {name!r}")
    try:
        cls = load_object(target)
    except ValueError as exc:
        raise ValueError(f"{kind} {name!r}: {exc}") from None
    if name in table:  # the module registered it itself on import
        return table[name]
    if not isinstance(cls, type) or not callable(getattr(cls, factory, None)):
        raise ValueError(f"{kind} {name!r}: {target} is not a class with a classmethod "
                         f"{factory}()")
    table[name] = cls
    return cls


def make_law(name: str, ctx: LawContext) -> TrackingLaw:
    """The registered law ``name`` built for ``ctx``.

    Parameters
    ----------
    name : str
        A name from :func:`law_names`, or a plug-in's (:func:`lookup`).
    ctx : LawContext

    Returns
    -------
    TrackingLaw

    Raises
    ------
    ValueError
        If no law of that name can be found (the message lists those that are).
    """
    return lookup("law", name).from_context(ctx)


# --- the flatness law ----------------------------------------------------------------------


@register_law("flatness")
class FlatnessLaw:
    """The paper's law: eq. (27) on the flat outputs, then the endogenous inputs (eq. 28).

    With the start-up guard of :func:`flatlab.tracking.direction_guard` near rest and the
    limits of :class:`~flatlab.tracking.ControllerConfig`
    (:func:`flatlab.tracking.tracking_inputs` does the work).

    Parameters
    ----------
    rho0, rho1 : array_like, shape (robots, 2) or (2,)
        PD gains per robot and flat output.
    config : ControllerConfig, optional
    model : RobotParams, optional
        Needed only for wheel saturation.
    """

    #: The fused kernel implements exactly this law (and is chosen for it automatically).
    fusable = True

    def __init__(self, rho0, rho1, config: ControllerConfig | None = None,
                 model: RobotParams | None = None) -> None:
        self.rho0 = np.asarray(rho0, dtype=float)
        self.rho1 = np.asarray(rho1, dtype=float)
        self.config = ControllerConfig() if config is None else config
        self.model = RobotParams() if model is None else model

    @classmethod
    def from_context(cls, ctx: LawContext) -> FlatnessLaw:
        """The law with the context's gains, settings and model.

        Parameters
        ----------
        ctx : LawContext

        Returns
        -------
        FlatnessLaw
        """
        if ctx.options:
            raise ValueError(f"law 'flatness' takes no options, got {sorted(ctx.options)}")
        return cls(ctx.rho0, ctx.rho1, ctx.config, ctx.model)

    def gains(self, robots) -> tuple[np.ndarray, np.ndarray]:
        """``(rho0, rho1)`` of ``robots`` (an index array, a slice, or ``None`` for all).

        Parameters
        ----------
        robots : array_like of int, slice or None

        Returns
        -------
        rho0, rho1 : ndarray
        """
        if robots is None or self.rho0.ndim == 1:
            return self.rho0, self.rho1
        return self.rho0[robots], self.rho1[robots]

    def __call__(self, state, ref, robots=None, direction=None, extra=None) -> LawOutput:
        r0, r1 = self.gains(robots)
        return tracking_inputs(state, ref, r0, r1, self.config, self.model, extra, direction)
