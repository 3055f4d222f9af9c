"""Start-up of the command against numpy's own import: the ratios of issue "Performance II".

Runs ``python -c "import numpy"``, ``flatlab --help`` and ``flatlab simulate
examples/paper.toml --json`` seven times each, interleaved (so a change of load hits all
three), and prints the medians and their ratios to numpy's import. Run from the repository:
``.venv/bin/python benchmarks/startup_bench.py``.
"""

import os
import statistics
import subprocess
import sys
import time

PY = sys.executable
EXE = os.path.join(os.path.dirname(PY), "flatlab")
CASES = {
    "python -c 'import numpy'": [PY, "-c", "import numpy"],
    "flatlab --help": [EXE, "--help"],
    "flatlab simulate examples/paper.toml --json": [EXE, "simulate", "examples/paper.toml",
                                                    "--json"],
}
REPEAT = 7


def main() -> None:
    times = {k: [] for k in CASES}
    for _ in range(REPEAT):
        for name, cmd in CASES.items():
            t0 = time.perf_counter()
            subprocess.run(cmd, stdout=subprocess.DEVNULL, check=True)
            times[name].append(time.perf_counter() - t0)
    base = statistics.median(times["python -c 'import numpy'"])
    print(f"load average {os.getloadavg()[0]:.1f}; median of {REPEAT} interleaved runs")
    for name, values in times.items():
        m = statistics.median(values)
        print(f"{name:<48} {m:6.2f} s  {m / base:5.1f}x numpy's import")


if __name__ == "__main__":
    main()
