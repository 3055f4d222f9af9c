"""What a user waits for, for two or more source trees, run interleaved on the same machine.

Each case is a fresh interpreter (start-up included, as a user waits): the command on the
shipped examples, and the library's entry points called from a script. The trees are run
one after the other inside every repetition (A, B, C, A, B, C, ...), so a change of load hits
all of them, and the medians are printed with each tree's ratio to the first. Export a tree
of an older revision and pass its folder (the one holding ``flatlab/``)::

    git archive <rev> flatlab examples | tar -x -C /tmp/flatlab-<rev>
    .venv/bin/python benchmarks/ab_bench.py /tmp/flatlab-<rev> .

Each tree runs in its own folder (so its ``flatlab`` is the one imported, checked first); the
scenario files are read from the current repository's ``examples/`` for every tree.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable

#: The library calls, each one small script (imports and the run: what a user's script costs).
LIBRARY = {
    "simulate_formation, the paper's case": (
        "from flatlab import paper\nfrom flatlab.simulate import simulate_formation\n"
        "simulate_formation(paper.formation(), initial=paper.table2_initial_poses())"),
    "simulate_formation, Kanayama's law (RK4, the law in every stage)": (
        "import flatlab.laws\nfrom flatlab import paper\n"
        "from flatlab.engine import LawContext, make_law\n"
        "from flatlab.simulate import simulate_formation\nfm = paper.formation()\n"
        "simulate_formation(fm, initial=paper.table2_initial_poses(), "
        "law=make_law('kanayama', LawContext(fm.rho0, fm.rho1)))"),
    "simulate_robust, dynamic plant, 1 trial": (
        "from flatlab import paper\nfrom flatlab.robust import RobustSetup, simulate_robust\n"
        "simulate_robust(RobustSetup(paper.formation()), 1)"),
    "monte_carlo, dynamic plant, 200 trials": (
        "from flatlab import paper\nfrom flatlab.robust import RobustSetup, monte_carlo\n"
        "monte_carlo(RobustSetup(paper.formation()), 200)"),
    "python-control input_output_response, the paper's case": (
        "import control as ct\nfrom flatlab import bench, paper\n"
        "from flatlab.simulate import formation_initial_state, time_grid\n"
        "from flatlab.tracking import ControllerConfig\n"
        "fm = paper.formation(); t = time_grid(15.0, 0.01)\n"
        "sys_ = bench.python_control_formation(fm, ControllerConfig(v_floor=fm.v_floor, "
        "keep_direction=False))\n"
        "U = fm.planned_references(t).reshape(len(t), -1).T\n"
        "x0 = formation_initial_state(fm, paper.table2_initial_poses())\n"
        "ct.input_output_response(sys_, t, U, x0.ravel())"),
}
#: The command on the shipped examples.
COMMAND = {
    "flatlab simulate examples/paper.toml --json": ["examples/paper.toml"],
    "flatlab simulate examples/monte_carlo.toml --json": ["examples/monte_carlo.toml"],
    "flatlab simulate examples/large_formation.toml --json": ["examples/large_formation.toml"],
}


def _time(cmd: list[str], tree: Path) -> float:
    # run in the tree itself: the interpreter puts its working folder first on sys.path
    env = dict(os.environ, PYTHONPATH=str(tree), FLATLAB_PROGRESS="0")
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=tree, env=env, stdout=subprocess.DEVNULL,
                          stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed in {tree}:\n{proc.stderr}")
    return wall


def cases(only_library: bool) -> dict[str, list[str]]:
    out = {name: [PY, "-c", code] for name, code in LIBRARY.items()}
    if not only_library:
        out |= {name: [PY, "-m", "flatlab.cli", "simulate", *(str(ROOT / a) for a in args),
                       "--json"] for name, args in COMMAND.items()}
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("trees", nargs="+", type=Path, help="folders holding flatlab/ (first: base)")
    ap.add_argument("--repeat", type=int, default=5, help="interleaved repetitions (5)")
    ap.add_argument("--library", action="store_true", help="the library calls only")
    args = ap.parse_args(argv)
    trees = [t.resolve() for t in args.trees]
    todo = cases(args.library)
    for tree in trees:  # each tree runs its own code, not the installed one
        probe = subprocess.run([PY, "-c", "import flatlab; print(flatlab.__file__)"], cwd=tree,
                               env=dict(os.environ, PYTHONPATH=str(tree)), capture_output=True,
                               text=True, check=True).stdout.strip()
        if not Path(probe).is_relative_to(tree):
            raise SystemExit(f"{tree}: imports flatlab from {probe}")
    times = {(name, tree): [] for name in todo for tree in trees}
    for _ in range(args.repeat):
        for name, cmd in todo.items():
            for tree in trees:
                times[name, tree].append(_time(cmd, tree))
    load = os.getloadavg()
    print(f"median wall time of {args.repeat} interleaved runs, start-up included; "
          f"load average {load[0]:.1f} {load[1]:.1f} at the end")
    head = "".join(f"{t.name[:18]:>20}" for t in trees)
    print(f"{'case':<62}{head}")
    for name in todo:
        med = [statistics.median(times[name, t]) for t in trees]
        cells = "".join(f"{m:>11.2f} s {m / med[0]:5.2f}x" for m in med)
        print(f"{name:<62}{cells}")


if __name__ == "__main__":
    main()
