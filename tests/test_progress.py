"""Progress lines: on stderr, only to a terminal or when asked, never with --quiet."""

from __future__ import annotations

import io
from pathlib import Path

import pytest

from flatlab.cli import main
from flatlab.progress import ENV, Progress, progress_wanted

ROOT = Path(__file__).resolve().parents[1]


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_is_printed_to_a_terminal_only_unless_forced(monkeypatch):
    monkeypatch.delenv(ENV, raising=False)
    assert progress_wanted(Terminal()) and not progress_wanted(io.StringIO())
    assert not progress_wanted(Terminal(), quiet=True)
    monkeypatch.setenv(ENV, "1")
    assert progress_wanted(io.StringIO()) and not progress_wanted(io.StringIO(), quiet=True)
    monkeypatch.setenv(ENV, "0")
    assert not progress_wanted(Terminal())


def test_a_line_at_most_every_interval_and_always_at_the_end():
    out = Terminal()
    p = Progress("Monte Carlo", 10, "trials", interval=3600.0, stream=out)
    for done in range(0, 11):
        p(done)
    lines = out.getvalue().splitlines()
    # 0 done prints nothing; 1 prints (the first line); 2..9 fall inside the interval; 10 ends
    assert len(lines) == 2, lines
    assert lines[0].startswith("flatlab: Monte Carlo: 1/10 trials (10%), ")
    assert lines[0].endswith(" s left")
    assert lines[1].startswith("flatlab: Monte Carlo: 10/10 trials (100%), ")
    silent = Terminal()
    q = Progress("x", 3, "y", enabled=False, stream=silent)
    q(3)
    assert silent.getvalue() == ""


SMALL = ((ROOT / "examples" / "monte_carlo.toml").read_text()
         .replace("duration = 15.0", "duration = 4.0").replace("settle = 5.0 ", "settle = 1.0 ")
         .replace("trials = 1000", "trials = 4\nchunk_size = 2"))


@pytest.mark.parametrize("quiet", [False, True])
def test_the_sweep_reports_its_progress_unless_quiet(tmp_path, capsys, monkeypatch, quiet):
    monkeypatch.setenv(ENV, "1")  # captured stderr is not a terminal
    path = tmp_path / "mc.toml"
    path.write_text(SMALL)
    assert main(["simulate", str(path), "--json"] + (["--quiet"] if quiet else [])) == 0
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("flatlab: Monte Carlo:")]
    if quiet:
        assert lines == []
    else:
        assert lines and lines[-1].startswith("flatlab: Monte Carlo: 4/4 trials (100%)"), err
