"""The ``flatlab`` command: simulate (JSON, summary, --out files), paper, and its error contract."""

from __future__ import annotations

import csv
import json
import re
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scenarios import FOLLOWER_KEYS, ONE_FOLLOWER, ROBOT_KEYS, follower, leader

import flatlab.paper
from flatlab.cli import main
from flatlab.outputs import RECORD_NAME

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
PAPER = EXAMPLES / "paper.toml"
ALL_EXAMPLES = sorted(EXAMPLES.glob("*.toml"))
CONVERGING = {"paper", "chain", "off_slot", "large_formation"}
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def one_json(text):
    """Parse ``text`` as exactly one JSON document (nothing but whitespace around it)."""
    doc, end = json.JSONDecoder().raw_decode(text.lstrip())
    assert text.lstrip()[end:].strip() == "", "more than one JSON document on stdout"
    return doc


# --- simulate ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def paper_json():
    from flatlab.run import run_scenario, summary
    from flatlab.scenario import load_scenario

    sc = load_scenario(PAPER)
    return summary(sc, run_scenario(sc)[1])


def test_simulate_json_prints_one_document_with_the_contract_keys(capsys):
    rc, out, err = run(capsys, "simulate", PAPER, "--json")
    assert rc == 0
    assert "Traceback" not in err
    doc = one_json(out)
    robots = doc["robots"]
    assert [r["name"] for r in robots] == ["leader", "follower1", "follower2"]
    assert [r["role"] for r in robots] == ["leader", "follower", "follower"]
    assert ROBOT_KEYS <= set(robots[0])
    for r in robots[1:]:
        assert ROBOT_KEYS | FOLLOWER_KEYS <= set(r)
        assert r["leader"] == "leader"
    for r in robots:
        assert len(r["final_pose"]) == 3 and all(np.isfinite(r["final_pose"]))
        assert 0.0 <= r["final_tracking_error"] <= r["max_tracking_error"]
        assert 0.0 <= r["rms_tracking_error"] <= r["max_tracking_error"]
        assert r["final_tracking_error"] < 1e-3
    for r in robots[1:]:
        assert abs(r["final_distance_error"]) < 1e-3 and abs(r["final_bearing_error"]) < 1e-3
    np.testing.assert_allclose(robots[0]["final_pose"][:2], [1.5, 0.5], atol=1e-3)
    assert doc["scenario"]["duration"] == 15.0 and doc["scenario"]["robots"] == 3


def test_simulate_json_matches_the_library(capsys, paper_json):
    _, out, _ = run(capsys, "simulate", PAPER, "--json")
    doc = one_json(out)
    for got, want in zip(doc["robots"], paper_json["robots"], strict=True):
        assert got["name"] == want["name"]
        assert got["final_pose"] == pytest.approx(want["final_pose"], abs=1e-12)
        assert got["max_tracking_error"] == pytest.approx(want["max_tracking_error"], abs=1e-12)


def test_simulate_human_summary_lists_every_robot(capsys, paper_json):
    rc, out, err = run(capsys, "simulate", PAPER)
    assert rc == 0 and err == ""
    assert out.lstrip()[0] != "{"
    lines = out.splitlines()
    assert "3 robots" in lines[0] and "15 s" in lines[0]
    header = lines[1]
    for title in ("final err [m]", "max err [m]", "rms err [m]", "final dist err [m]",
                  "final bear err [rad]"):
        assert title in header
    for r in paper_json["robots"]:
        (line,) = [ln for ln in lines if ln.split() and ln.split()[0] == r["name"]]
        assert f"{r['final_tracking_error']:.3g}" in line
        assert f"{r['max_tracking_error']:.3g}" in line
        if r["role"] == "follower":
            assert f"{r['final_distance_error']:.3g}" in line
    assert "0.0000" not in out  # tiny values in scientific notation, not a wall of zeros


def _png_size(path):
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC, f"{path.name} is not a PNG"
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24]), len(data)


def test_simulate_out_writes_csv_summary_and_pngs(capsys, tmp_path):
    out_dir = tmp_path / "run"
    rc, out, err = run(capsys, "simulate", PAPER, "--json", "--out", out_dir)
    assert rc == 0, err
    doc = one_json(out)
    files = {Path(f).name for f in doc["files"]}
    assert {"trajectories.csv", "summary.json"} <= files
    assert {p.name for p in out_dir.iterdir()} == files | {RECORD_NAME}  # + flatlab's record
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".flatlab-")]  # no temp left

    # CSV: header with units, one row per sample, numeric
    with open(out_dir / "trajectories.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    assert header[0] == "t [s]"
    assert all("[" in h and h.endswith("]") for h in header)
    for name in ("leader", "follower1", "follower2"):
        assert f"{name}.x [m]" in header and f"{name}.theta [rad]" in header
        assert f"{name}.bearing_error [rad]" in header
    data = np.loadtxt(out_dir / "trajectories.csv", delimiter=",", skiprows=1)
    sc = doc["scenario"]
    t_end = sc["duration"] + sc.get("settle", 0.0)
    n = round(t_end / sc["dt"]) + 1
    assert data.shape == (n, len(header)) and n > 100
    assert np.all(np.isfinite(data))
    np.testing.assert_allclose(data[:, 0], np.linspace(0, t_end, n), atol=1e-9)
    col = {h: i for i, h in enumerate(header)}
    np.testing.assert_allclose(data[0, col["follower1.x [m]"]], -0.49)
    np.testing.assert_allclose(
        data[-1, [col["leader.x [m]"], col["leader.y [m]"]]], [1.5, 0.5], atol=1e-6
    )
    e = np.hypot(data[:, col["follower2.e_x [m]"]], data[:, col["follower2.e_y [m]"]])
    assert e[-1] == pytest.approx(doc["robots"][2]["final_tracking_error"], abs=1e-8)

    # summary.json is the same document as stdout (without the file list)
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["robots"] == doc["robots"]

    pngs = sorted(out_dir.glob("*.png"))
    assert {p.name for p in pngs} >= {"paths.png", "tracking_errors.png", "formation_errors.png"}
    for p in pngs:
        (w, h), size = _png_size(p)
        assert w >= 200 and h >= 200 and size > 5000


def test_simulate_out_into_an_existing_folder(capsys, tmp_path):
    keep = tmp_path / "notes.txt"
    keep.write_text("mine")
    small = tmp_path / "small.toml"
    small.write_text(BASE.replace("duration = 15.0", "duration = 3.0\ndt = 0.05"))
    rc, out, _ = run(capsys, "simulate", small, "--out", tmp_path)
    assert rc == 0
    assert keep.read_text() == "mine"
    assert (tmp_path / "trajectories.csv").is_file()
    assert f"wrote {tmp_path / 'summary.json'}" in out


MC_TRIALS = re.compile(r"^(trials\s*=\s*)\d+", re.MULTILINE)


@pytest.mark.parametrize("path", ALL_EXAMPLES, ids=[p.stem for p in ALL_EXAMPLES])
def test_every_example_runs(capsys, tmp_path, path):
    text = path.read_text()
    if 'model = "mujoco"' in text:
        pytest.importorskip("mujoco", reason="the MuJoCo example needs 'flatlab[mujoco]'")
    if MC_TRIALS.search(text):  # a Monte Carlo example: the same file with a few trials
        path = tmp_path / path.name
        path.write_text(MC_TRIALS.sub(r"\g<1>4", text))
    rc, out, err = run(capsys, "simulate", path, "--json")
    assert rc == 0, err
    assert "Traceback" not in err
    doc = one_json(out)
    assert len(doc["robots"]) >= 1
    for r in doc["robots"]:
        assert all(np.isfinite(r["final_pose"]))
        assert np.isfinite(r["max_tracking_error"])
    if path.stem in CONVERGING:
        for r in doc["robots"]:
            assert r["final_tracking_error"] < 1e-3, r


def test_examples_include_the_documented_ones():
    assert CONVERGING <= {p.stem for p in ALL_EXAMPLES}


def test_console_script_runs_as_a_process():
    exe = Path(sys.executable).with_name("flatlab")
    proc = subprocess.run(
        [str(exe), "simulate", str(PAPER), "--json"],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    doc = one_json(proc.stdout)
    assert [r["name"] for r in doc["robots"]] == ["leader", "follower1", "follower2"]
    assert all(r["final_tracking_error"] < 1e-3 for r in doc["robots"])


# --- paper ------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def table_rows():
    # tests/test_paper.py checks the table's values; here only how the command prints it
    # (dt = 0.05 gives the same statuses, 5x cheaper)
    return flatlab.paper.reproduction_table(dt=0.05)


@pytest.fixture
def cached_table(monkeypatch, table_rows):
    monkeypatch.setattr(flatlab.paper, "reproduction_table", lambda **kw: table_rows)
    return table_rows


def test_paper_prints_the_table(capsys, cached_table, monkeypatch):
    monkeypatch.setenv("FLATLAB_PROGRESS", "1")  # the progress lines, as on a terminal
    rc, out, err = run(capsys, "paper")
    assert rc == 0
    progress = err.splitlines()
    assert progress[-2].startswith("flatlab: paper: errata checks: ") and " (100%)" in progress[-2]
    assert progress[-1].startswith("flatlab: paper: the reproduction record")
    assert all(line.startswith("flatlab: paper: ") for line in progress)
    lines = out.splitlines()
    for row in cached_table:
        assert any(ln.startswith(row["status"]) and row["quantity"][:40] in ln for ln in lines)
    n_err = sum(r["status"] == "erratum" for r in cached_table)
    assert f"{len(cached_table)} quantities: " in out and f"{n_err} erratum" in out
    (theta,) = [ln for ln in lines if ln[13:].startswith("Table 1 theta")]
    assert theta.startswith("erratum")
    assert max(len(ln) for ln in lines) <= 100


def test_paper_json_is_valid_json_with_rows(capsys, cached_table):
    rc, out, err = run(capsys, "paper", "--json")
    assert rc == 0 and err == ""  # no progress lines where stderr is not a terminal
    doc = one_json(out)
    assert set(doc) == {"rows", "errata"}
    assert len(doc["rows"]) == len(cached_table)
    for got, want in zip(doc["rows"], cached_table, strict=True):
        assert set(got) == {"quantity", "paper", "flatlab", "status", "note", "assumptions"}
        assert got["quantity"] == want["quantity"] and got["status"] == want["status"]
    eq24 = [r for r in doc["rows"] if r["quantity"].startswith("eq. (24)")]
    assert len(eq24) == 6 and all(r["status"] == "agrees" for r in eq24)
    assert doc["errata"] and all(e["passed"] is True for e in doc["errata"])


# --- errors -----------------------------------------------------------------------------------

BASE = ONE_FOLLOWER + follower("f2", "f1", distance=0.5, bearing=0.0)


def _edit(old, new, count=1):
    assert BASE.count(old) >= count, old
    return BASE.replace(old, new, count)


ERRORS = {
    # kind: (file text, key path, what must be said)
    "wrong type": (
        _edit("duration = 15.0", 'duration = "15"'),
        "duration",
        ["must be a number in (0, inf) s", "string '15'"],
    ),
    "out of range": (
        _edit("distance = 0.5\n", "distance = -0.5\n"),
        "followers[1].distance",
        ["(0, inf)", "-0.5"],
    ),
    "nan literal": (
        _edit("distance = 0.5\n", "distance = nan\n"),
        "followers[1].distance",
        ["finite", "(0, inf)", "nan"],
    ),
    "inf literal": (
        _edit("distance = 0.5\n", "distance = inf\n"),
        "followers[1].distance",
        ["finite", "(0, inf)", "inf"],
    ),
    "unknown key": (
        _edit("distance = 0.5\n", "distnce = 0.5\n"),
        "followers[1].distnce",
        ["unknown key", "did you mean 'distance'", "accepted keys", "bearing"],
    ),
    "missing key": (
        _edit("goal = [1.5, 0.5]\n", ""),
        "leader.goal",
        ["missing required key", "array of 2 numbers"],
    ),
    "unstable gains": (
        _edit("x = [2.0, 1.0]", "x = [2.0, -1.0]"),
        "leader.gains.x",
        ["unstable", "rho0 > 0 and rho1 > 0"],
    ),
    "marginal gains": (
        _edit("x = [2.0, 1.0]", "x = [2.0, 0.0]"),
        "leader.gains.x",
        ["marginally stable", "rho0 > 0 and rho1 > 0"],
    ),
    "unknown leader": (
        _edit('leader = "f1"', 'leader = "f9"'),
        "followers[1].leader",
        ["unknown robot 'f9'", "'leader', 'f1', 'f2'"],
    ),
    "cyclic leaders": (
        _edit('name = "f1"\n', 'name = "f1"\nleader = "f2"\n'),
        "followers[0].leader",
        ["cyclic", "f1 -> f2 -> f1", "must end at the leader"],
    ),
    "dt > duration": (
        _edit("duration = 15.0\n", "duration = 15.0\ndt = 20.0\n"),
        "dt",
        ["(0, duration]", "20.0"],
    ),
}


def _assert_one_clear_error(err, path, must):
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("flatlab: error: ")
    assert str(path) in lines[0]
    for text in must:
        assert text in lines[0], (text, lines[0])


@pytest.mark.parametrize("kind", list(ERRORS))
def test_bad_scenario_exits_2_with_one_message(capsys, tmp_path, kind):
    text, key, must = ERRORS[kind]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out_dir = tmp_path / "out"
    rc, out, err = run(capsys, "simulate", path, "--json", "--out", out_dir)
    assert rc == 2
    assert out == ""
    _assert_one_clear_error(err, path, [f"{path}: {key}: ", *must])
    assert not out_dir.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


@pytest.mark.parametrize(
    ("text", "must"),
    [
        # malformed TOML names the line
        (_edit("start = [0.0, 0.0]", "start = [0.0, 0.0] oops"), ["malformed TOML", "line 3"]),
        # a missing file
        (None, ["cannot read scenario file", "no such file"]),
    ],
    ids=["malformed", "missing"],
)
def test_unreadable_scenario_is_one_clear_error(capsys, tmp_path, text, must):
    path = tmp_path / ("nope.toml" if text is None else "bad.toml")
    if text is not None:
        path.write_text(text)
    out_dir = tmp_path / "out"
    rc, out, err = run(capsys, "simulate", path, "--out", out_dir)
    assert rc == 2 and out == ""
    _assert_one_clear_error(err, path, must)
    assert not out_dir.exists()


def test_error_leaves_an_existing_out_folder_unchanged(capsys, tmp_path):
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    (out_dir / "old.csv").write_text("1,2\n")
    path = tmp_path / "bad.toml"
    path.write_text(ERRORS["out of range"][0])
    rc, _, err = run(capsys, "simulate", path, "--out", out_dir)
    assert rc == 2 and "followers[1].distance" in err
    assert [p.name for p in out_dir.iterdir()] == ["old.csv"]
    assert (out_dir / "old.csv").read_text() == "1,2\n"


def test_unwritable_out_is_a_clean_error(capsys, tmp_path):
    blocker = tmp_path / "file.txt"
    blocker.write_text("not a folder")
    small = tmp_path / "small.toml"
    small.write_text(BASE.replace("duration = 15.0", "duration = 2.0\ndt = 0.1"))
    out_dir = blocker / "run"
    rc, out, err = run(capsys, "simulate", small, "--json", "--out", out_dir)
    assert rc == 2 and out == ""
    _assert_one_clear_error(err, out_dir, ["--out", "cannot write"])
    assert blocker.read_text() == "not a folder"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file.txt", "small.toml"]


DIVERGING = (
    "dt = 0.5\n"
    + leader(x=(1e6, 1e3), y=(1e6, 1e3))
    + "initial = [0.1, 0.0, 0.0]\n"
)


def test_diverging_simulation_is_a_clean_error(capsys, tmp_path):
    path = tmp_path / "div.toml"
    path.write_text(DIVERGING)
    out_dir = tmp_path / "out"
    with np.errstate(all="ignore"):
        rc, out, err = run(capsys, "simulate", path, "--out", out_dir)
    assert rc == 2 and out == ""
    _assert_one_clear_error(err, path, ["dt"])
    assert not out_dir.exists()


@pytest.mark.parametrize(
    "argv",
    [[], ["simulate"], ["bogus"], ["simulate", "x.toml", "--bogus"], ["paper", "--out", "x"]],
)
def test_argparse_misuse_exits_2(capsys, argv):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert "usage: flatlab" in err and "flatlab: error:" in err
    assert "Traceback" not in err


def test_monte_carlo_out_writes_statistics_and_histograms(capsys, tmp_path):
    text = (EXAMPLES / "monte_carlo.toml").read_text()
    path = tmp_path / "mc.toml"
    path.write_text(MC_TRIALS.sub(r"\g<1>6", text.replace("duration = 15.0", "duration = 4.0")
                                  .replace("settle = 5.0", "settle = 1.0")))
    out_dir = tmp_path / "out"
    rc, out, err = run(capsys, "simulate", path, "--out", out_dir)
    assert rc == 0, err
    assert "Monte Carlo: 6 trials" in out
    table = out[out.index("Monte Carlo:"):]
    for label in ("final tracking err   m", "final dist err       m", "final bear err       rad",
                  "max wheel speed      rad/s"):
        assert label in table
    assert "unit" in table.splitlines()[1]
    doc = json.loads((out_dir / "summary.json").read_text())
    mc = doc["monte_carlo"]
    assert mc["trials"] == 6 and 0.0 <= mc["fraction_kept_formation"] <= 1.0
    for r in mc["robots"]:
        p = r["final_tracking_error"]
        assert 0.0 <= p["p50"] <= p["p95"] <= p["max"]
    assert "monte_carlo.png" in doc["files"]
    (w, h), size = _png_size(out_dir / "monte_carlo.png")
    assert w > 600 and h > 400 and size > 20000


def test_large_formation_starts_off_its_slots(capsys):
    from flatlab.run import run_scenario
    from flatlab.scenario import load_scenario

    sc = load_scenario(EXAMPLES / "large_formation.toml")
    assert all(f.initial is not None for f in sc.followers)
    _, res = run_scenario(sc)
    err = res.tracking_error
    assert np.all(err[0, 1:] > 0.1)  # every follower starts at least 10 cm from its slot
    assert np.all(err[-1] < 1e-6)
