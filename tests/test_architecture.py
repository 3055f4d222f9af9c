"""The engine's parts: the worked example of docs/architecture.md, the registries, and that
swapping a part for an equal one changes nothing."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import numpy as np
import pytest

from flatlab import paper
from flatlab.engine import (
    LAWS,
    SAMPLED_PLANTS,
    ContinuousPlant,
    FlatnessLaw,
    LawContext,
    SampledPlant,
    TrackingLaw,
    make_law,
    register_law,
    register_plant,
)
from flatlab.params import RobotParams
from flatlab.robust import DynamicPlant, RobustResult, RobustSetup, simulate_robust
from flatlab.sim.loop import Setup, run
from flatlab.sim.parts import Recorder
from flatlab.simulate import (
    FormationResult,
    Plant,
    simulate_formation,
    simulate_tracking,
)
from flatlab.summary import Summary, summarize
from flatlab.tracking import ControllerConfig

DOC = Path(__file__).resolve().parents[1] / "docs" / "architecture.md"


def _blocks(kind: str) -> list[str]:
    return re.findall(rf"^```{kind}\n(.*?)^```$", DOC.read_text(), re.S | re.M)


@pytest.fixture
def clean_registry():
    laws, plants = dict(LAWS), dict(SAMPLED_PLANTS)
    yield
    LAWS.clear()
    LAWS.update(laws)
    SAMPLED_PLANTS.clear()
    SAMPLED_PLANTS.update(plants)


def _run_example(index: int, marker: str) -> dict:
    """Execute the page's ``index``-th python block; it must print the text block holding
    ``marker``. Returns the block's names."""
    out = io.StringIO()
    scope: dict = {"__name__": f"example_{index}"}
    with contextlib.redirect_stdout(out):
        exec(compile(_blocks("python")[index], str(DOC), "exec"), scope)
    printed = [b for b in _blocks("text") if marker in b]
    assert printed, "the page shows the example's output"
    assert out.getvalue().strip() == printed[0].strip()
    return scope


def test_worked_example_runs_and_prints_what_the_page_says(clean_registry):
    scope = _run_example(0, "bounded_flatness:")
    # the new law is registered, runs, converges and respects its bound
    assert "bounded_flatness" in LAWS
    bounded = scope["bounded"]
    assert np.all(bounded.final_error < 1e-3)
    assert np.abs(bounded.inputs[..., 0]).max() <= 0.2 + 1e-12
    assert np.abs(scope["paper_law"].inputs[..., 0]).max() > 1.0  # the bound was active


def test_recorder_example_runs_and_matches_the_histories():
    """The recorder of docs/architecture.md prints what the page says, and its settling times
    are those computed from the full histories of the same runs (every step kept)."""
    scope = _run_example(1, "settled within 1 cm")
    fm, start = scope["fm"], scope["start"]
    for plant in ("kinematic", "dynamic"):
        rec = scope["SettleRecorder"](band=0.01)
        res = run(Setup(fm, plant=plant), initial=start, recorders=[rec])
        err = np.hypot(res.error[..., 0], res.error[..., 1])  # (n, robots), every step
        for i in range(fm.n_robots):
            out_idx = np.flatnonzero(err[:, i] > 0.01)
            expect = 0.0 if out_idx.size == 0 else res.t[min(out_idx[-1] + 1, len(res.t) - 1)]
            assert np.squeeze(rec.last_out)[i] == expect, (plant, i)
        assert np.squeeze(rec.last_out)[1:].min() > 0.5  # the followers start off their slots


def test_summary_is_a_recorder_of_every_step_whatever_is_kept():
    """Summary fed through run(recorders=) equals the run's metrics, on both schedules, also
    when only every 25th sample is kept."""
    fm = paper.formation()
    start = paper.table2_initial_poses()
    for plant in ("kinematic", "dynamic"):
        setup = Setup(fm, plant=plant)
        full = run(setup, initial=start)
        shape = full.guarded.shape[1:]
        rec = Summary(shape)
        thinned = run(setup, initial=start, every=25, recorders=[rec])
        assert len(thinned.t) < len(full.t) / 20
        for key, value in rec.metrics().items():
            # the same sums over the same steps in the same order: equal to the last bit
            np.testing.assert_array_equal(value, full.metrics[key], err_msg=f"{plant} {key}")
            np.testing.assert_array_equal(value, thinned.metrics[key], err_msg=f"{plant} {key}")
    assert isinstance(Summary((1,)), Recorder)


def test_builtin_parts_satisfy_their_protocols():
    fm = paper.formation()
    assert isinstance(FlatnessLaw(fm.rho0, fm.rho1), TrackingLaw)
    assert isinstance(Plant("kinematic"), ContinuousPlant)
    assert isinstance(Plant("dynamic"), ContinuousPlant)
    assert issubclass(RobustResult, FormationResult)
    assert LAWS["flatness"] is FlatnessLaw
    assert SAMPLED_PLANTS["dynamic"] is DynamicPlant


def test_registry_rejects_bad_registrations(clean_registry):
    with pytest.raises(ValueError, match="identifier"):
        register_law("not a name")
    with pytest.raises(TypeError, match="from_context"):
        register_law("no_factory")(type("NoFactory", (), {}))
    with pytest.raises(ValueError, match="already registered"):
        register_law("flatness")(type("Other", (), {"from_context": classmethod(lambda c, x: c)}))
    with pytest.raises(TypeError, match="from_setup"):
        register_plant("no_factory")(type("NoFactory", (), {}))


def test_make_law_names_the_choices():
    fm = paper.formation()
    with pytest.raises(ValueError, match=r"law must be one of \(.*'flatness'.*got 'nope'"):
        make_law("nope", LawContext(fm.rho0, fm.rho1))
    with pytest.raises(ValueError, match="takes no options"):
        make_law("flatness", LawContext(fm.rho0, fm.rho1, options={"k": 1.0}))


def test_flatness_law_as_a_part_equals_the_default_fused_run():
    """The flatness law as a part, on the general path, gives the fused kernel's numbers."""
    fm = paper.formation()
    start = paper.table2_initial_poses()
    fused = simulate_formation(fm, initial=start, duration=16.0)
    cfg = ControllerConfig(v_floor=fm.v_floor)
    general = simulate_formation(fm, initial=start, duration=16.0, fuse=False,
                                 law=FlatnessLaw(fm.rho0, fm.rho1, cfg))
    assert np.max(np.abs(fused.state - general.state)) < 1e-11
    assert np.max(np.abs(fused.inputs - general.inputs)) < 1e-9


def test_flatness_law_as_a_part_in_tracking_and_sampled_runs():
    tr = paper.leader_trajectory()
    g = paper.formation().leader_gains
    start = [0.05, -0.05, 0.0]
    a = simulate_tracking(tr, g, initial=start, duration=16.0)
    b = simulate_tracking(tr, g, initial=start, duration=16.0,
                          law=FlatnessLaw(g.rho0, g.rho1))
    assert np.max(np.abs(a.state - b.state)) < 1e-11
    setup = RobustSetup(paper.formation(), duration=6.0)
    fm = setup.formation
    c = simulate_robust(setup, 2, seed=3)
    d = simulate_robust(setup, 2, seed=3, law=FlatnessLaw(fm.rho0, fm.rho1, setup.config,
                                                           setup.nominal))
    np.testing.assert_array_equal(c.state, d.state)


def test_streamed_metrics_equal_metrics_of_the_histories():
    """The sampled recorder accumulates what flatlab.summary computes from histories."""
    res = simulate_robust(RobustSetup(paper.formation(), duration=5.0), 2, seed=1,
                          initial=paper.table2_initial_poses())
    again = summarize(res)
    for key, value in again.items():
        np.testing.assert_allclose(res.metrics[key], value, rtol=1e-12, atol=1e-15, err_msg=key)
    cont = simulate_formation(paper.formation(), initial=paper.table2_initial_poses())
    assert set(again) <= set(cont.metrics) | {"effort"}
    assert cont.metrics["final_tracking_error"].shape == (3,)


def test_a_new_sampled_plant_is_one_class_and_a_name(clean_registry):
    @register_plant("weak_left_motor")
    class WeakLeftMotor:
        """flatlab's dynamic plant whose left motors deliver 70 % of the commanded torque."""

        def __init__(self, inner: DynamicPlant):
            self.inner = inner

        @classmethod
        def from_setup(cls, setup, true, r_wheels):
            return cls(DynamicPlant.from_setup(setup, true, r_wheels))

        def start(self, x0):
            return self.inner.start(x0)

        def pose(self, state):
            return self.inner.pose(state)

        def wheel_rates(self, state):
            return self.inner.wheel_rates(state)

        @property
        def torque_limit(self):
            return self.inner.torque_limit

        def step(self, state, tau, h):
            return self.inner.step(state, tau * np.array([1.0, 0.7]), h)

    inner = DynamicPlant(RobotParams(), np.full((1, 3, 2), RobotParams().r))
    assert isinstance(inner, SampledPlant)
    assert isinstance(WeakLeftMotor(inner), SampledPlant)
    setup = RobustSetup(paper.formation(), duration=8.0)
    nominal = simulate_robust(setup, 1)
    weak = simulate_robust(setup, 1, plant="weak_left_motor")
    # the loop closes around the weak motors (errors stay small) but they are not the same
    assert np.all(weak.metrics["max_tracking_error"] < 0.05)
    assert np.all(weak.metrics["max_tracking_error"][0] > nominal.metrics["max_tracking_error"][0])
    with pytest.raises(ValueError, match="plant must be one of"):
        simulate_robust(setup, 1, plant="nope")
