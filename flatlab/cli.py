"""The ``flatlab`` command: ``simulate``, ``paper``, ``report``, ``bench``.

Errors in the input (a bad scenario file, a bad value) end with exit status 2
and one message on stderr naming the file, the key and what is accepted; no
traceback, and nothing is written under ``--out``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

import numpy as np

__all__ = ["main"]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse's own usage errors: exit 2 too
        self.print_usage(sys.stderr)
        self.exit(2, f"flatlab: error: {message}\n")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="flatlab", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    s = sub.add_parser("simulate", help="simulate a scenario file (TOML)")
    s.add_argument("scenario", help="scenario file, see docs/scenario.md")
    s.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    s.add_argument("--out", metavar="DIR", help="write trajectories (CSV) and figures (PNG)")
    pp = sub.add_parser("paper", help="the paper's reported values against flatlab's")
    pp.add_argument("--json", action="store_true", help="print the table as JSON")
    r = sub.add_parser("report", help="execute the notebooks and render HTML")
    r.add_argument("--out", metavar="DIR", default="reports", help="output folder (reports)")
    r.add_argument("--notebooks", metavar="DIR", help="notebook folder (./notebooks)")
    b = sub.add_parser("bench", help="time planning and simulation against python-control/scipy")
    b.add_argument("--json", action="store_true", help="print the results as one JSON document")
    b.add_argument("--quick", action="store_true", help="fewer robots and repeats (< 2 min)")
    return p


def _fail(message: str) -> int:
    print(f"flatlab: error: {message}", file=sys.stderr)
    return 2


def _simulate(args) -> int:
    from .run import run_monte_carlo, run_scenario, summary, write_outputs
    from .scenario import ScenarioError, load_scenario

    try:
        sc = load_scenario(args.scenario)
    except ScenarioError as exc:
        return _fail(str(exc))
    try:
        with np.errstate(over="ignore", invalid="ignore"):
            fm, result = run_scenario(sc)
            mc = run_monte_carlo(sc) if sc.monte_carlo is not None else None
    except FloatingPointError as exc:
        return _fail(f"{args.scenario}: the simulation diverged ({exc}); use a smaller dt or "
                     "slower gains (fastest error pole * dt well below 1), or a shorter "
                     "plant.delay")
    except ValueError as exc:  # e.g. dt vs duration, caught by the simulator
        return _fail(f"{args.scenario}: {exc}")
    doc = summary(sc, result)
    if mc is not None:
        doc["monte_carlo"] = mc.to_json()
    if args.out:
        try:
            files = write_outputs(sc, result, args.out)
        except OSError as exc:
            return _fail(f"--out {args.out}: cannot write: {exc.strerror or exc}")
        doc["files"] = [str(f) for f in files]
    from .metrics import wheel_speed_warnings  # an infeasible plan must not run silently

    limits = sc.true_robot if sc.plant.model == "dynamic" and sc.true_robot else sc.robot
    for line in wheel_speed_warnings(fm, result, limits, sc.controller.saturate_wheels):
        print(f"flatlab: warning: {line}", file=sys.stderr)
    if args.json:
        print(json.dumps(doc, indent=2))
        return 0
    print(f"{sc.source}: {len(doc['robots'])} robots, {sc.duration:g} s, "
          f"dt = {doc['scenario']['dt']:g} s, bearing frame {sc.formation.bearing_frame}, "
          f"references {sc.formation.reference}")
    print(f"{'robot':<12} {'final err (m)':>14} {'max err (m)':>12} {'rms err (m)':>12} "
          f"{'dist err (m)':>13} {'bear err (rad)':>15}")
    for r in doc["robots"]:
        d = f"{r['final_distance_error']:13.2e}" if "final_distance_error" in r else " " * 13
        b = f"{r['final_bearing_error']:15.2e}" if "final_bearing_error" in r else " " * 15
        print(f"{r['name']:<12} {r['final_tracking_error']:14.2e} {r['max_tracking_error']:12.4f}"
              f" {r['rms_tracking_error']:12.4f} {d} {b}")
    if "monte_carlo" in doc:
        _print_monte_carlo(doc["monte_carlo"])
    for f in doc.get("files", []):
        print(f"wrote {f}")
    return 0


def _print_monte_carlo(mc: dict) -> None:
    print(f"\nMonte Carlo: {mc['trials']} trials (seed {mc['seed']}), formation kept in "
          f"{100 * mc['fraction_kept_formation']:.1f}% (every follower within tolerance)")
    print(f"{'robot':<12} {'quantity':<22} {'p50':>10} {'p95':>10} {'max':>10}")
    for r in mc["robots"]:
        for key in ("final_tracking_error", "final_distance_error", "final_bearing_error"):
            if key in r:
                p = r[key]
                print(f"{r['name']:<12} {key:<22} {p['p50']:10.2e} {p['p95']:10.2e} "
                      f"{p['max']:10.2e}")


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, tuple | list):
        return "(" + ", ".join(_fmt(x) for x in v) + ")"
    if isinstance(v, dict):
        return "; ".join(f"{k}: {_fmt(x)}" for k, x in v.items())
    return str(v)


def _paper(args) -> int:
    from .paper import reproduction_table

    rows = reproduction_table()
    if args.json:
        print(json.dumps({"rows": rows}, indent=2, default=str))
        return 0
    mark = {True: "yes", False: "NO", None: "-"}
    print(f"{'quantity':<70} {'paper':<26} {'flatlab':<30} agrees")
    for r in rows:
        print(f"{r['quantity']:<70} {_fmt(r['paper']):<26} {_fmt(r['flatlab']):<30} "
              f"{mark[r['agrees']]}")
        if r["note"]:
            print(f"    note: {r['note']}")
    n_no = sum(r["agrees"] is False for r in rows)
    print(f"\n{len(rows)} quantities, {n_no} disagree with the paper as printed "
          "(each explained in its note and in notebooks/08-reproduction-and-errata.ipynb)")
    return 0


def _report(args) -> int:
    from .report import main as report_main

    argv = ["--out", args.out] + (["--notebooks", args.notebooks] if args.notebooks else [])
    return report_main(argv)


def _bench(args) -> int:
    from .bench import format_report, run

    def progress(msg: str) -> None:
        print(f"flatlab bench: {msg} ...", file=sys.stderr, flush=True)

    results = run(quick=args.quick, progress=progress)
    print(json.dumps(results, indent=2) if args.json else format_report(results))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``flatlab`` console script; returns the exit status."""
    args = _parser().parse_args(argv)
    handlers = {"simulate": _simulate, "paper": _paper, "report": _report, "bench": _bench}
    return handlers[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
