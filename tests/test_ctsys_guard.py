"""The start-up guard in the python-control controller (``plan=`` / ``keep_direction=``)."""

from __future__ import annotations

import control as ct
import numpy as np

from flatlab import paper
from flatlab.ctsys import closed_loop_initial_state, flat_tracking_controller, formation_closed_loop
from flatlab.formation import Formation
from flatlab.simulate import simulate_formation
from flatlab.tracking import FlatGains


def _leader_only():
    fm = paper.formation()
    return Formation(fm.trajectory, fm.leader_gains, [])


def test_nlsys_controller_with_the_plan_drives_forwards_from_the_7_cm_start():
    fm = _leader_only()
    start = [[0.05, -0.05, 0.0]]
    t = np.linspace(0.0, 15.0, 751)
    final = {}
    for guard in (False, True):
        loop = formation_closed_loop(fm, keep_direction=guard)
        x0 = closed_loop_initial_state(loop, fm, start)
        r = ct.input_output_response(loop, t, 0, x0, solve_ivp_kwargs={"max_step": 0.02})
        v = r.outputs[list(loop.output_labels).index("leader_v")]
        final[guard] = (float(np.mean(v < -1e-3)), r.outputs[:2, -1])
    assert final[False][0] > 0.9  # the unguarded law tracks the whole line backwards
    assert final[True][0] == 0.0
    # and agrees with flatlab's own simulator, guard on
    sim = simulate_formation(fm, initial=start)
    np.testing.assert_allclose(final[True][1], sim.state[-1, 0, :2], atol=2e-4)


def test_without_a_plan_the_controller_is_unchanged():
    g = FlatGains.from_pairs([2, 1], [9, 6])
    a = flat_tracking_controller(g)
    b = flat_tracking_controller(g, plan=paper.leader_trajectory())
    rng = np.random.default_rng(5)
    for _ in range(20):
        u = rng.normal(size=9)
        u[8] = rng.uniform(-3, 3)
        x = np.array([rng.uniform(0.05, 0.5)])  # moving forwards faster than v_floor
        t = rng.uniform(0.0, 7.0)  # the plan speeds up: the guard could act, but does not bind
        np.testing.assert_array_equal(a.output(t, x, u), b.output(t, x, u))
    assert a.ninputs == b.ninputs == 9 and a.nstates == 1
