"""The flatlab command: simulate, paper, report, bench, margins.

Errors in the input (a bad scenario file, a bad value, a run that would not fit
the memory limit or that diverged) end with exit status 2 and one message on
stderr naming the file, the key and what is accepted; no traceback, and nothing
is written under ``--out``. SIGINT and SIGTERM end with 130 and 143, also
leaving nothing behind.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

from . import __version__

# numpy and the rest of flatlab are imported inside the commands, after main() has installed
# its signal handlers: a Ctrl-C during start-up then ends with one line, not a traceback.

__all__ = ["main"]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse's own usage errors: exit 2 too
        self.print_usage(sys.stderr)
        self.exit(2, f"flatlab: error: {message}\n")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="flatlab", description=__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"flatlab {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    s = sub.add_parser("simulate", help="simulate a scenario file (TOML)")
    s.add_argument("scenario", help="scenario file, see docs/scenario.md")
    s.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    s.add_argument("--out", metavar="DIR",
                   help="write summary.json, the trajectories (trajectories.csv; .nc or .npz for "
                   "large runs) and the figures (PNG) into DIR")
    s.add_argument("--animate", action="store_true", help="with --out: also formation.gif")
    s.add_argument("--quiet", action="store_true",
                   help="no progress lines on stderr (they are printed only to a terminal, "
                   "or with FLATLAB_PROGRESS=1)")
    s.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the [monte_carlo] sweep on this Dask scheduler (tcp://host:8786; "
                   "default $DASK_SCHEDULER_ADDRESS, else here); needs the dask extra")
    pp = sub.add_parser("paper", help="the paper's reported values against flatlab's")
    pp.add_argument("--json", action="store_true", help="print the table as JSON")
    pp.add_argument("--quiet", action="store_true",
                    help="no progress lines on stderr (printed only to a terminal, or with "
                    "FLATLAB_PROGRESS=1)")
    r = sub.add_parser("report", help="execute the notebooks and render HTML")
    r.add_argument("--out", metavar="DIR", default="reports", help="output folder (reports)")
    r.add_argument("--notebooks", metavar="DIR", help="notebook folder (./notebooks)")
    r.add_argument("--timeout", metavar="SECONDS", type=int, default=600,
                   help="seconds allowed per cell (600)")
    r.add_argument("--quiet", action="store_true",
                   help="no line per notebook on stderr (errors and the final line still print)")
    b = sub.add_parser("bench", help="time planning and simulation against python-control/scipy")
    b.add_argument("--json", action="store_true", help="print the results as one JSON document")
    b.add_argument("--quick", action="store_true", help="fewer robots and repeats (< 2 min)")
    m = sub.add_parser("margins", help="gain, phase, delay and disk margins of a scenario's loops")
    m.add_argument("scenario", help="scenario file, see docs/scenario.md")
    m.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    m.add_argument("--no-simulate", action="store_true",
                   help="skip the simulated delay limit (margins only, instant)")
    return p


def _fail(message: str) -> int:
    from .errors import escape_controls  # one line, whatever a name or path holds

    print(f"flatlab: error: {escape_controls(message)}", file=sys.stderr)
    return 2


def _num(v, width: int) -> str:
    """A value in a summary column: 3 significant digits, scientific when tiny or huge."""
    if v is None:
        return f"{'n/a':>{width}}"
    return f"{v:>{width}.3g}"


def _print_json(doc: dict) -> None:
    from .outputs import strict_json

    doc, bad = strict_json(doc)
    if bad:
        doc["non_finite"] = bad
    # indented up to 100 robots; larger documents on one line (json's C encoder, 10x faster)
    indent = 2 if len(doc.get("robots", ())) <= 100 else None
    print(json.dumps(doc, indent=indent, allow_nan=False))


def _simulate(args) -> int:
    from .limits import check_resources
    from .outputs import OutputError, OutputStage
    from .scenario import ScenarioError, load_scenario

    if args.animate and args.out is None:
        return _fail("--animate needs --out DIR (the animation is written as DIR/formation.gif)")
    if args.out is not None and not args.out.strip():
        return _fail("--out: must name a folder, got an empty string")
    try:
        sc = load_scenario(args.scenario)
        check_resources(sc, out=args.out is not None)
    except ScenarioError as exc:
        return _fail(str(exc))
    _signal_check()
    address = args.scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS") or None
    if args.scheduler is not None and sc.monte_carlo is None:
        return _fail(f"--scheduler: {args.scenario} has no [monte_carlo] table: there is no "
                     "sweep to send to the cluster")
    try:
        stage = OutputStage(args.out) if args.out is not None else None
        args.stage = stage  # main() tells from it whether a signal came after the commit
    except OutputError as exc:
        return _fail(str(exc))
    try:
        with _dask_client(address if sc.monte_carlo is not None else None) as client:
            args.client = client
            return _run_and_report(args, sc, stage)
    except _SchedulerError as exc:
        return _fail(str(exc))
    finally:
        if stage is not None:
            stage.cleanup()


class _SchedulerError(Exception):
    pass


@contextmanager
def _dask_client(address: str | None):
    """A ``dask.distributed.Client`` of the scheduler at ``address`` (None: no client)."""
    if address is None:
        yield None
        return
    try:
        from distributed import Client
    except ImportError as exc:
        raise _SchedulerError(f"--scheduler {address}: needs dask ({exc}); install it with "
                              "pip install 'flatlab[dask]'") from None
    try:
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        raise _SchedulerError(f"--scheduler {address}: cannot connect to a Dask scheduler "
                              f"there ({type(exc).__name__}: {exc})") from None
    try:
        yield client
    finally:
        client.close()


def _run_and_report(args, sc, stage) -> int:
    import numpy as np

    from .outputs import OutputError, write_files
    from .progress import Progress, progress_wanted
    from .run import (
        diverged_summary,
        monte_carlo_divergence,
        remedy,
        run_divergence,
        run_monte_carlo,
        run_scenario,
        summary,
    )

    source = args.scenario
    _signal_check()  # the imports above compile modules: a signal there may have been lost
    try:
        with np.errstate(all="ignore"):
            fm, result = run_scenario(sc)
            _signal_check()
            mc = None
            if sc.monte_carlo is not None:
                progress = Progress("Monte Carlo", sc.monte_carlo.trials, "trials",
                                    enabled=progress_wanted(quiet=args.quiet))
                mc = run_monte_carlo(sc, client=getattr(args, "client", None), progress=progress)
    except FloatingPointError as exc:
        message = f"the simulation diverged ({exc}); {remedy(sc)}"
        if args.json:
            _print_json(diverged_summary(sc, message))
        return _fail(f"{source}: dt: {message}; nothing written")
    except ValueError as exc:  # e.g. dt vs duration, caught by the simulator
        return _fail(f"{source}: {exc}")
    doc = summary(sc, result, mc)
    with np.errstate(all="ignore"):
        diverged = run_divergence(sc, result)
        if diverged is None and mc is not None:
            diverged = monte_carlo_divergence(sc, mc, result)
    if diverged is not None:
        keys, message = diverged
        doc["diverged"] = True
        doc["divergence"] = message
        if args.json:
            _print_json(doc)
        return _fail(f"{source}: {keys}: {message}; nothing written")
    _signal_check()
    if stage is not None:
        try:
            written = write_files(sc, result, stage.tmp, mc, doc, animate=args.animate)
            _signal_check()  # before the commit: a signal in write_files' imports
            doc["files"] = [str(f) for f in stage.commit()]
            if "trajectories.npz" in written:
                print("flatlab: note: wrote trajectories.npz; install h5netcdf (pip install "
                      "'flatlab[netcdf]') for trajectories.nc (netCDF-4)", file=sys.stderr)
        except OutputError as exc:
            return _fail(str(exc))
        except OSError as exc:
            return _fail(f"--out {args.out}: cannot write: {exc.strerror or exc}")
    from .metrics import wheel_speed_warnings  # an infeasible plan must not run silently

    limits = sc.true_robot if sc.plant.model != "kinematic" and sc.true_robot else sc.robot
    warnings = wheel_speed_warnings(fm, result, limits, sc.controller.saturate_wheels)
    if len(warnings) > _MANY_WARNINGS:  # one line with a count, not one per robot
        warnings = [f"{len(warnings)} robots exceed the wheels' limit (max_wheel_speed of each "
                    f"in --json); the first, {warnings[0]}"]
    for line in warnings:
        print(f"flatlab: warning: {line}", file=sys.stderr)
    if args.json:
        _print_json(doc)
        return 0
    _print_summary(sc, doc)
    return 0


#: Above this many warnings of the same kind, the command prints one line with a count.
_MANY_WARNINGS = 3
#: Above this many robots, the text summary gives statistics and the worst robots.
_MANY_ROBOTS = 20
_WORST = 5


def _print_summary(sc, doc: dict) -> None:
    robots = doc["robots"]
    print(f"{sc.source}: {len(robots)} robots, {sc.duration:g} s"
          + (f" + {sc.settle:g} s settling" if sc.settle else "")
          + f", dt = {doc['scenario']['dt']:g} s, plant {sc.plant.model}, bearing frame "
          f"{sc.formation.bearing_frame}, references {sc.formation.reference}")
    cols = [("final err [m]", "final_tracking_error", 13),
            ("max err [m]", "max_tracking_error", 11), ("rms err [m]", "rms_tracking_error", 11),
            ("final dist err [m]", "final_distance_error", 18),
            ("final bear err [rad]", "final_bearing_error", 20)]
    print(f"{'robot':<12} " + " ".join(f"{h:>{w}}" for h, _, w in cols))
    shown = robots
    if len(robots) > _MANY_ROBOTS:  # statistics over the robots, then the worst few
        print(f"over the {len(robots)} robots (each robot in --json; the signed errors by "
              "magnitude):")
        for label, pick in (("min", min), ("median", None), ("max", max)):
            cells = []
            for _, k, w in cols:
                # signed errors are ranked by size: the min/max rows are the smallest/largest
                values = sorted((abs(r[k]) if "final_d" in k or "final_b" in k else r[k])
                                for r in robots if r.get(k) is not None)
                if not values:
                    cells.append(" " * w)
                    continue
                v = values[len(values) // 2] if pick is None else pick(values)
                cells.append(_num(v, w))
            print(f"{label:<12} " + " ".join(cells))
        shown = sorted(robots, key=lambda r: -(r.get("max_tracking_error") or 0.0))[:_WORST]
        print(f"the {len(shown)} robots with the largest max err:")
    for r in shown:
        cells = [(_num(r[k], w) if k in r else " " * w) for _, k, w in cols]
        print(f"{r['name'][:12]:<12} " + " ".join(cells))
    print("err: distance to the robot's own reference; dist/bear err: separation and bearing "
          "to the robot followed minus the slot's")
    if shown and "rms_estimation_error" in shown[0]:  # the law ran on an estimate
        nees = "mean_nees" in shown[0]
        print(f"{'robot':<12} {'rms est err [m]':>15} {'max est err [m]':>15}"
              + (f" {'mean NEES (3 = consistent)':>26}" if nees else ""))
        for r in shown:
            print(f"{r['name'][:12]:<12} {_num(r['rms_estimation_error'], 15)} "
                  f"{_num(r['max_estimation_error'], 15)}"
                  + (f" {_num(r['mean_nees'], 26)}" if nees else ""))
        print("est err: distance from the pose estimate the law ran on to the true pose")
    if "monte_carlo" in doc:
        _print_monte_carlo(doc["monte_carlo"])
    for f in doc.get("files", []):
        print(f"wrote {f}")


_MC_ROWS = (
    ("final_tracking_error", "final tracking err", "m"),
    ("max_tracking_error", "max tracking err", "m"),
    ("final_distance_error", "final dist err", "m"),
    ("final_bearing_error", "final bear err", "rad"),
    ("max_wheel_speed", "max wheel speed", "rad/s"),
    ("rms_estimation_error", "rms estimation err", "m"),
    ("mean_nees", "mean NEES", ""),
)


def _print_monte_carlo(mc: dict) -> None:
    print(f"\nMonte Carlo: {mc['trials']} trials (seed {mc['seed']}), formation kept in "
          f"{100 * mc['fraction_kept_formation']:.1f}% (every follower within tolerance at "
          "the end)")
    print(f"{'robot':<12} {'quantity':<20} {'unit':<6} {'min':>10} {'p50':>10} {'p95':>10} "
          f"{'max':>10}")
    for r in mc["robots"]:
        for key, label, unit in _MC_ROWS:
            if key in r:
                p = r[key]
                print(f"{r['name']:<12} {label:<20} {unit:<6} {_num(p['min'], 10)} "
                      f"{_num(p['p50'], 10)} {_num(p['p95'], 10)} {_num(p['max'], 10)}")


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, tuple | list):
        return "(" + ", ".join(_fmt(x) for x in v) + ")"
    if isinstance(v, dict):
        return "; ".join(f"{k}: {_fmt(x)}" for k, x in v.items())
    return str(v)


def _paper(args) -> int:
    import textwrap

    from .paper import STATUSES, reproduction_table
    from .progress import Progress, progress_wanted

    show = progress_wanted(quiet=args.quiet)
    try:
        from .errata import errata

        found = errata()
        tell = Progress("paper: errata checks", len(found), "checks", enabled=show)
        records = []
        for k, record in enumerate(found, 1):
            records.append(record.to_json())  # each check runs here (sympy, simulations)
            tell(k)
    except ImportError as exc:  # sympy is an extra
        return _fail(f"paper: the errata checks need sympy ({exc}); install it with "
                     "pip install 'flatlab[notebooks]'")
    if show:
        print("flatlab: paper: the reproduction record (its simulations take about a minute)",
              file=sys.stderr, flush=True)
    rows = reproduction_table()
    if args.json:
        print(json.dumps({"rows": rows, "errata": records}, indent=2, default=str, allow_nan=False))
        return 0
    width = 100

    def block(label: str, text: str) -> list[str]:
        return textwrap.wrap(text, width, initial_indent=f"    {label}: ",
                             subsequent_indent=" " * (6 + len(label)))

    counts = ", ".join(f"{sum(r['status'] == s for r in rows)} {s}" for s in STATUSES)
    print(f"{len(rows)} quantities: {counts}")
    print(f"{len(records)} errata and omissions, {sum(e['passed'] for e in records)} "
          "of their checks passed\n")
    print(f"{'status':<13}quantity")
    previous = None
    for r in rows:
        head = textwrap.wrap(r["quantity"], width - 13)
        print(f"{r['status']:<13}{head[0]}")
        for line in head[1:]:
            print(" " * 13 + line)
        lines = block("paper", _fmt(r["paper"])) + block("flatlab", _fmt(r["flatlab"]))
        if r["note"]:
            lines += block("note", r["note"])
        if r["assumptions"] and r["assumptions"] == previous:
            lines += block("under", "the assumptions of the row above")
        elif r["assumptions"]:
            lines += block("under", "; ".join(f"{k}: {_fmt(v)}"
                                              for k, v in r["assumptions"].items()))
        previous = r["assumptions"]
        print("\n".join(lines))
    print(f"\n{len(records)} errata and omissions (check fails on the printed form, passes on "
          "the corrected one):")
    for e in records:
        mark = "passed" if e["passed"] else "FAILED"
        text = f"{mark:<7}{e['id']:<4}{e['check']:<9}{e['where']}: {e['correct']}"
        print("\n".join(textwrap.wrap(text, width, subsequent_indent=" " * 20)))
    print("\nstatus:")
    for k, v in STATUSES.items():
        print("\n".join(textwrap.wrap(f"{k:<13}{v}", width, subsequent_indent=" " * 13)))
    return 0


def _report(args) -> int:
    from .report import main as report_main

    out = Path(args.out) if args.out.strip() else None
    if out is None:
        return _fail("--out: must name a folder, got an empty string")
    if out.exists() and not out.is_dir():
        return _fail(f"--out {out}: exists and is not a folder")
    probe = out if out.exists() else next(p for p in out.absolute().parents if p.exists())
    if not probe.is_dir() or not os.access(probe, os.W_OK | os.X_OK):
        return _fail(f"--out {out}: cannot write: {probe} is not a writable folder")
    if args.timeout <= 0:
        return _fail(f"--timeout: must be a whole number of seconds > 0, got {args.timeout}")
    argv = ["--out", args.out, "--timeout", str(args.timeout)]
    argv += ["--notebooks", args.notebooks] if args.notebooks else []
    argv += ["--quiet"] if args.quiet else []
    try:
        return report_main(argv)
    except OSError as exc:
        return _fail(f"--out {out}: cannot write: {exc.strerror or exc}")


def _bench(args) -> int:
    from .bench import format_report, run

    def progress(msg: str) -> None:
        print(f"flatlab bench: {msg} ...", file=sys.stderr, flush=True)

    results = run(quick=args.quick, progress=progress)
    if args.json:
        _print_json(results)
    else:
        print(format_report(results))
    return 0


def _margins(args) -> int:
    import numpy as np

    from .limits import check_resources
    from .margins import format_margins, scenario_margins
    from .scenario import ScenarioError, load_scenario

    try:
        sc = load_scenario(args.scenario)
        check_resources(sc)
    except ScenarioError as exc:
        return _fail(str(exc))
    try:
        with np.errstate(all="ignore"):
            doc = scenario_margins(sc, simulate=not args.no_simulate)
    except ScenarioError as exc:
        return _fail(str(exc))
    except (ValueError, FloatingPointError) as exc:
        return _fail(f"{args.scenario}: {exc}")
    if args.json:
        _print_json(doc)
    else:
        print(format_margins(doc))
    return 0


class Terminated(BaseException):
    """Raised in the main process on SIGTERM (a BaseException, like KeyboardInterrupt)."""


#: Signals whose handler ran in this process but whose exception has not reached main().
#: CPython can lose an exception raised by a signal handler: ``compile()`` (an import of a
#: module without its ``.pyc``, e.g. under ``PYTHONDONTWRITEBYTECODE``) runs the handler and
#: then drops what it raised, and the import goes on. :func:`_signal_check` raises it again.
_received: list[int] = []


def _signal_exception(signum: int) -> BaseException:
    return KeyboardInterrupt() if signum == signal.SIGINT else Terminated()


def _signal_check() -> None:
    """Raise the exception of a signal that arrived but whose exception was lost on the way.

    Called at points of the command where, had the exception been raised, control could
    not be (after the lazy imports, after the run, before the outputs are committed).
    """
    if _received:
        raise _signal_exception(_received[-1])


@contextmanager
def _signals() -> Iterator[None]:
    """SIGINT and SIGTERM raise in this process; a forked child leaves quietly.

    flatlab itself forks no processes (the compiled kernel uses threads); a child
    forked by other code inherits these handlers and exits at once (status 128 +
    signal, no traceback), while the main process unwinds through its ``finally``
    clauses (temporary folders are removed) before :func:`main` prints one line.
    """
    main_pid = os.getpid()

    def handler(signum, frame):
        if os.getpid() != main_pid:
            os._exit(128 + signum)
        _received.append(signum)
        raise _signal_exception(signum)

    def unraisable(info) -> None:
        # The handler's exception raised inside a callback CPython cannot propagate from (a
        # weakref callback of the import lock, a __del__): CPython would print "Exception
        # ignored in ..." with a traceback. The signal is in _received, and _signal_check
        # raises it again, so only the one line is printed.
        if isinstance(info.exc_value, KeyboardInterrupt | Terminated) and _received:
            return
        previous_hook(info)

    try:
        old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    except ValueError:  # not the main thread: leave signals alone
        yield
        return
    previous_hook, sys.unraisablehook = sys.unraisablehook, unraisable
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        sys.unraisablehook = previous_hook
        _received.clear()


def _silence_stdout() -> None:
    """After a closed pipe: point stdout at /dev/null so the exit flush does not complain."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):  # not a real file (captured in tests)
        pass


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``flatlab`` console script; returns the exit status.

    0: done; 1: a notebook failed (``report``); 2: bad input, including a
    scenario whose run diverged (one line on stderr); 130 / 143: interrupted by
    SIGINT / SIGTERM. A closed stdout (``flatlab ... | head -1``) is not an error.
    Called without ``argv`` (the console script), a signal during ``simulate`` ends
    the process as soon as its line is printed (:func:`os._exit`, no interpreter
    shutdown; not with ``--scheduler``).

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments without the program name (``["simulate", "examples/paper.toml"]``);
        default ``sys.argv[1:]``. The commands are ``simulate``, ``paper``,
        ``report``, ``bench`` and ``margins`` (``flatlab COMMAND --help``).

    Returns
    -------
    int
        The exit status above.
    """
    handlers = {"simulate": _simulate, "paper": _paper, "report": _report, "bench": _bench,
                "margins": _margins}
    args = None
    with _signals():  # first: a signal at any moment after this ends with one line
        try:
            args = _parser().parse_args(argv)
            status = handlers[args.command](args)
            _signal_check()  # a signal whose exception was lost: still 130 / 143, one line
            return status
        except (KeyboardInterrupt, Terminated) as exc:
            return _interrupted(args, isinstance(exc, KeyboardInterrupt), argv)
        except BrokenPipeError:
            _silence_stdout()
            return 0
        except Exception:
            # C code that imports or calls Python can turn the exception of a signal into
            # its own (numpy's import: "PyCapsule_Import could not import module
            # 'datetime'"): after a signal, any error is the signal's
            if not _received:
                raise
            return _interrupted(args, _received[-1] == signal.SIGINT, argv)


def _interrupted(args, sigint: bool, argv) -> int:
    """The signal's one line; its status, or the end of the process (the console script)."""
    stage = getattr(args, "stage", None)
    tail = (f"the outputs in {stage.out} are complete"
            if stage is not None and stage.committed else "nothing written")
    word = "interrupted (SIGINT)" if sigint else "terminated (SIGTERM)"
    print(f"flatlab: {word}; {tail}", file=sys.stderr)
    status = 130 if sigint else 143
    if argv is None and _received and _nothing_left(args):  # leave now
        _exit_now(status)
    return status


def _nothing_left(args) -> bool:
    """Whether nothing but the interpreter's shutdown is left after a signal's line.

    ``simulate`` without a Dask client: its ``finally`` clauses have run. ``report``
    (notebook kernels), a Dask cluster's client and the other commands keep the
    ordinary shutdown, whose atexit handlers may still have work to do.
    """
    return getattr(args, "command", None) == "simulate" and getattr(args, "client", None) is None


def _exit_now(status: int) -> None:
    """End the process at once after a signal: flush the streams, then ``os._exit``.

    Everything that must happen has happened: the command's ``finally`` clauses have
    removed the staged ``--out`` folder (or the outputs were committed whole) and closed
    a Dask client, and the one line is printed. What is skipped is the interpreter's
    shutdown (atexit handlers, module teardown, freeing every array), which a signal
    asking the process to stop has no use for.
    """
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe or stream: nothing more to say there
            pass
    os._exit(status)


if __name__ == "__main__":
    sys.exit(main())
