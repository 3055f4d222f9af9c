"""Hostile input, round 4: how fast a signal ends a run, signals held while outputs move in.

The signal tests run the console script in a subprocess (a real SIGTERM or SIGINT, the real
interpreter's exit); the rest are in-process and refused before any simulation.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

import flatlab.limits
import flatlab.outputs
import flatlab.run
from flatlab.cli import Terminated, main
from flatlab.errors import ScenarioError
from flatlab.scenario import loads_scenario

ROOT = Path(__file__).resolve().parents[1]
EXE = Path(sys.executable).with_name("flatlab")


def run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


# --- a signal's exit ----------------------------------------------------------------------------


def interpreter_start() -> float:
    """Seconds for ``python -c pass`` here and now: the machine's load, measured."""
    t0 = time.monotonic()
    subprocess.run([sys.executable, "-c", "pass"], check=True, timeout=60)
    return time.monotonic() - t0


@pytest.mark.parametrize(
    "sig, status, word", [(signal.SIGTERM, 143, "terminated"), (signal.SIGINT, 130, "interrupted")]
)
@pytest.mark.parametrize("out", [False, True])
def test_a_signal_during_a_sweep_ends_the_process_within_a_second(tmp_path, sig, status, word,
                                                                  out):
    # The Monte Carlo example runs for about 30 s; the signal comes once the sweep reports
    # its first progress line (FLATLAB_PROGRESS=1), so the handlers are in place, numpy and
    # the plant are loaded and, with --out, the output is staged.
    out_dir = tmp_path / "run"
    argv = [str(EXE), "simulate", "examples/monte_carlo.toml", "--json"]
    argv += ["--out", str(out_dir)] if out else []
    env = dict(os.environ, FLATLAB_PROGRESS="1")
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=ROOT, env=env)
    lines: list[str] = []
    started = threading.Event()

    def read():
        for line in proc.stderr:
            lines.append(line)
            if "Monte Carlo" in line:
                started.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert started.wait(120), ("the sweep never reported", lines)
        assert proc.poll() is None, lines
        startup = interpreter_start()
        t0 = time.monotonic()
        proc.send_signal(sig)
        proc.wait(timeout=60)
        elapsed = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    reader.join(10)
    stdout = proc.stdout.read()
    proc.stdout.close()
    assert proc.returncode == status, lines
    assert lines[-1] == f"flatlab: {word} ({sig.name}); nothing written\n", lines
    assert stdout == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no run/, no .flatlab-* folder
    # The promise is one second from the signal to the process's end; on an idle machine it
    # takes about 0.01 s (the handler runs between two numpy calls of a chunk, the staged
    # folder is removed, the line printed, os._exit). A loaded machine slows every process
    # alike, so the bound adds the time the same machine needed just now to start and stop
    # a bare interpreter (about 0.02 s idle, 0.1-0.3 s at a load of 4-6).
    assert elapsed < 1.0 + startup, (elapsed, startup)


@pytest.mark.parametrize("fate", ["dropped", "converted"])
def test_a_lost_signal_exception_still_ends_the_run(capsys, tmp_path, monkeypatch, fate):
    # CPython can drop an exception raised by a signal handler: compile() (a module
    # imported without its .pyc) runs the handler and discards what it raised; and C code
    # can turn it into its own (numpy's import, interrupted in PyCapsule_Import, raises an
    # ImportError). Here a check does the same; the command must still end with the
    # signal's line and status before the run.
    def swallowing(sc, **kw):
        try:
            signal.raise_signal(signal.SIGTERM)
            for _ in range(1000):  # the handler runs between bytecodes
                pass
        except Terminated as exc:
            if fate == "converted":
                raise ImportError('PyCapsule_Import could not import module "datetime"') from exc

    def never(*a, **k):
        raise AssertionError("the run started")

    monkeypatch.setattr(flatlab.limits, "check_resources", swallowing)
    monkeypatch.setattr(flatlab.run, "run_scenario", never)
    path = tmp_path / "paper.toml"
    path.write_text((ROOT / "examples" / "paper.toml").read_text())
    rc, out, err = run(capsys, "simulate", path, "--json", "--out", tmp_path / "run")
    assert rc == 143 and out == ""
    assert one_line(err) == "flatlab: terminated (SIGTERM); nothing written"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["paper.toml"]
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL  # main() put the handler back


def test_signals_are_held_while_another_thread_runs():
    # pthread_sigmask is per thread: with another thread alive (numpy's BLAS threads, numba's
    # workers) a SIGTERM sent while the main thread masks it is delivered to that thread, and
    # Python then runs the handler in the main thread, inside the block. The block must
    # still see no handler; the signal is delivered right after it.
    stop = threading.Event()
    other = threading.Thread(target=stop.wait, daemon=True)
    other.start()
    seen: list[str] = []
    phase = ["inside"]

    def handler(signum, frame):
        seen.append(phase[0])

    old = signal.signal(signal.SIGTERM, handler)
    try:
        with flatlab.outputs._signals_held():
            os.kill(os.getpid(), signal.SIGTERM)
            deadline = time.monotonic() + 0.3
            while time.monotonic() < deadline:  # bytecodes: room for a handler to run
                pass
            assert seen == []
            phase[0] = "after"
        for _ in range(1000):
            pass
        assert seen == ["after"]
        assert signal.getsignal(signal.SIGTERM) is handler
    finally:
        signal.signal(signal.SIGTERM, old)
        stop.set()
        other.join()


def test_a_signal_during_the_commit_leaves_a_complete_folder(capsys, tmp_path, monkeypatch):
    # A SIGTERM while the files are being moved into --out: the set moves in whole, then
    # the signal ends the command (143, "the outputs ... are complete").
    path = tmp_path / "small.toml"
    path.write_text((ROOT / "examples" / "paper.toml").read_text()
                    .replace("duration = 15.0", "duration = 4.0\ndt = 0.05"))
    out_dir = tmp_path / "run"
    rc, _, _ = run(capsys, "simulate", path, "--out", out_dir)
    assert rc == 0
    first = {p.name for p in out_dir.iterdir()}
    real = os.replace
    calls = []

    def replace(src, dst, *a, **k):
        if not calls:
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(1000):
                pass
        calls.append(dst)
        return real(src, dst, *a, **k)

    stop = threading.Event()
    other = threading.Thread(target=stop.wait, daemon=True)
    other.start()
    monkeypatch.setattr(flatlab.outputs.os, "replace", replace)
    try:
        rc, _, err = run(capsys, "simulate", path, "--out", out_dir)
    finally:
        stop.set()
        other.join()
    assert rc == 143
    assert one_line(err) == f"flatlab: terminated (SIGTERM); the outputs in {out_dir} are complete"
    assert len(calls) == len(first)  # every file moved in, the record last
    assert {p.name for p in out_dir.iterdir()} == first
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run", "small.toml"]


# --- the total of a MuJoCo run's steps --------------------------------------------------------


@pytest.fixture
def fake_mujoco(monkeypatch):
    """Accept ``model = "mujoco"`` whether or not MuJoCo is installed: the check comes first."""
    import flatlab.mujoco_plant

    monkeypatch.setattr(flatlab.mujoco_plant, "require_mujoco", lambda: None)

    def never(*a, **k):
        raise AssertionError("the run started")

    monkeypatch.setattr(flatlab.run, "run_scenario", never)


def mujoco_scenario(duration: float, timestep: float, trials: int = 0, settle: float = 0.0):
    text = (ROOT / "examples" / "paper_mujoco.toml").read_text()
    text = text.replace("duration = 15.0 ", f"duration = {duration!r}\nsettle = {settle!r} ")
    text = text.replace("timestep = 0.001 ", f"timestep = {timestep!r} ")
    if trials:
        text += f"\n[monte_carlo]\ntrials = {trials}\n"
    return text


def test_a_mujoco_run_of_too_many_steps_is_refused_with_the_longest_duration(
        capsys, tmp_path, fake_mujoco):
    from flatlab.limits import MAX_MUJOCO_ROBOT_STEPS
    from flatlab.mujoco_plant import SETTLE_TIME

    # 3 robots at timestep 1e-5 s: 1e9 robot-steps are 3,333.33 s of simulated time each,
    # less the 0.2 s of settling; in whole control periods of dt = 0.01 s, 3333.13 s
    path = tmp_path / "long.toml"
    path.write_text(mujoco_scenario(4000.0, 1e-5))
    rc, out, err = run(capsys, "simulate", path, "--json", "--out", tmp_path / "run")
    assert rc == 2 and out == ""
    line = one_line(err)
    assert line.startswith(f"flatlab: error: {path}: duration, plant.mujoco.timestep: "), line
    assert "1.2e+09 robot-steps, more than 1e+09" in line
    assert "a duration of at most 3333.13 s" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["long.toml"]
    longest = 3333.13
    assert 3 * (longest + SETTLE_TIME) / 1e-5 <= MAX_MUJOCO_ROBOT_STEPS
    assert 3 * (longest + 0.01 + SETTLE_TIME) / 1e-5 > MAX_MUJOCO_ROBOT_STEPS
    loads_scenario(mujoco_scenario(longest, 1e-5))  # the bound named is accepted
    with pytest.raises(ScenarioError, match="at most 3333.13 s"):
        loads_scenario(mujoco_scenario(longest + 0.01, 1e-5))


def test_the_mujoco_bound_counts_trials_and_settle(fake_mujoco):
    # 1000 trials and the nominal run: 3 x 1001 robot-runs x 20.2 s / 1e-4 s = 6.07e8, fine.
    # 100 trials at 1e-5 s: 1e9 / 303 = 3.30e6 steps per robot-run, 2e4 of them settling, in
    # whole periods of 1000 steps 32.80 s, less settle = 5 s: a duration of at most 27.8 s
    loads_scenario(mujoco_scenario(15.0, 1e-4, trials=1000, settle=5.0))
    loads_scenario(mujoco_scenario(27.8, 1e-5, trials=100, settle=5.0))
    with pytest.raises(ScenarioError) as err:
        loads_scenario(mujoco_scenario(27.81, 1e-5, trials=100, settle=5.0))
    assert err.value.key == "duration, plant.mujoco.timestep, monte_carlo.trials"
    assert "3 robots x 101 runs" in str(err.value)
    assert "a duration of at most 27.8 s" in str(err.value) and "settle = 5 s" in str(err.value)
    with pytest.raises(ScenarioError, match="no duration fits at this timestep"):
        loads_scenario(mujoco_scenario(1.0, 1e-5, trials=50_000))


# --- the linearised law's damping and default gains against dt ----------------------------------


def linearized(zeta: float | None = None, plant: str = "", table: str = "") -> str:
    text = (ROOT / "examples" / "paper.toml").read_text()
    law = '[controller]\nlaw = "linearized"\n'
    if zeta is not None or table:
        law += "[controller.linearized]\n" + (f"zeta = {zeta!r}\n" if zeta is not None else "")
        law += table
    return text.replace("[formation]", law + plant + "\n[formation]")


def test_the_linearized_zeta_is_checked_against_dt_and_the_bound_is_sharp():
    import numpy as np

    from flatlab.limits import check_resources, divergence

    # RK4 at the default dt = 0.01 s: follower1's slot reference reaches a = sqrt(omega_r^2
    # + g v_r^2) = 1.712 rad/s (g = 75 1/m^2 from its gains), so the real pole -2 zeta a
    # leaves RK4's stability region (2 zeta a dt < 2.785) above zeta = 81.4
    with pytest.raises(ScenarioError) as err:
        check_resources(loads_scenario(linearized(82.0), "lin.toml"))
    assert err.value.key == "controller.linearized.zeta"
    line = str(err.value)
    assert "'follower1'" in line and "a up to 1.712 rad/s" in line
    assert "accepted: 0 < zeta < 81.4 at this dt" in line and "\n" not in line
    sc = loads_scenario(linearized(81.0), "lin.toml")
    check_resources(sc)
    with np.errstate(all="ignore"):
        _, res = flatlab.run.run_scenario(sc)
    assert divergence(res) is None and np.nanmax(res.tracking_error) < 0.5


def test_the_linearized_bound_on_the_dynamic_plant_and_its_defaults():
    from flatlab.limits import check_resources

    dynamic = '[plant]\nmodel = "dynamic"\n'
    check_resources(loads_scenario(linearized(55.0, dynamic), "lin.toml"))
    with pytest.raises(ScenarioError, match=r"accepted: 0\.00428 < zeta < 56\.4 at this dt"):
        check_resources(loads_scenario(linearized(57.0, dynamic), "lin.toml"))
    # the defaults (zeta of the slower flat output, g = omega_n^2 / speed^2, kv = 4 omega_n)
    # of fast gains: [400, 40] makes kv = 80 1/s, past RK4's 2.785 / dt = 55.7 1/s at dt = 0.05
    # (the flatness gains themselves are fine up to dt = 0.139 s)
    fast = linearized().replace("gains = { x = [2.0, 1.0], y = [9.0, 6.0] }",
                                "gains = { x = [400.0, 40.0], y = [400.0, 40.0] }", 1)
    fast = fast.replace("duration = 15.0 ", "duration = 15.0\ndt = 0.05 ", 1)
    with pytest.raises(ScenarioError) as err:
        check_resources(loads_scenario(fast, "lin.toml"))
    # the option to set is named, with its default's value (the default is checked as written)
    assert err.value.key == "controller.linearized.kv"
    assert "its default 80 1/s" in str(err.value) and "set kv < 55.7 1/s at this dt" in str(
        err.value)
    check_resources(loads_scenario(linearized(), "lin.toml"))  # the paper's gains: fine


# --- divergence of runs whose references are built from the measured robots ---------------------


def test_a_measured_reference_run_is_judged_against_the_plans_scene():
    import dataclasses

    import numpy as np

    from flatlab.limits import divergence

    text = (ROOT / "examples" / "paper.toml").read_text()
    text = text.replace('reference = "planned"', 'reference = "measured"')
    text = text.replace("duration = 15.0 ", "duration = 4.0\ndt = 0.05 ")
    sc = loads_scenario(text, "measured.toml")
    _, res = flatlab.run.run_scenario(sc)
    assert flatlab.run.run_divergence(sc, res) is None  # the run itself is fine
    # A leader that runs away by 1 km drags its followers and, with measured references,
    # their references with it: their tracking errors stay small, and the box of the
    # recorded references grows with the leader, so against it nothing looks wrong.
    drift = np.linspace(0.0, 1000.0, len(res.t))
    state, ref, error = res.state.copy(), res.reference.copy(), res.error.copy()
    state[:, :, 0] += drift[:, None]
    ref[:, 1:, 0, 0] += drift[:, None]
    error[:, 0, 0] -= drift
    fled = dataclasses.replace(res, state=state, reference=ref, error=error)
    assert divergence(fled) is None  # the scene of the recorded references hides it
    keys, message = flatlab.run.run_divergence(sc, fled)
    assert keys == "dt, leader.gains" and "'leader'" in message
    # the plan's scene (the rest-to-rest line and the slots, 2.73 m): flagged as the leader
    # passes 27 m, at the third sample
    assert "scene size of 2.73 m" in message and "at t = 0.15 s" in message
