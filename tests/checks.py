"""Numerical checks shared by the test modules."""

import numpy as np


def assert_jets_match_differences(path, t, order: int, h: float) -> None:
    """Every derivative of ``path.flag(t, order)`` matches a central difference of the one below.

    The tolerance is ``1e-6`` of the derivative's own size (at least of 1).
    """
    f = path.flag(t, order)
    for k in range(1, order + 1):
        fd = (path.flag(t + h, order)[..., k - 1] - path.flag(t - h, order)[..., k - 1]) / (2 * h)
        np.testing.assert_allclose(f[..., k], fd, atol=1e-6 * max(1.0, np.abs(f[..., k]).max()))


def run_cli(capsys, *argv):
    """``flatlab`` with ``argv`` in this process: ``(exit code, stdout, stderr)``."""
    from flatlab.cli import main

    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def refused(capsys, tmp_path, text, key, *fragments, name="bad.toml"):
    """``flatlab simulate`` on ``text``: exit 2, one line naming ``key``, the run never started."""
    path = tmp_path / name
    path.write_text(text)
    rc, out, err = run_cli(capsys, "simulate", path)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and out == "", (rc, out, err)
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"flatlab: error: {path}: {key}: "), lines[0]
    for f in fragments:
        assert f in lines[0], (f, lines[0])
    return lines[0]
