"""Simulate robots and formations: the library's entry points of the continuous schedule.

:func:`simulate_formation` is :func:`flatlab.sim.loop.run` of a continuous
:class:`~flatlab.sim.loop.Setup`: the fused kernel where it applies, RK4 with the law in
every stage elsewhere (:mod:`flatlab.sim.continuous`). :func:`simulate_tracking` runs
robots without a formation (one plan each) on the same schedule. The plant, the result
types and the integrator are those of :mod:`flatlab.sim.continuous`, re-exported here
with the open-loop runners of :mod:`flatlab.openloop`, so code written against
``flatlab.simulate`` keeps working.
"""

from __future__ import annotations

from .openloop import OpenLoopFormation, open_loop_formation, simulate_open_loop, slot_trajectories
from .sim.continuous import (
    DEFAULT_DT,
    FOLLOWER_FRAME_DT,
    PLANTS,
    FormationResult,
    Plant,
    TrackingResult,
    closed_loop_rhs,
    formation_initial_state,
    formation_stage,
    half_step_grid,
    rk4,
    rk4_step,
    simulate_tracking,
    time_grid,
)
from .sim.loop import Setup, run
from .sim.parts import TrackingLaw
from .tracking import ControllerConfig

__all__ = [
    "rk4",
    "rk4_step",
    "formation_stage",
    "time_grid",
    "half_step_grid",
    "Plant",
    "TrackingResult",
    "closed_loop_rhs",
    "simulate_tracking",
    "PLANTS",
    "DEFAULT_DT",
    "FOLLOWER_FRAME_DT",
    "FormationResult",
    "simulate_formation",
    "simulate_open_loop",
    "OpenLoopFormation",
    "slot_trajectories",
    "open_loop_formation",
    "formation_initial_state",
]


def simulate_formation(
    formation,
    *,
    duration: float | None = None,
    dt: float | None = None,
    initial=None,
    plant: Plant | str = "kinematic",
    config: ControllerConfig | None = None,
    law: TrackingLaw | None = None,
    follower_law=None,
    fuse: bool = True,
) -> FormationResult:
    """Simulate a whole formation, optionally many trials at once.

    Parameters
    ----------
    formation : flatlab.formation.Formation
    duration : float, optional
        From the leader trajectory's ``t0``; default its duration.
    dt : float, optional
        RK4 step, s. Default 0.01; 0.002 with ``bearing_frame="follower"``,
        whose reference moves with the follower's own heading: that loop is
        stiff near ``v = v_floor`` and RK4 at 0.01 s lets on-slot followers
        drift by about 1 cm.
    initial : array_like, shape (robots, 3|4|5) or (batch, robots, 3|4|5), optional
        Initial poses (or full states) in :attr:`Formation.names` order.
        Default: every robot on its planned reference. A leading batch axis
        runs independent trials in the same integration.
    plant : Plant or {"kinematic", "dynamic"}
    config : ControllerConfig, optional
    law : flatlab.sim.parts.TrackingLaw, optional
        The tracking law of every robot (:func:`flatlab.sim.parts.make_law`); default the
        flatness law with the formation's gains (then the fused kernel is used where
        it applies).
    follower_law : callable, optional
        The followers' formation law (:func:`flatlab.sim.continuous.formation_stage`);
        default: slot tracking.
    fuse : bool
        Use the fused kernel where it applies (the ``"fused"`` backend,
        :func:`flatlab.sim.fused.fusable`); ``False`` runs the general path (the
        ``"continuous"`` backend), to compare the two.

    Returns
    -------
    FormationResult
        Arrays shaped ``(n, [batch,] robots, ...)``.
    """
    setup = Setup(formation, plant=Plant(plant) if isinstance(plant, str) else plant,
                  config=config, law=law, follower_law=follower_law, dt=dt, duration=duration)
    return run(setup, initial=initial, backend="auto" if fuse else "continuous")
