"""Start-up of the command: what it imports, and signals while it is still importing.

``import flatlab`` loads nothing (the package re-exports lazily) and the command
installs its SIGINT/SIGTERM handlers before importing numpy or the rest of
flatlab, so a signal at any moment of start-up ends with the one documented line.
python-control (with scipy.signal, scipy.stats and matplotlib behind it) is loaded
only by the code that needs it.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXE = Path(sys.executable).with_name("flatlab")
HEAVY = ("control", "matplotlib", "scipy.signal", "scipy.stats", "sympy", "mujoco", "dask")

PROBE = """
import json, sys
from flatlab.cli import main
try:
    main({argv!r})
except SystemExit:
    pass
finally:
    sys.stdout.flush()
    print(json.dumps(sorted(m for m in {heavy!r} if m in sys.modules)), file=sys.stderr)
"""


def loaded_by(argv: list[str]) -> list[str]:
    proc = subprocess.run(
        [sys.executable, "-c", PROBE.format(argv=argv, heavy=HEAVY)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    return json.loads(proc.stderr.strip().splitlines()[-1])


@pytest.mark.parametrize(
    "argv",
    [
        ["--help"],
        ["--version"],
        ["simulate", "examples/paper.toml", "--json"],
        ["simulate", "examples/circle.toml"],
    ],
)
def test_the_command_does_not_import_python_control_or_matplotlib(argv):
    assert loaded_by(argv) == []


def test_a_run_that_needs_python_control_still_gets_it():
    # the margins are computed with python-control: the lazy import must load it there
    assert "control" in loaded_by(["margins", "examples/paper.toml", "--no-simulate", "--json"])


def test_import_flatlab_loads_nothing_until_a_name_is_used():
    code = (
        "import sys, flatlab, flatlab.cli\n"
        "before = 'numpy' in sys.modules  # so main() installs its handlers before numpy\n"
        "from flatlab import simulate_formation, UnicycleFlatSystem\n"
        "import flatlab.simulate, flatlab.flatness\n"
        "assert simulate_formation is flatlab.simulate.simulate_formation\n"
        "assert UnicycleFlatSystem is flatlab.flatness.UnicycleFlatSystem\n"
        "assert set(flatlab.__all__) <= set(dir(flatlab))\n"
        "assert flatlab.metrics.settling_time  # a submodule, as when __init__ imported it\n"
        "print(before)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "False"
    with pytest.raises(AttributeError, match="no attribute 'nonsense'"):
        import flatlab

        flatlab.nonsense  # noqa: B018


def handler_installed(pid: int, sig: signal.Signals) -> bool:
    """Whether process ``pid`` catches ``sig`` (Linux: the SigCgt mask of /proc/PID/status)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    caught = next(line for line in status.splitlines() if line.startswith("SigCgt"))
    mask = int(caught.split()[1], 16)
    return bool(mask >> (sig - 1) & 1)


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs Linux /proc")
@pytest.mark.parametrize("delay", [0.0, 0.1])
@pytest.mark.parametrize(
    "sig, status, word", [(signal.SIGTERM, 143, "terminated"), (signal.SIGINT, 130, "interrupted")]
)
def test_a_signal_during_start_up_ends_with_one_line(sig, status, word, delay):
    # Python itself catches SIGINT from its own start; SIGTERM is caught once main() has
    # installed flatlab's handlers, which is the first thing it does. From then on (here
    # at once, or 0.1 s later: numpy and flatlab are still being imported) one line.
    proc = subprocess.Popen(
        [str(EXE), "simulate", "examples/paper.toml"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    deadline = time.monotonic() + 60
    while not handler_installed(proc.pid, signal.SIGTERM):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.002)
    time.sleep(delay)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == status, err
    assert err == f"flatlab: {word} ({sig.name}); nothing written\n"
    assert out == ""


def test_a_signal_exception_dropped_by_a_callback_prints_nothing(monkeypatch):
    """A signal's exception raised inside a callback CPython cannot propagate from (the
    import lock's weakref callback, a __del__) is recorded and raised again by the command;
    CPython's "Exception ignored in ..." report of it is not printed. Other unraisable
    errors still reach the hook that was there before."""
    import sys
    import types

    from flatlab import cli

    seen = []
    monkeypatch.setattr(sys, "unraisablehook", seen.append)  # the hook before flatlab's

    def report(exc):
        return types.SimpleNamespace(exc_type=type(exc), exc_value=exc, exc_traceback=None,
                                     err_msg="Exception ignored in", object=None)

    with cli._signals():
        assert sys.unraisablehook is not seen.append
        sys.unraisablehook(report(cli.Terminated()))  # no signal recorded: passed on
        assert len(seen) == 1
        cli._received.append(signal.SIGTERM)  # what the handler does before raising
        sys.unraisablehook(report(cli.Terminated()))
        sys.unraisablehook(report(KeyboardInterrupt()))
        assert len(seen) == 1  # both swallowed: the recorded signal is raised again below
        sys.unraisablehook(report(ValueError("a real one")))
        assert len(seen) == 2 and isinstance(seen[-1].exc_value, ValueError)
        with pytest.raises(cli.Terminated):
            cli._signal_check()
    assert sys.unraisablehook == seen.append  # restored
    assert cli._received == []
