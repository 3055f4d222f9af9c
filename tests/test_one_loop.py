"""One loop: every run goes through flatlab.loop.run, a sweep's trial 0 is the nominal run on
every plant and with every law, output_dt changes only what is recorded, one name and sign per
metric, one fuse predicate, and plug-in laws and plants."""

from __future__ import annotations

import json
import sys
import textwrap

import numpy as np
import pytest
from scenarios import follower, leader

from flatlab import paper
from flatlab.cli import main
from flatlab.engine import LAWS, SAMPLED_PLANTS, lookup
from flatlab.kernel import fusable
from flatlab.limits import streams
from flatlab.loop import Setup, backend_for, run, sweep
from flatlab.run import build_setup, run_monte_carlo, run_scenario, summary
from flatlab.scenario import ScenarioError, loads_scenario
from flatlab.summary import METRICS, summarize

# A short formation with a start-up transient (so every law has something to do), offsets
# that make the guard and the formation errors non-trivial, and a seeded sweep of one trial.
BASE = (
    "dt = 0.02\n"
    + leader(4.0)
    + "initial = [0.03, -0.02, 0.2]\n"
    + follower("f1", distance=0.5, bearing=0.3)
    + "initial = [-0.5, -0.1, 0.1]\n"
)
MC = "\n[monte_carlo]\ntrials = 1\nseed = 5\n"
UNCERTAIN = "\n[uncertainty]\nr = 0.02\nm = 0.1\n[noise]\npose = [0.001, 0.001, 0.002]\n"
LAW_TABLES = {
    "flatness": "",
    "kanayama": '\n[controller]\nlaw = "kanayama"\n',
    "linearized": '\n[controller]\nlaw = "linearized"\n',
    "dfl_qp": '\n[controller]\nlaw = "dfl_qp"\n',
    "desai": '\n[formation]\nfollower_law = "desai"\n',
}
PLANTS = {"dynamic": '\n[plant]\nmodel = "dynamic"\n',
          "mujoco": '\n[plant]\nmodel = "mujoco"\n[robot]\ntorque_max = 2.0\n'}


def _scenario(plant: str, law: str, extra: str = ""):
    if plant == "mujoco":
        pytest.importorskip("mujoco", reason="the MuJoCo plant needs 'flatlab[mujoco]'")
    return loads_scenario(BASE + LAW_TABLES[law] + PLANTS[plant] + UNCERTAIN + MC + extra)


@pytest.mark.parametrize("law", list(LAW_TABLES))
@pytest.mark.parametrize("plant", ["dynamic", "mujoco"])
def test_the_nominal_run_is_trial_0_of_its_own_sweep(plant, law):
    # Before the one loop, a MuJoCo sweep ran the flatness law whatever [controller] said.
    sc = _scenario(plant, law)
    _, nominal = run_scenario(sc)
    mc = run_monte_carlo(sc)
    for key, value in nominal.metrics.items():
        if key in mc.metrics:  # the same draws, the same law, the same plant: equal to rounding
            np.testing.assert_allclose(mc.metrics[key][0], value, rtol=1e-12, atol=1e-15,
                                       err_msg=key)
    assert set(METRICS) - {"effort"} <= set(nominal.metrics)


@pytest.mark.parametrize("plant", ["dynamic", "mujoco"])
def test_output_dt_changes_the_recording_and_nothing_else(plant):
    # Before, on MuJoCo output_dt = 0.1 reported dt = 0.1 and summarised the thinned samples.
    fine = _scenario(plant, "flatness")
    coarse = loads_scenario(BASE.replace("dt = 0.02\n", "dt = 0.02\noutput_dt = 0.1\n")
                            + PLANTS[plant] + UNCERTAIN + MC)
    _, rf = run_scenario(fine)
    _, rc = run_scenario(coarse)
    assert len(rc.t) == 41 and len(rf.t) == 201  # 200 steps of 0.02 s, every 5th kept
    df, dc = summary(fine, rf), summary(coarse, rc)
    assert dc["scenario"]["dt"] == df["scenario"]["dt"] == 0.02
    assert dc["scenario"]["output_dt"] == pytest.approx(0.1)
    assert dc["robots"] == df["robots"]  # every summary over every step, bit for bit
    assert dc.get("collisions") == df.get("collisions")


def test_metrics_and_json_share_names_and_signs():
    sc = loads_scenario(paper_scenario_text())
    _, res = run_scenario(sc)
    doc = summary(sc, res)
    # the paper's follower 2 ends with a positive distance error, follower 1 with a negative
    # one (Table 2's slots): the signs must survive in both places
    for i, row in enumerate(doc["robots"]):
        for key, value in row.items():
            if key in METRICS:
                assert value == pytest.approx(float(res.metrics[key][i]), rel=1e-12, abs=0), key
    signs = {np.sign(r["final_distance_error"]) for r in doc["robots"][1:]}
    assert signs == {-1.0, 1.0}
    assert set(doc["robots"][1]) - {"name", "role", "final_pose", "leader"} <= set(METRICS)


def paper_scenario_text() -> str:
    from pathlib import Path

    import flatlab

    return (Path(flatlab.__file__).parents[1] / "examples" / "paper.toml").read_text()


def test_monte_carlo_statistics_use_the_same_names():
    sc = _scenario("dynamic", "flatness")
    doc = json.loads(json.dumps(run_monte_carlo(sc).to_json()))
    for row in doc["robots"]:
        assert set(row) - {"name"} <= set(METRICS)
        assert "max_wheel_speed" in row  # was "peak_wheel_speed" here, another name in robots[]


def test_the_memory_estimate_asks_the_same_fuse_predicate(monkeypatch):
    pytest.importorskip("numba")
    monkeypatch.setenv("FLATLAB_KERNEL", "numba")
    text = BASE.replace("dt = 0.02\n", "dt = 0.02\noutput_dt = 0.2\n")
    assert streams(loads_scenario(text))
    for law in ("kanayama", "desai"):  # before, streams() ignored the law: these cannot stream
        sc = loads_scenario(text + LAW_TABLES[law])
        assert not streams(sc)
        assert not build_setup(sc).fusable
    assert build_setup(loads_scenario(text)).fusable
    assert not fusable(plant="kinematic", saturate_wheels=True)
    assert not fusable(plant="dynamic")


def test_backends_are_chosen_by_supports():
    fm = paper.formation()
    default = Setup(fm)
    assert backend_for(default).name == "fused"
    # the flatness law passed explicitly with the formation's gains is the kernel's law too
    explicit = Setup(fm, law=LAWS["flatness"](fm.rho0, fm.rho1, default.config))
    assert backend_for(explicit).name == "fused"
    other = Setup(fm, law=LAWS["flatness"](fm.rho0 * 2, fm.rho1, default.config))
    assert backend_for(other).name == "continuous"
    assert backend_for(Setup(fm, plant="dynamic")).name == "sampled"
    with pytest.raises(ValueError, match="backend 'fused' cannot run"):
        backend_for(Setup(fm, plant="dynamic"), "fused")
    with pytest.raises(ValueError, match="backend must be"):
        backend_for(default, "gpu")
    # the general path and the fused kernel agree to rounding
    start = paper.table2_initial_poses()
    a = run(Setup(fm, duration=6.0), initial=start)
    b = run(Setup(fm, duration=6.0), initial=start, backend="continuous")
    assert np.abs(a.state - b.state).max() < 1e-11


def test_a_sweep_needs_the_sampled_schedule():
    with pytest.raises(ValueError, match="sampled schedule"):
        sweep(Setup(paper.formation()), 3)
    with pytest.raises(ValueError, match="trials: perturbed trials"):
        run(Setup(paper.formation()), trials=2)
    with pytest.raises(ValueError, match="plant must be one of"):
        Setup(paper.formation(), plant="hovercraft")
    # a sampled setup holds its own dt, duration and config: a different one is not ignored
    from flatlab.robust import RobustSetup

    sampled = RobustSetup(paper.formation(), dt=0.01, duration=5.0)
    assert Setup(paper.formation(), plant="dynamic", sampled=sampled, dt=0.01).dt == 0.01
    with pytest.raises(ValueError, match=r"dt: 0.02 differs from sampled.dt = 0.01"):
        Setup(paper.formation(), plant="dynamic", sampled=sampled, dt=0.02)


# --- plug-ins ---------------------------------------------------------------------------------

PLUGIN = textwrap.dedent('''
    """A user's own law and plant, in a package flatlab knows nothing about."""
    import numpy as np

    from flatlab.robust import DynamicPlant
    from flatlab.tracking import endogenous_inputs, flat_feedback


    class SlowFlatness:
        """The flatness law with its flat-space acceleration scaled by ``scale``."""

        OPTIONS = {"scale": ("factor on delta", 0.0, False)}

        def __init__(self, ctx):
            self.rho0, self.rho1, self.config = ctx.rho0, ctx.rho1, ctx.config
            self.scale = float(ctx.options.get("scale", 0.5))

        @classmethod
        def from_context(cls, ctx):
            return cls(ctx)

        def __call__(self, state, ref, robots, direction=None, extra=None):
            r0 = self.rho0 if robots is None else self.rho0[robots]
            r1 = self.rho1 if robots is None else self.rho1[robots]
            theta, v = state[..., 2], state[..., 3]
            flag = np.stack([state[..., :2],
                             np.stack([v * np.cos(theta), v * np.sin(theta)], -1)], -1)
            delta = self.scale * flat_feedback(ref, flag, r0, r1)
            return endogenous_inputs(delta, state, self.config)


    class HalfTorque(DynamicPlant):
        """flatlab's dynamic plant whose motors deliver half the torque asked."""

        def step(self, state, tau, h):
            return super().step(state, 0.5 * tau, h)
''')


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    (tmp_path / "myrobots.py").write_text(PLUGIN)
    # an installed distribution advertising the same classes through flatlab's groups
    meta = tmp_path / "myrobots-1.0.dist-info"
    meta.mkdir()
    (meta / "METADATA").write_text("Metadata-Version: 2.1\nName: myrobots\nVersion: 1.0\n")
    (meta / "entry_points.txt").write_text(
        "[flatlab.laws]\nslow = myrobots:SlowFlatness\n"
        "[flatlab.plants]\nhalf_torque = myrobots:HalfTorque\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    laws, plants = dict(LAWS), dict(SAMPLED_PLANTS)
    yield tmp_path
    LAWS.clear()
    LAWS.update(laws)
    SAMPLED_PLANTS.clear()
    SAMPLED_PLANTS.update(plants)
    sys.modules.pop("myrobots", None)


@pytest.mark.parametrize("name", ["myrobots:SlowFlatness", "slow"])
def test_a_plugin_law_runs_from_a_scenario_file(plugin, name, capsys):
    text = BASE + f'\n[controller]\nlaw = "{name}"\n[controller."{name}"]\nscale = 0.25\n'
    path = plugin / "plug.toml"
    path.write_text(text)
    assert main(["simulate", str(path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    _, base = run_scenario(loads_scenario(BASE))
    slow = doc["robots"][0]["max_tracking_error"]
    # a quarter of the feedback: the start-up error lingers, and decays from its peak
    assert slow > 1.5 * float(base.metrics["max_tracking_error"][0])
    assert doc["robots"][0]["final_tracking_error"] < 0.8 * slow
    # its options are the class's own: a gain it does not declare is refused with the key
    bad = text.replace("scale = 0.25", "gain = 2.0")
    with pytest.raises(ScenarioError, match=r"controller\..*gain: law .* takes no option"):
        loads_scenario(bad)


@pytest.mark.parametrize("name", ["myrobots:HalfTorque", "half_torque"])
def test_a_plugin_plant_runs_from_python_and_a_scenario(plugin, name):
    assert lookup("plant", name).__name__ == "HalfTorque"
    sc = loads_scenario(BASE + f'\n[plant]\nmodel = "{name}"\n')
    _, half = run_scenario(sc)
    _, full = run_scenario(loads_scenario(BASE + '\n[plant]\nmodel = "dynamic"\n'))
    assert np.all(np.isfinite(half.state))
    assert not np.allclose(half.state, full.state)  # the plug-in's plant, not the built-in one
    # half the torque the computed-torque law asks for: the robots lag their plans
    err_half, err_full = (float(r.metrics["max_tracking_error"][0]) for r in (half, full))
    assert err_full < err_half < 1.0


def test_unknown_plugins_are_one_line_errors(plugin):
    for text, key in ((BASE + '\n[controller]\nlaw = "nowhere:Law"\n', "controller.law"),
                      (BASE + '\n[controller]\nlaw = "myrobots:Missing"\n', "controller.law"),
                      (BASE + '\n[plant]\nmodel = "nowhere.mod:Plant"\n', "plant.model"),
                      (BASE + '\n[plant]\nmodel = "myrobots:SlowFlatness"\n', "plant.model")):
        with pytest.raises(ScenarioError) as err:
            loads_scenario(text)
        assert err.value.key == key and "\n" not in str(err.value)
    with pytest.raises(ScenarioError, match="did you mean 'kanayama'"):
        loads_scenario(BASE + '\n[controller]\nlaw = "kanayma"\n')


def test_summaries_of_every_backend_are_the_summary_recorders():
    fm, start = paper.formation(), paper.table2_initial_poses()
    for setup in (Setup(fm, duration=5.0), Setup(fm, duration=5.0, plant="dynamic")):
        res = run(setup, initial=start)
        again = summarize(res)
        for key in set(res.metrics) & set(again):
            np.testing.assert_allclose(res.metrics[key], again[key], rtol=1e-12, atol=1e-15,
                                       err_msg=f"{setup.plant}: {key}")
