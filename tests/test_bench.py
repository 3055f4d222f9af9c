"""The benchmark cases run on tiny sizes and flatlab agrees with the baselines; the fused
simulation kernel equals the general path. No assertion here is about wall-clock time."""

from __future__ import annotations

import json

import numpy as np
import pytest

import flatlab.sim.continuous as sim  # the continuous schedule, where the fused kernel is chosen
import flatlab.sim.fused as fused  # the fused kernel itself
from flatlab import bench, cli, paper
from flatlab.flatness import state_to_flat
from flatlab.formation import Follower, Formation
from flatlab.simulate import (
    Plant,
    closed_loop_rhs,
    formation_initial_state,
    half_step_grid,
    rk4,
    simulate_formation,
    simulate_tracking,
    time_grid,
)
from flatlab.tracking import ControllerConfig, FlatGains
from flatlab.trajectory import PolynomialTrajectory, rest_to_rest

# --- plan_many / TrajectoryBatch ------------------------------------------------------------


def test_plan_many_rest_to_rest_equals_rest_to_rest():
    start, goal = bench._rest_problem(5)
    batch = bench.plan_many(start, goal, 15.0)
    t = np.concatenate([np.linspace(0, 15, 301), [-1.0, 16.0]])
    flags = batch.flag(t, 3)
    state, inputs = batch.state(t[:301])
    for i in range(5):
        tr = rest_to_rest(start[i], goal[i], 15.0)
        np.testing.assert_allclose(batch.coefficients[i], tr.coefficients, rtol=1e-12,
                                   atol=1e-15)
        np.testing.assert_allclose(flags[:, i], tr.flag(t, 3), rtol=1e-10, atol=1e-14)
        s, u = tr.state(t[:301])
        np.testing.assert_allclose(state[:, i], s, atol=1e-12)
        np.testing.assert_allclose(inputs[:, i], u, atol=1e-12)
        assert batch.trajectory(i).tf == 15.0


def test_plan_many_general_boundary_conditions_meet_them():
    x0, u0, xf, uf = bench.general_boundary_conditions(4, seed=3)
    f0, ff = state_to_flat(x0, u0), state_to_flat(xf, uf)
    batch = bench.plan_many(f0, ff, 15.0)
    assert batch.coefficients.shape == (4, 2, 6)
    ends = batch.flag([0.0, 15.0], 2)
    np.testing.assert_allclose(ends[0], f0, atol=1e-12)
    np.testing.assert_allclose(ends[1], ff, atol=1e-10)
    for i in range(4):
        ref = PolynomialTrajectory.from_boundary(0.0, 15.0, f0[i], ff[i])
        np.testing.assert_allclose(batch.coefficients[i], ref.coefficients, rtol=1e-10,
                                   atol=1e-14)
    # the manoeuvres keep moving forward (no cusp): the turn rate is defined throughout
    state, _ = batch.state(np.linspace(0, 15, 301))
    assert state[..., 3].min() > 0.01


@pytest.mark.parametrize("start, goal, duration", [
    (np.zeros((2, 2)), np.zeros((3, 2)), 1.0),
    (np.zeros(2), np.zeros(2), 1.0),
    (np.zeros((2, 2)), np.ones((2, 2)), 0.0),
    (np.zeros((2, 2)), np.ones((2, 2)), np.inf),
])
def test_plan_many_rejects_bad_input(start, goal, duration):
    with pytest.raises(ValueError):
        bench.plan_many(start, goal, duration)


# --- planning case ------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["rest", "general"])
def test_planning_case_agrees_with_point_to_point(kind):
    r = bench.planning_case(2, kind, baseline_robots=1, ocp=(kind == "rest"), repeat=1,
                            samples=151)
    m = r["methods"]
    expected = {"flatlab (batched)", "flatlab (per robot)", "point_to_point + eval"}
    if kind == "rest":
        expected.add("solve_ocp (collocation, 11 points)")
    assert set(m) == expected
    assert r["robots"] == 2 and m["point_to_point + eval"]["robots_timed"] == 1
    # the same polynomial: flatlab's and python-control's plans coincide
    assert r["flatlab_vs_point_to_point_max_diff"] < 1e-9
    # both are exact: replaying their inputs through the ODE follows the plan to the goal.
    # 1e-8 m is the replay's own accuracy (solve_ivp at rtol 1e-10 / atol 1e-12 over a 1.6 m,
    # 15 s path gives ~1e-10 m) with margin; the plans themselves agree to rounding (~1e-14 m).
    # python-control's plan is replayed from its first sample after rest: at v = 0 its omega
    # is 0/0 of rounded least-squares coefficients, which would add a CPU-dependent ~1e-7 m.
    for name in ("flatlab (batched)", "flatlab (per robot)", "point_to_point + eval"):
        assert m[name]["consistency"] < 1e-8, name
        assert m[name]["goal_miss"] < 1e-8, name
    if kind == "rest":  # the collocated optimal control misses the goal by its discretisation
        ocp = m["solve_ocp (collocation, 11 points)"]
        assert ocp["converged"]
        assert 1e-4 < ocp["goal_miss"] < 0.05
    for name, ratio in r["ratios"].items():
        assert ratio > 0 and np.isfinite(ratio), name
    json.dumps(r)


def test_planning_case_rejects_unknown_kind():
    with pytest.raises(ValueError, match="kind"):
        bench.planning_case(1, "sideways")


# --- closed loop --------------------------------------------------------------------------


def test_formation_of_paper_and_rows():
    fm, init = bench.formation_of(3)
    assert fm.names == paper.formation().names
    np.testing.assert_array_equal(init, paper.table2_initial_poses())
    fm, init = bench.formation_of(12)
    assert fm.n_robots == 12 and init.shape == (12, 3)
    assert fm.depth.max() == 1
    assert np.all(np.isfinite(init))


def test_python_control_formation_structure():
    fm, _ = bench.formation_of(3)
    sys_ = bench.python_control_formation(fm)
    assert sys_.nstates == 12 and sys_.ninputs == 18 and sys_.noutputs == 12


def test_closed_loop_case_accuracies():
    r = bench.closed_loop_case(3, repeat=1, duration=2.0)
    m = r["methods"]
    flat = m["flatlab simulate_formation (RK4, dt = 0.01 s)"]
    # flatlab at dt = 0.01 is no less accurate than the baselines at their defaults
    assert flat["error"] <= m["python-control interconnect, default tolerances"]["error"]
    assert flat["error"] <= m["solve_ivp RK45, default tolerances"]["error"]
    assert flat["error"] < 1e-3
    # the matched runs reach flatlab's accuracy (the ladder goes far enough)
    assert m["solve_ivp RK45, matched to flatlab"]["error"] <= flat["error"]
    assert m["solve_ivp RK45, tabulated references, matched to flatlab"]["error"] <= flat["error"]
    assert m["python-control interconnect, matched to flatlab"]["error"] <= flat["error"]
    # tabulated references are python-control's inputs: the same solutions
    for label in ("default tolerances", "matched to flatlab"):
        a = m[f"solve_ivp RK45, tabulated references, {label}"]["error"]
        b = m[f"python-control interconnect, {label}"]["error"]
        assert a == pytest.approx(b, rel=0.05), label
    assert r["robots"] == 3 and r["steps"] == 200
    json.dumps(r)


def test_formation_ode_is_the_simulated_closed_loop():
    from scipy.integrate import solve_ivp

    fm, init = bench.formation_of(3)  # off the slots: the guard and the omega clip act
    gaps = []
    for dt in (0.01, 0.0025):
        res = simulate_formation(fm, dt=dt, initial=init, duration=1.0)
        sol = solve_ivp(bench.formation_ode(fm), (0.0, 1.0), res.state[0].ravel(),
                        t_eval=res.t, **bench.REFERENCE_TOLERANCES)
        gaps.append(np.abs(sol.y.T.reshape(res.state.shape) - res.state).max(axis=(0, 1)))
    assert gaps[1][:2].max() < 1e-4 and gaps[1].max() < 1e-3
    assert np.all(gaps[1] < gaps[0] / 4)  # RK4 converges to the ODE's solution


# --- the fused kernel equals the general path --------------------------------------------


def _general(monkeypatch):
    monkeypatch.setattr(sim, "fusable", lambda **kw: False)  # the one fuse predicate


def _chain():
    fm = paper.formation(heading0=0.0, headingf=0.0)
    g = fm.gains
    return Formation(fm.trajectory, g[0], [Follower("a", 0.5, 0.3, g[1]),
                                           Follower("b", 0.4, -0.3, g[2], leader="a")])


@pytest.mark.parametrize("case", ["paper", "batch", "chain", "no-clip", "tight-clip", "settle"])
def test_fused_formation_equals_general_path(monkeypatch, case):
    rng = np.random.default_rng(0)
    fm, init = bench.formation_of(3)
    kw = {"dt": 0.01, "initial": init, "duration": 4.0}
    if case == "batch":
        kw["initial"] = init + rng.normal(scale=[0.05, 0.05, 0.3], size=(3, 3, 3))
    elif case == "chain":
        fm = _chain()
        kw.pop("initial")
    elif case == "no-clip":
        kw["config"] = ControllerConfig(omega_max=np.inf)
    elif case == "tight-clip":
        kw["config"] = ControllerConfig(omega_max=0.5)
    elif case == "settle":
        kw.update(dt=0.05, duration=20.0)
    fused = simulate_formation(fm, **kw)
    _general(monkeypatch)
    general = simulate_formation(fm, **kw)
    for name in ("state", "inputs", "reference", "error", "wheel_speeds", "distance_error"):
        np.testing.assert_allclose(getattr(fused, name), getattr(general, name), rtol=0,
                                   atol=1e-11, err_msg=name)
    np.testing.assert_array_equal(fused.guarded, general.guarded)
    np.testing.assert_array_equal(fused.clipped, general.clipped)


def test_fused_tracking_equals_general_path(monkeypatch):
    trajs = [rest_to_rest([0, 0], [1.5, 0.5], 15), rest_to_rest([0, 1], [1, 0], 10, heading0=0.0)]
    gains = FlatGains.from_pairs([2, 1], [9, 6])
    kw = {"dt": 0.01, "initial": [[0, 0, 0], [0, 1, 1]]}
    fused = simulate_tracking(trajs, gains, **kw)
    _general(monkeypatch)
    general = simulate_tracking(trajs, gains, **kw)
    np.testing.assert_allclose(fused.state, general.state, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fused.inputs, general.inputs, rtol=0, atol=1e-12)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_fused_kernel_is_independent_of_chunks_and_threads(backend):
    if backend == "numba":
        pytest.importorskip("numba")
    fm, init = bench.formation_of(9)
    x0 = formation_initial_state(fm, init)
    t = time_grid(2.0, 0.01)
    P, CS = fm._slot_basis(half_step_grid(t), 3)
    refs = fused.SlotReferences(P[..., :3], CS[..., :3], np.nan_to_num(fm.distances),
                               np.nan_to_num(fm.bearings), fm.rho0, fm.rho1, np.arange(9))
    cfg = ControllerConfig(v_floor=fm.v_floor)
    one = fused.fused_rk4(x0, t, refs, fm.rho0, fm.rho1, cfg, workers=1, backend=backend)
    for workers, chunk in ((1, 2), (2, 8192), (3, 2)):
        other = fused.fused_rk4(x0, t, refs, fm.rho0, fm.rho1, cfg, workers=workers, chunk=chunk,
                               backend=backend)
        np.testing.assert_array_equal(other, one)
    # and it is the general path's integration
    planned = fm.planned_jets(half_step_grid(t), 3)[..., :3]
    general = rk4(closed_loop_rhs(Plant(), planned, fm.rho0, fm.rho1, cfg), x0, t)
    np.testing.assert_allclose(one, general, rtol=0, atol=1e-12)


def test_fused_kernel_leaves_its_input_alone():
    fm = Formation(paper.leader_trajectory(), paper.formation().leader_gains, ())
    x0 = formation_initial_state(fm, [[0.1, 0.0, 0.2]])
    before = x0.copy()
    t = time_grid(1.0, 0.01)
    P, CS = fm._slot_basis(half_step_grid(t), 3)
    refs = fused.SlotReferences(P[..., :3], CS[..., :3], np.zeros(1), np.zeros(1), fm.rho0,
                               fm.rho1, np.arange(1))
    X = fused.fused_rk4(x0, t, refs, fm.rho0, fm.rho1, ControllerConfig(), chunk=1)
    np.testing.assert_array_equal(x0, before)  # a one-agent chunk once integrated in place
    np.testing.assert_array_equal(X[0], before)


def test_fused_kernel_reports_a_blow_up():
    fm, _ = bench.formation_of(3)
    x0 = formation_initial_state(fm)
    x0[0, 3] = np.inf
    t = time_grid(0.1, 0.01)
    P, CS = fm._slot_basis(half_step_grid(t), 3)
    refs = fused.SlotReferences(P[..., :3], CS[..., :3], np.nan_to_num(fm.distances),
                               np.nan_to_num(fm.bearings), fm.rho0, fm.rho1, np.arange(3))
    with pytest.raises(FloatingPointError, match="non-finite"), np.errstate(all="ignore"):
        fused.fused_rk4(x0, t, refs, fm.rho0, fm.rho1, ControllerConfig())


def test_slot_basis_gives_the_planned_slots():
    fm = paper.formation(headingf=0.5)
    t = np.linspace(-1.0, 17.0, 361)
    P, CS = fm._slot_basis(t, 2)
    ref = fm.planned_jets(t, 2)
    a = np.nan_to_num(fm.distances * np.cos(fm.bearings))[:, None]
    b = np.nan_to_num(fm.distances * np.sin(fm.bearings))[:, None]
    x = P[:, None, 0] - a * CS[:, None, 0] + b * CS[:, None, 1]
    y = P[:, None, 1] - b * CS[:, None, 0] - a * CS[:, None, 1]
    np.testing.assert_allclose(x, ref[..., 0, :], atol=1e-14)
    np.testing.assert_allclose(y, ref[..., 1, :], atol=1e-14)


# --- scaling, throughput, report ---------------------------------------------------------


@pytest.fixture(scope="module")
def tiny_results():
    results = {
        "machine": bench.machine_info(),
        "quick": True,
        "planning": [bench.planning_case(1, "rest", baseline_robots=1, samples=51, repeat=1,
                                         accuracy=False)],
        "closed_loop": [bench.closed_loop_case(3, repeat=1, duration=0.5,
                                               python_control=False)],
        "throughput": bench.numpy_throughput(n=256, repeat=8),
        "scaling": bench.scaling_case(robots=(1, 3), batches=((2, 3),), steps=10,
                                      general_steps=5, repeat=1),
        "seconds": 1.0,
    }
    results["kernel_floor"] = bench.kernel_cost(results["throughput"], 256)
    return results


def test_scaling_case_rows(tiny_results):
    sc = tiny_results["scaling"]
    assert [r["robots"] for r in sc["rows"]] == [1, 3]
    for r in sc["rows"]:
        for key in ("kernel_1_process", "kernel_all_cores", "simulate_formation",
                    "general_path"):
            assert r[key] > 0, key
    assert sc["batches"][0]["trials"] == 2 and sc["batches"][0]["kernel_all_cores"] > 0


def test_throughput_and_kernel_floor(tiny_results):
    th, fl = tiny_results["throughput"], tiny_results["kernel_floor"]
    for key in ("call_ns", "pass_ns_per_element", "tan_ns_per_element", "gflops_matmul",
                "references_ns_per_agent"):
        assert th[key] >= 0 and np.isfinite(th[key]), key
    assert fl["numpy_floor"] > fl["arithmetic"] > 0
    assert fl["passes_per_step"] == 170 and fl["tan_per_step"] == 4


def test_machine_info_keys():
    m = bench.machine_info()
    assert {"cpu", "cores", "python", "numpy", "scipy", "control"} <= set(m)
    assert m["cores"] >= 1


def test_format_report_and_plot(tiny_results):
    import matplotlib

    matplotlib.use("Agg")
    text = bench.format_report(tiny_results)
    for heading in ("Planning", "Closed loop", "Scaling", "numpy on this machine"):
        assert heading in text
    fig = bench.plot_scaling(tiny_results)
    ax = fig.axes[0]
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    assert "robot-step" in ax.get_ylabel()
    json.dumps(tiny_results)


def test_cli_bench_prints_the_report_or_json(monkeypatch, capsys, tiny_results):
    calls = []

    def fake_run(quick=False, progress=None):
        calls.append(quick)
        return tiny_results

    monkeypatch.setattr(bench, "run", fake_run)
    assert cli.main(["bench", "--quick"]) == 0
    assert "Closed loop" in capsys.readouterr().out
    assert cli.main(["bench", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["quick"] is True and calls == [True, False]
