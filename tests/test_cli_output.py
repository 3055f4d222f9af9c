"""The text the command prints for large formations: statistics, the worst robots, one warning.

Up to 20 robots the summary has a row per robot; beyond, the rows would be hundreds of
near-identical lines, so it gives min/median/max over the robots and the five with the
largest error, and repeated wheel-speed warnings collapse into one line with the count.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from flatlab.cli import main

ROOT = Path(__file__).resolve().parents[1]
WEDGE = (ROOT / "examples" / "wedge_shape.toml").read_text()


def run(capsys, tmp_path, text: str, *args: str):
    path = tmp_path / "s.toml"
    path.write_text(text)
    rc = main(["simulate", str(path), *args])
    out, err = capsys.readouterr()
    return rc, out, err


def test_a_large_formation_is_summarised_not_listed(capsys, tmp_path):
    rc, out, err = run(capsys, tmp_path, WEDGE.replace("count = 40", "count = 24"))
    assert rc == 0, err
    lines = out.splitlines()
    assert "over the 25 robots" in out
    labels = [line.split()[0] for line in lines]
    assert labels.count("min") == labels.count("median") == labels.count("max") == 1
    rows = [line for line in lines if re.match(r"(leader|f\d+) ", line)]
    assert len(rows) == 5  # the worst five, not 25
    assert len(lines) < 15


def test_a_small_formation_has_a_row_per_robot(capsys, tmp_path):
    rc, out, err = run(capsys, tmp_path, WEDGE.replace("count = 40", "count = 4"))
    assert rc == 0, err
    assert "over the" not in out
    assert [line.split()[0] for line in out.splitlines()[2:7]] == ["leader", "f1", "f2", "f3",
                                                                   "f4"]


FAST = WEDGE.replace("duration = 20.0 ", "duration = 3.0 ").replace("count = 40", "count = 30")


def test_repeated_wheel_speed_warnings_are_one_line_with_the_count(capsys, tmp_path):
    rc, out, err = run(capsys, tmp_path, FAST)
    assert rc == 0
    warnings = [line for line in err.splitlines() if line.startswith("flatlab: warning:")]
    assert len(warnings) == 1, err
    assert warnings[0].startswith("flatlab: warning: 31 robots exceed the wheels' limit")


def test_the_warning_reads_every_step_of_a_thinned_run(capsys, tmp_path):
    # output_dt = 0.7 s records t = 0, 0.7, 1.4, 2.1, ... and misses the plan's peak at 1.5 s
    # (55.4 rad/s recorded, 55.9 over every step): the warning quotes every step's peak, the
    # JSON's max_wheel_speed
    rc, out, err = run(capsys, tmp_path, "output_dt = 0.7\n" + FAST, "--json")
    assert rc == 0
    peak = json.loads(out)["robots"][0]["max_wheel_speed"]
    quoted = float(re.search(r"the run reached ([0-9.e+]+) rad/s", err).group(1))
    assert quoted == float(f"{peak:.4g}") == 55.9  # printed to 4 significant digits
