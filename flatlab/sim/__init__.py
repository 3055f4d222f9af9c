"""The closed loop and its parts: one loop, its backends, plants, sensors, actuators, recorders.

==================== ===================================================================
:mod:`.loop`         :class:`~flatlab.sim.loop.Setup`, :func:`~flatlab.sim.loop.run`,
                     :func:`~flatlab.sim.loop.sweep` and the backends: the one loop
:mod:`.parts`        the parts' interfaces, the registries of laws and plants, plug-ins,
                     the flatness law
:mod:`.continuous`   the continuous schedule (RK4 with the law in every stage), the
                     continuous plants, the result types
:mod:`.fused`        the fused RK4 kernel (numpy, numba) and the predicate of where it applies
:mod:`.sampled`      the sampled schedule: the dynamic plant, sensor, actuators, delay,
                     per-trial draws, Monte Carlo chunks
:mod:`.mujoco`       the ``"mujoco"`` sampled plant (MuJoCo contact physics), loaded on use
:mod:`.summary`      the per-robot summaries every run is reported by (the recorders)
==================== ===================================================================

The modules of this package import nothing above it (scenario files, outputs, the
command, the notebooks' helpers); the public wrappers :func:`flatlab.simulate.simulate_formation`,
:func:`flatlab.robust.simulate_robust` and :func:`flatlab.robust.monte_carlo` are built on
:func:`~flatlab.sim.loop.run` and :func:`~flatlab.sim.loop.sweep`.
"""
