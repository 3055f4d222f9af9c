"""Time ``simulate_formation`` with the flatlab package found first on ``sys.path``.

Used to compare revisions on the same machine: export an older tree and put it first::

    git archive <rev> flatlab | tar -x -C /tmp/flatlab-<rev>
    PYTHONPATH=/tmp/flatlab-<rev> .venv/bin/python benchmarks/compare_revisions.py
    .venv/bin/python benchmarks/compare_revisions.py

Prints one JSON line per case: robots, steps, best wall time of the whole
``simulate_formation`` call and ns per robot-step; with ``--loop``, of the general
integration loop alone (``rk4`` with ``closed_loop_rhs``, references precomputed). The
formations are built here (the paper's leader, followers in rows of nine), so that any
revision with ``Formation``/``Follower`` runs them.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import flatlab
from flatlab import Follower, Formation, paper, simulate_formation


def formation(n_robots: int, seed: int = 0):
    if n_robots == 3:
        return paper.formation(), paper.table2_initial_poses()
    base = paper.formation()
    gains = base.gains
    followers = [Follower(f"f{i + 1}", 0.4 + 0.16 * (i // 9) + 0.02 * (i % 9),
                          -0.9 + 0.2 * (i % 9), gains[1 + i % 2]) for i in range(n_robots - 1)]
    fm = Formation(base.trajectory, base.leader_gains, followers)
    slots = fm.planned_references(np.array([0.0]))[0, :, :, 0]
    rng = np.random.default_rng(seed)
    return fm, np.column_stack([slots + rng.normal(scale=0.05, size=slots.shape),
                                np.zeros(n_robots)])


def loop(fm, init, steps: int):
    """``rk4`` with ``closed_loop_rhs`` on precomputed planned references (kinematic plant)."""
    from flatlab.simulate import (
        Plant,
        closed_loop_rhs,
        formation_initial_state,
        half_step_grid,
        rk4,
        time_grid,
    )
    from flatlab.tracking import ControllerConfig

    t = time_grid(0.01 * steps, 0.01)
    planned = fm.planned_jets(half_step_grid(t), 3)[..., :3]
    f = closed_loop_rhs(Plant(), planned, fm.rho0, fm.rho1, ControllerConfig(v_floor=fm.v_floor))
    x0 = formation_initial_state(fm, init)
    return lambda: rk4(f, x0, t)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", default="3:1500,100:1500,1000:1500,10000:150",
                   help="robots:steps pairs (dt = 0.01 s)")
    p.add_argument("--repeat", type=int, default=2)
    p.add_argument("--loop", action="store_true", help="time the general integration loop only")
    args = p.parse_args()
    for case in args.cases.split(","):
        robots, steps = map(int, case.split(":"))
        fm, init = formation(robots)
        run = loop(fm, init, steps) if args.loop else (
            lambda fm=fm, init=init, steps=steps: simulate_formation(
                fm, dt=0.01, duration=0.01 * steps, initial=init))
        best = float("inf")
        for _ in range(args.repeat if robots * steps <= 2_000_000 else 1):
            t0 = time.perf_counter()
            run()
            best = min(best, time.perf_counter() - t0)
        print(json.dumps({"flatlab": flatlab.__file__, "loop_only": args.loop,
                          "robots": robots, "steps": steps,
                          "seconds": round(best, 4),
                          "ns_per_robot_step": round(best / (robots * steps) * 1e9, 1)}),
              flush=True)


if __name__ == "__main__":
    main()
