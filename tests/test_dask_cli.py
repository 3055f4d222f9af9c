"""``flatlab simulate FILE --scheduler ADDRESS``: the Monte Carlo sweep on a real Dask cluster.

A ``dask scheduler`` and two ``dask worker`` processes are started on 127.0.0.1 (the
commands a user runs on a real cluster, see docs/scenario.md). The sweep's chunks go to
the workers; the statistics must be the local run's, bit for bit (a trial's draws depend
only on the seed and its index, and the chunks are gathered in order), also when one
worker is killed mid-sweep (Dask recomputes its chunks on the other).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("distributed")

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
EXE = BIN / "flatlab"

# The examples' Monte Carlo case, shortened: 12 trials in 6 chunks of 2, so that one worker
# can be killed while chunks are still queued.
SWEEP = (ROOT / "examples" / "monte_carlo.toml").read_text()
SWEEP = (SWEEP.replace("duration = 15.0", "duration = 4.0")
         .replace("settle = 5.0 ", "settle = 1.0 ")
         .replace("trials = 1000", "trials = 12\nchunk_size = 2"))
assert "trials = 12" in SWEEP and "duration = 4.0" in SWEEP


def start(*args: str, log: Path) -> subprocess.Popen:
    return subprocess.Popen([str(BIN / "dask"), *args], stdout=log.open("w"),
                            stderr=subprocess.STDOUT, start_new_session=True)


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)


def flatlab(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([str(EXE), *args], capture_output=True, text=True, timeout=600,
                          env={**os.environ, **(env or {})})


def test_the_sweep_on_a_cluster_is_the_local_sweep_also_when_a_worker_dies(tmp_path):
    from distributed import Client

    path = tmp_path / "sweep.toml"
    path.write_text(SWEEP)
    local = flatlab("simulate", str(path), "--json")
    assert local.returncode == 0, local.stderr
    expected = json.loads(local.stdout)["monte_carlo"]
    assert expected["trials"] == 12

    info = tmp_path / "scheduler.json"
    procs = [start("scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                   "--scheduler-file", str(info), log=tmp_path / "scheduler.log")]
    try:
        deadline = time.monotonic() + 120
        while not info.exists():
            assert procs[0].poll() is None and time.monotonic() < deadline, (
                (tmp_path / "scheduler.log").read_text())
            time.sleep(0.2)
        for k in range(2):
            procs.append(start("worker", "--scheduler-file", str(info), "--nworkers", "1",
                               "--nthreads", "1", "--no-dashboard",
                               log=tmp_path / f"worker{k}.log"))
        address = json.loads(info.read_text())["address"]
        with Client(address, timeout="60s") as client:
            client.wait_for_workers(2, timeout=120)

        # --scheduler: the same statistics as here
        remote = flatlab("simulate", str(path), "--json", "--scheduler", address)
        assert remote.returncode == 0, remote.stderr
        assert json.loads(remote.stdout)["monte_carlo"] == expected

        # DASK_SCHEDULER_ADDRESS, and a worker killed once the first chunk is back
        proc = subprocess.Popen([str(EXE), "simulate", str(path), "--json"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env={**os.environ, "DASK_SCHEDULER_ADDRESS": address,
                                     "FLATLAB_PROGRESS": "1"})
        first = proc.stderr.readline()
        assert first.startswith("flatlab: Monte Carlo: "), first + proc.stderr.read()
        done = int(first.split(": ")[2].split("/")[0])
        assert done < 12, first  # the sweep was still running when the worker died
        stop(procs[1])
        out, err = proc.communicate(timeout=600)
        assert proc.returncode == 0, err
        assert json.loads(out)["monte_carlo"] == expected
    finally:
        for p in reversed(procs):
            stop(p)


def test_scheduler_errors_are_one_line(tmp_path):
    path = tmp_path / "sweep.toml"
    path.write_text(SWEEP)
    # nothing listens on port 9 (discard) of this machine: refused at once, retried until
    # the connect timeout
    res = flatlab("simulate", str(path), "--scheduler", "tcp://127.0.0.1:9")
    assert res.returncode == 2
    assert res.stderr.count("\n") == 1 and res.stderr.startswith(
        "flatlab: error: --scheduler tcp://127.0.0.1:9: cannot connect to a Dask scheduler"), (
        res.stderr)
    plain = tmp_path / "plain.toml"
    plain.write_text((ROOT / "examples" / "paper.toml").read_text())
    res = flatlab("simulate", str(plain), "--scheduler", "tcp://127.0.0.1:9")
    assert res.returncode == 2
    assert res.stderr == (f"flatlab: error: --scheduler: {plain} has no [monte_carlo] table: "
                          "there is no sweep to send to the cluster\n")
