"""The compiled (numba) fused kernel equals the numpy one to rounding, guards and clip included."""

import numpy as np
import pytest

from flatlab import bench, kernel, paper
from flatlab import simulate as sim
from flatlab.formation import Follower, Formation
from flatlab.simulate import formation_initial_state, half_step_grid, time_grid
from flatlab.tracking import ControllerConfig, FlatGains
from flatlab.trajectory import rest_to_rest

numba = pytest.importorskip("numba")


def _both(fn):
    """``fn()`` under each backend (FLATLAB_KERNEL), as a dict."""
    out = {}
    with pytest.MonkeyPatch.context() as mp:
        for backend in kernel.BACKENDS:
            mp.setenv("FLATLAB_KERNEL", backend)
            out[backend] = fn()
    return out


def _slot_refs(fm, t, robot):
    P, CS = fm._slot_basis(half_step_grid(t), 3)
    return kernel.SlotReferences(
        P[..., :3],
        CS[..., :3],
        np.nan_to_num(fm.distances),
        np.nan_to_num(fm.bearings),
        fm.rho0,
        fm.rho1,
        robot,
    )


def _table_refs(fm, t, robot):
    return kernel.TableReferences(
        fm.planned_jets(half_step_grid(t), 3)[..., :3], fm.rho0, fm.rho1, robot
    )


def test_sincos_is_within_an_ulp_of_numpy():
    rng = np.random.default_rng(3)
    a = np.concatenate(
        [
            rng.uniform(-7, 7, 20000),
            rng.uniform(-1e5, 1e5, 20000),
            np.arange(-8, 9) * np.pi / 4,
            [0.0, -0.0, 1e-300],
        ]
    )
    f = numba.njit(kernel._py_sincos)
    s, c = np.array([f(x) for x in a]).T
    np.testing.assert_allclose(s, np.sin(a), rtol=0, atol=4.5e-16)
    np.testing.assert_allclose(c, np.cos(a), rtol=0, atol=4.5e-16)
    assert np.all(np.abs(s) <= 1) and np.all(np.abs(c) <= 1)


@pytest.mark.parametrize("refs", ["slot", "table"])
@pytest.mark.parametrize("omega_max", [5.0, 0.3, np.inf])
def test_backends_agree_with_guard_and_clip(refs, omega_max):
    # robots starting behind their slot (the start-up guard binds) with a turn-rate clip
    fm, init = bench.formation_of(12, spread=0.1)
    init = init.copy()
    init[:, 2] = np.linspace(-3.0, 3.0, len(init))  # some face away from their path
    x0 = formation_initial_state(fm, init)
    x0[:, 3] = 0.0
    t = time_grid(6.0, 0.01)
    robot = np.arange(fm.n_robots)
    ref = (_slot_refs if refs == "slot" else _table_refs)(fm, t, robot)
    cfg = ControllerConfig(v_floor=fm.v_floor, omega_max=omega_max)
    sigma = np.ones((2 * len(t) - 1, 1))
    got = {
        b: kernel.fused_rk4(
            x0, t, ref, fm.rho0, fm.rho1, cfg, record_inputs=True, direction=sigma, backend=b
        )
        for b in kernel.BACKENDS
    }
    (Xa, ua, ra), (Xb, ub, rb) = got["numba"], got["numpy"]
    np.testing.assert_allclose(Xa, Xb, rtol=0, atol=1e-10)
    np.testing.assert_allclose(ua, ub, rtol=0, atol=1e-8)
    np.testing.assert_allclose(ra, rb, rtol=0, atol=1e-8)
    # the cases are real: the guard turned robots, the clip bound (unless omega_max = inf)
    _, guarded, clipped = kernel.recorded_law(Xa, ua, ra, cfg)
    assert guarded.any()
    assert clipped.any() == np.isfinite(omega_max)
    np.testing.assert_array_equal(clipped, kernel.recorded_law(Xb, ub, rb, cfg)[2])
    assert Xa[:, :, 3].min() > -1e-3  # both drive forwards (the guard acted)
    assert np.max(np.abs(ua[..., 1])) <= omega_max


def test_guard_off_and_reverse_legs_agree():
    fm, init = bench.formation_of(5, spread=0.1)
    x0 = formation_initial_state(fm, init)
    t = time_grid(3.0, 0.02)
    robot = np.arange(fm.n_robots)
    ref = _slot_refs(fm, t, robot)
    m = 2 * len(t) - 1
    per_agent = np.tile([1.0, -1.0, 0.0, 1.0, -1.0], (m, 1))  # one sign per agent
    for cfg, sig in (
        (ControllerConfig(keep_direction=False), np.ones((m, 1))),
        (ControllerConfig(), per_agent),
        (ControllerConfig(), None),
    ):
        a = kernel.fused_rk4(x0, t, ref, fm.rho0, fm.rho1, cfg, direction=sig, backend="numba")
        b = kernel.fused_rk4(x0, t, ref, fm.rho0, fm.rho1, cfg, direction=sig, backend="numpy")
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-10)


def test_simulate_formation_and_tracking_agree_across_backends():
    fm = paper.formation(heading0=0.0, headingf=0.0)
    g = fm.gains
    chain = Formation(
        fm.trajectory,
        g[0],
        [Follower("a", 0.5, 0.3, g[1]), Follower("b", 0.4, -0.3, g[2], leader="a")],
    )
    rng = np.random.default_rng(0)
    batch = paper.table2_initial_poses() + rng.normal(scale=[0.05, 0.05, 0.5], size=(4, 3, 3))
    for run in (
        lambda: sim.simulate_formation(paper.formation(), initial=batch, duration=5.0),
        lambda: sim.simulate_formation(chain, duration=5.0),
    ):
        res = _both(run)
        for name in ("state", "inputs", "distance_error", "bearing_error", "wheel_speeds"):
            np.testing.assert_allclose(
                getattr(res["numba"], name),
                getattr(res["numpy"], name),
                rtol=0,
                atol=1e-9,
                err_msg=name,
            )
        np.testing.assert_array_equal(res["numba"].guarded, res["numpy"].guarded)
    trajs = [rest_to_rest([0, 0], [1.5, 0.5], 8), rest_to_rest([0, 1], [1, 0], 8)]
    res = _both(
        lambda: sim.simulate_tracking(
            trajs, FlatGains.from_pairs([2, 1], [9, 6]), initial=[[0.1, -0.05, 3.0], [0, 1, 1]]
        )
    )
    np.testing.assert_allclose(res["numba"].state, res["numpy"].state, rtol=0, atol=1e-10)
    np.testing.assert_allclose(res["numba"].inputs, res["numpy"].inputs, rtol=0, atol=1e-8)


def test_threads_do_not_change_the_numbers():
    fm, init = bench.formation_of(300)
    x0 = formation_initial_state(fm, init)
    t = time_grid(1.0, 0.01)
    ref = _slot_refs(fm, t, np.arange(fm.n_robots))
    cfg = ControllerConfig()
    one = kernel.fused_rk4(x0, t, ref, fm.rho0, fm.rho1, cfg, workers=1, backend="numba")
    two = kernel.fused_rk4(x0, t, ref, fm.rho0, fm.rho1, cfg, workers=2, backend="numba")
    np.testing.assert_array_equal(one, two)


def test_a_blow_up_names_the_step_in_both_backends():
    fm = Formation(paper.leader_trajectory(), FlatGains.from_pairs([1e6, 1e3], [1e6, 1e3]), ())
    x0 = formation_initial_state(fm, [[0.5, 0.0, 0.0]])
    t = time_grid(15.0, 0.1)  # |R(dt s)| >> 1: the state overflows within 150 steps
    ref = _slot_refs(fm, t, np.arange(1))
    for backend in kernel.BACKENDS:
        with pytest.raises(FloatingPointError, match="non-finite at step"):
            with np.errstate(all="ignore"):
                kernel.fused_rk4(x0, t, ref, fm.rho0, fm.rho1, ControllerConfig(), backend=backend)


def test_backend_choice_and_messages(monkeypatch):
    monkeypatch.delenv("FLATLAB_KERNEL", raising=False)
    assert kernel.kernel_backend() == "numba"
    assert kernel.kernel_backend(None, kernel.NUMBA_FROM) == "numba"  # a large run
    assert kernel.kernel_backend(None, 3 * 1500) == "numpy"  # small: numba's load costs more
    assert kernel.kernel_backend("numpy") == "numpy"
    monkeypatch.setenv("FLATLAB_KERNEL", "numpy")
    assert kernel.kernel_backend() == "numpy"
    monkeypatch.setenv("FLATLAB_KERNEL", "fortran")
    with pytest.raises(ValueError, match="FLATLAB_KERNEL: must be one of 'numba', 'numpy'"):
        kernel.kernel_backend()
    # numba missing: the numpy kernel is chosen, and asking for numba says how to install it
    monkeypatch.delenv("FLATLAB_KERNEL")
    monkeypatch.setattr(kernel, "_NUMBA", False)
    assert kernel.kernel_backend() == "numpy"
    with pytest.raises(ValueError, match=r"pip install 'flatlab\[fast\]'"):
        kernel.kernel_backend("numba")
    res = sim.simulate_formation(paper.formation(), duration=1.0)  # runs on the fallback
    assert np.all(np.isfinite(res.state))
