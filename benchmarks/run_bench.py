"""Run ``flatlab.bench`` and keep the results in ``benchmarks/results/``.

    .venv/bin/python benchmarks/run_bench.py            # the full run (several minutes)
    .venv/bin/python benchmarks/run_bench.py --quick    # about a minute

``{full,quick}.json`` holds every number (with the machine it ran on), ``.txt`` the
tables ``flatlab bench`` prints, ``scaling-{full,quick}.png`` the scaling figure.
``benchmarks/README.md`` quotes the full run.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

from flatlab.bench import format_report, plot_scaling, run  # noqa: E402
from flatlab.plotting import style  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = run(quick=args.quick, progress=lambda m: print(f"... {m}", file=sys.stderr,
                                                              flush=True))
    stem = "quick" if args.quick else "full"
    (out / f"{stem}.json").write_text(json.dumps(results, indent=2) + "\n")
    text = format_report(results)
    (out / f"{stem}.txt").write_text(text + "\n")
    style()
    plot_scaling(results).savefig(out / f"scaling-{stem}.png", dpi=110)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
