"""Test-suite configuration shared by every test module."""

from __future__ import annotations

import sys

import matplotlib
import pytest
from hypothesis import settings

# Figures render off screen, whatever MPLBACKEND says; set before any test imports pyplot.
matplotlib.use("Agg")

# Property tests draw the same examples on every run and keep no example database, so a
# run (locally or in CI) is reproducible and a failure seen once is seen again.
settings.register_profile("flatlab", derandomize=True, database=None)
settings.load_profile("flatlab")


@pytest.fixture(autouse=True)
def _close_figures():
    """Close every figure a test leaves open (figure tests draw many)."""
    yield
    plt = sys.modules.get("matplotlib.pyplot")
    if plt is not None:
        plt.close("all")


@pytest.fixture(scope="session")
def paper_formation_run():
    """The paper's formation from Table 2's start, closed loop, at a coarse 0.05 s step."""
    from flatlab import paper
    from flatlab.simulate import simulate_formation

    return simulate_formation(paper.formation(), initial=paper.table2_initial_poses(), dt=0.05)


@pytest.fixture(autouse=True)
def _no_forced_progress(monkeypatch):
    """The suite's own environment decides nothing: a test that wants progress lines sets
    FLATLAB_PROGRESS itself (a developer's FLATLAB_PROGRESS=1 would add lines to stderr)."""
    monkeypatch.delenv("FLATLAB_PROGRESS", raising=False)


@pytest.fixture
def no_run(monkeypatch):
    """Fail the test if a scenario reaches the simulation."""
    import flatlab.run

    def never(*a, **k):
        raise AssertionError("the run started")

    monkeypatch.setattr(flatlab.run, "run_scenario", never)
