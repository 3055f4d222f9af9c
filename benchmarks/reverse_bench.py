"""Cost of UnicycleFlatSystem's flat maps inside python-control, against a kincar-style system.

python-control calls a flat system's ``reverse`` once per sample and per cost
evaluation (``SystemTrajectory.eval``, ``point_to_point`` with a cost,
``solve_flat_ocp``), so its cost per call is what a user waits for. This script
times, one sample per call as python-control makes them:

- ``UnicycleFlatSystem.reverse`` on moving samples and on samples at rest, and ``forward``;
- the same maps written as python-control's kincar example writes its own (a few
  numpy lines, no rest handling beyond ``omega = 0`` at ``v = 0``);
- ``control.flatsys.solve_flat_ocp`` on the paper's problem (Table 1's line,
  0 -> (1.5, 0.5) m in 15 s from rest with the line's heading, input-effort
  cost, terminal cost 1e3 |x(15) - x_f|^2, basis ``PolyFamily(8, 15)``) with
  both systems, and how far their optimal coefficients are apart.

    .venv/bin/python benchmarks/reverse_bench.py --label after
    PYTHONPATH=<older flatlab> .venv/bin/python benchmarks/reverse_bench.py --label before

writes ``results/reverse-<label>.json`` and, when both labels exist, the figure
``results/reverse.png``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import timeit
import warnings
from pathlib import Path

import control.flatsys as fs
import control.optimal as opt
import numpy as np

import flatlab
from flatlab.bench import machine_info
from flatlab.flatness import UnicycleFlatSystem
from flatlab.models import extended_rhs
from flatlab.trajectory import rest_to_rest

H = math.atan2(0.5, 1.5)
X0, XF = [0.0, 0.0, H, 0.0], [1.5, 0.5, H, 0.0]
#: Below this speed (m/s) the kincar-style reverse sets omega = 0. Without it the plan's first
#: sample -- at rest up to python-control's least-squares round-off, |F'| ~ 1e-17 m/s -- gives
#: omega = 0/0 noise in the cost, and the optimiser another answer than flatlab's system.
KINCAR_REST = 1e-9


def kincar_forward(x, u, params=None):
    """The unicycle's forward map as python-control's kincar example writes its own."""
    c, s = np.cos(x[2]), np.sin(x[2])
    return [np.array([x[0], x[3] * c, u[0] * c - x[3] * u[1] * s]),
            np.array([x[1], x[3] * s, u[0] * s + x[3] * u[1] * c])]


def kincar_reverse(zflag, params=None):
    """The unicycle's reverse map as python-control's kincar example writes its own.

    The same arithmetic as flatlab's where the robot moves (``v = |F'|``, then ``u_bar`` and
    ``omega`` from the heading), so that ``solve_flat_ocp``'s optimiser -- whose answer on this
    problem moves with the last bit of the cost -- takes the same steps on both systems.
    """
    x, u = np.zeros(4), np.zeros(2)
    x[0], x[1] = zflag[0][0], zflag[1][0]
    x[2] = np.arctan2(zflag[1][1], zflag[0][1])
    c, s = np.cos(x[2]), np.sin(x[2])
    x[3] = np.hypot(zflag[0][1], zflag[1][1])
    u[0] = zflag[0][2] * c + zflag[1][2] * s
    u[1] = (zflag[1][2] * c - zflag[0][2] * s) / x[3] if x[3] > KINCAR_REST else 0.0
    return x, u


def kincar_system():
    return fs.flatsys(kincar_forward, kincar_reverse, lambda t, x, u, p: extended_rhs(x, u), None,
                      inputs=["u_bar", "omega"], states=["x", "y", "theta", "v"],
                      outputs=["x", "y", "theta", "v"], name="kincar_style")


def _per_call(fn, args, repeat: int) -> float:
    """Best-of-``repeat`` microseconds per call over the sample list ``args``."""
    def loop():
        for a in args:
            fn(*a)
    return 1e6 * min(timeit.repeat(loop, number=1, repeat=repeat)) / len(args)


def map_costs(repeat: int = 7) -> dict:
    """Microseconds per call of the flat maps, one sample per call."""
    flatlab_sys, kincar = UnicycleFlatSystem(heading_at_rest=H), kincar_system()
    t = np.linspace(0.1, 14.9, 400)
    ref = rest_to_rest([0, 0], [1.5, 0.5], 15.0)
    flags = [np.ascontiguousarray(f) for f in ref.flag(t, 2)]  # (2, 3): python-control's layout
    rest = [np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]), np.array([[1.5, 0.0, -0.01],
                                                                      [0.5, 0.0, -0.003]])] * 200
    x, u = ref.eval(t)
    states = [(x[:, i].copy(), u[:, i].copy()) for i in range(t.size)]
    p = flatlab_sys.params
    return {
        "flatlab_reverse": _per_call(flatlab_sys.reverse, [(f, p) for f in flags], repeat),
        "flatlab_reverse_at_rest": _per_call(flatlab_sys.reverse, [(f, p) for f in rest], repeat),
        "flatlab_forward": _per_call(flatlab_sys.forward, [(a, b, p) for a, b in states], repeat),
        "kincar_reverse": _per_call(kincar.reverse, [(f, {}) for f in flags], repeat),
        "kincar_forward": _per_call(kincar.forward, [(a, b, {}) for a, b in states], repeat),
    }


def solve_paper_ocp(sys, n_timepts: int):
    """``solve_flat_ocp`` on the paper's problem; (seconds, coefficients, cost)."""
    cost = opt.quadratic_cost(sys, np.zeros((4, 4)), np.diag([1.0, 1.0]))
    term = opt.quadratic_cost(sys, 1e3 * np.eye(4), None, x0=XF)
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # scipy's "precision loss" note, both alike
        traj = fs.solve_flat_ocp(sys, np.linspace(0.0, 15.0, n_timepts), X0, [0.0, 0.0], cost,
                                 terminal_cost=term, basis=fs.PolyFamily(8, 15.0))
    return time.perf_counter() - start, np.concatenate(traj.coeffs), float(traj.cost)


def ocp_costs(timepts=(6, 31)) -> list[dict]:
    rows = []
    for n in timepts:
        secs_f, coef_f, cost_f = solve_paper_ocp(UnicycleFlatSystem(heading_at_rest=H), n)
        secs_k, coef_k, cost_k = solve_paper_ocp(kincar_system(), n)
        rows.append({"timepts": n, "flatlab_s": secs_f, "kincar_s": secs_k,
                     "ratio": secs_f / secs_k,
                     "coeff_max_diff": float(np.abs(coef_f - coef_k).max()),
                     "cost_flatlab": cost_f, "cost_kincar": cost_k})
    return rows


def report(res: dict) -> str:
    m, c = res["maps_us"], res["machine"]
    lines = [f"flat maps and solve_flat_ocp ({res['label']}, flatlab {res['flatlab']}, "
             f"{c['cpu']}, {c['cores']} cores, load {c['load_average']}, {res['date']})",
             "  microseconds per call, one sample per call (best of 7):"]
    lines += [f"    {k:28s} {v:8.1f}" for k, v in m.items()]
    lines.append("  solve_flat_ocp on the paper's problem (PolyFamily(8, 15)):")
    for r in res["ocp"]:
        lines.append(f"    {r['timepts']:3d} timepts: flatlab {r['flatlab_s']:6.2f} s, "
                     f"kincar-style {r['kincar_s']:6.2f} s, ratio {r['ratio']:.2f}, "
                     f"coefficients apart by {r['coeff_max_diff']:.1e}")
    return "\n".join(lines)


def plot(before: dict, after: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    names = ["reverse", "reverse_at_rest", "forward"]
    x = np.arange(len(names))
    w = 0.27
    a.bar(x - w, [before["maps_us"][f"flatlab_{n}"] for n in names], w, label="flatlab before")
    a.bar(x, [after["maps_us"][f"flatlab_{n}"] for n in names], w, label="flatlab after")
    kin = [after["maps_us"].get(f"kincar_{n}", np.nan) for n in names]
    a.bar(x + w, kin, w, label="kincar-style")
    a.set_xticks(x, ["reverse (moving)", "reverse (at rest)", "forward"])
    a.set_ylabel("microseconds per call")
    a.set_yscale("log")
    a.legend(fontsize=8)
    a.set_title("One sample per call, as python-control calls")
    n = [r["timepts"] for r in after["ocp"]]
    x = np.arange(len(n))
    b.bar(x - w, [r["flatlab_s"] for r in before["ocp"]], w, label="flatlab before")
    b.bar(x, [r["flatlab_s"] for r in after["ocp"]], w, label="flatlab after")
    b.bar(x + w, [r["kincar_s"] for r in after["ocp"]], w, label="kincar-style")
    b.set_xticks(x, [f"{k} timepts" for k in n])
    b.set_ylabel("seconds")
    b.legend(fontsize=8)
    b.set_title("solve_flat_ocp, the paper's problem")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--label", default="after")
    p.add_argument("--timepts", default="6,31", help="comma-separated numbers of time points")
    p.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    res = {"label": args.label, "flatlab": str(Path(flatlab.__file__).parent),
           "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "machine": machine_info(),
           "maps_us": map_costs(),
           "ocp": ocp_costs(tuple(int(n) for n in args.timepts.split(",")))}
    (out / f"reverse-{args.label}.json").write_text(json.dumps(res, indent=2) + "\n")
    print(report(res))
    files = {lab: out / f"reverse-{lab}.json" for lab in ("before", "after")}
    if all(f.exists() for f in files.values()):
        plot(*(json.loads(files[lab].read_text()) for lab in ("before", "after")),
             out / "reverse.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
