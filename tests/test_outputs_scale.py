"""--out of large runs: netCDF-4 with named dimensions (npz without it); CSV for small runs."""

import csv

import numpy as np
import pytest

from flatlab import outputs as outputs_mod
from flatlab.cli import main
from flatlab.outputs import _COLUMNS, RECORD_NAME
from flatlab.run import run_scenario
from flatlab.scenario import loads_scenario

TEXT = """
duration = 4.0
dt = 0.02
{extra}
[formation.shape]
kind = "grid"
count = {count}
spacing = 0.4
gains = {{ x = [3.0, 2.0], y = [8.0, 5.0] }}
[leader]
start = [0.0, 0.0]
goal = [1.5, 0.5]
gains = {{ x = [2.0, 1.0], y = [9.0, 6.0] }}
"""


def _run(tmp_path, count, extra="", capsys=None):
    path = tmp_path / "s.toml"
    path.write_text(TEXT.format(count=count, extra=extra))
    out = tmp_path / "out"
    assert main(["simulate", str(path), "--out", str(out)]) == 0
    return path, out


def test_large_runs_write_netcdf_with_named_dimensions(tmp_path):
    h5netcdf = pytest.importorskip("h5netcdf")
    pytest.importorskip("h5py")
    path, out = _run(tmp_path, 149, "output_dt = 0.1")
    names = sorted(p.name for p in out.iterdir())
    assert names == [
        RECORD_NAME,  # flatlab's record of what it wrote there
        "formation_errors.png",
        "paths.png",
        "summary.json",
        "tracking_errors.png",
        "trajectories.nc",
    ]
    _, res = run_scenario(loads_scenario(TEXT.format(count=149, extra="output_dt = 0.1")))
    with h5netcdf.File(out / "trajectories.nc", "r") as f:
        assert f["trajectories"].dimensions == ("time", "robot", "field")
        assert f["trajectories"].shape == (len(res.t), 150, len(_COLUMNS))
        np.testing.assert_allclose(f["time"][:], res.t)
        assert [s.decode() for s in f["robot"][:]] == list(res.names)
        assert [s.decode() for s in f["field"][:]] == [c for c, _ in _COLUMNS]
        assert [s.decode() for s in f["unit"][:]] == [u for _, u in _COLUMNS]
        data = f["trajectories"][:]
    np.testing.assert_array_equal(data[..., 0], res.state[..., 0])
    np.testing.assert_array_equal(data[..., 13], res.bearing_error)
    np.testing.assert_array_equal(f_parent(out), res.parent)


def f_parent(out):
    import h5netcdf

    with h5netcdf.File(out / "trajectories.nc", "r") as f:
        return f["parent"][:]


def test_without_the_extra_large_runs_write_npz_and_say_so(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(outputs_mod, "netcdf_available", lambda: False)
    _, out = _run(tmp_path, 120)
    assert (out / "trajectories.npz").is_file() and not (out / "trajectories.nc").exists()
    err = capsys.readouterr().err
    assert "pip install 'flatlab[netcdf]'" in err and "trajectories.nc" in err
    with np.load(out / "trajectories.npz") as z:
        assert z["x"].shape == (201, 121)


def test_small_runs_keep_the_csv_columns(tmp_path):
    _, out = _run(tmp_path, 5, "output_dt = 0.2")
    with open(out / "trajectories.csv") as fh:
        rows = list(csv.reader(fh))
    head = rows[0]
    assert head[:5] == [
        "t [s]",
        "leader.x [m]",
        "leader.y [m]",
        "leader.theta [rad]",
        "leader.v [m/s]",
    ]
    assert "f5.bearing_error [rad]" in head and len(head) == 1 + 6 * len(_COLUMNS)
    assert len(rows) == 1 + 21  # 0, 0.2, ... 4.0 s
