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
    s.add_argument("--animate", action="store_true", help="with --out: also formation.gif")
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

    if args.animate and not args.out:
        return _fail("--animate needs --out DIR (the animation is written as DIR/formation.gif)")
    try:
        sc = load_scenario(args.scenario)
    except ScenarioError as exc:
        return _fail(str(exc))
    try:
        with np.errstate(over="ignore", invalid="ignore"):
            _, result = run_scenario(sc)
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
            files = write_outputs(sc, result, args.out, animate=args.animate)
        except OSError as exc:
            return _fail(f"--out {args.out}: cannot write: {exc.strerror or exc}")
        doc["files"] = [str(f) for f in files]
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
    import textwrap

    from .paper import STATUSES, reproduction_table

    try:
        from .errata import errata

        records = [r.to_json() for r in errata()]
    except ImportError as exc:  # sympy is an extra
        return _fail(f"paper: the errata checks need sympy ({exc}); install it with "
                     "pip install 'flatlab[notebooks]'")
    rows = reproduction_table()
    if args.json:
        print(json.dumps({"rows": rows, "errata": records}, indent=2, default=str))
        return 0
    width = 100

    def block(label: str, text: str) -> list[str]:
        return textwrap.wrap(text, width, initial_indent=f"    {label}: ",
                             subsequent_indent=" " * (6 + len(label)))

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
    counts = ", ".join(f"{sum(r['status'] == s for r in rows)} {s}" for s in STATUSES)
    print(f"\n{len(rows)} quantities: {counts}")
    print(f"\n{len(records)} errata and omissions (check fails on the printed form, passes on "
          "the corrected one):")
    for e in records:
        mark = "passed" if e["passed"] else "FAILED"
        print("\n".join(textwrap.wrap(f"{mark:<7}{e['check']:<9}{e['where']}: {e['correct']}",
                                      width, subsequent_indent=" " * 16)))
    print("\nstatus:")
    for k, v in STATUSES.items():
        print("\n".join(textwrap.wrap(f"{k:<13}{v}", width, subsequent_indent=" " * 13)))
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
