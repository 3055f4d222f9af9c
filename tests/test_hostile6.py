"""Hostile input, round 5: the baseline laws' default gains against ``dt``; the plan check's
blind spots (slots that jump near a rest, grids coarser than ``dt``, the follower frame).

Every case is refused before the run or judged by the plan check alone, except the few
accepted edges that are run (short, coarse ``dt``) to show that they do not diverge.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scenarios import ONE_FOLLOWER

import flatlab.run
from flatlab.cli import main
from flatlab.errors import ScenarioError
from flatlab.laws import SPEED_LOOP_RATIO
from flatlab.limits import divergence
from flatlab.scenario import loads_scenario


def run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def refused(capsys, tmp_path, text, key, *fragments, name="bad.toml"):
    """``flatlab simulate`` on ``text``: exit 2, one line naming ``key``, the run never started."""
    path = tmp_path / name
    path.write_text(text)
    rc, out, err = run(capsys, "simulate", path)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and out == "", (rc, out, err)
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"flatlab: error: {path}: {key}: "), lines[0]
    for f in fragments:
        assert f in lines[0], (f, lines[0])
    return lines[0]


@pytest.fixture
def no_run(monkeypatch):
    """Fail the test if a scenario reaches the simulation."""

    def never(*a, **k):
        raise AssertionError("the run started")

    monkeypatch.setattr(flatlab.run, "run_scenario", never)


# --- the baseline laws' default gains against dt ----------------------------------------------

#: The follower's gains of ONE_FOLLOWER, x = [3, 2], y = [8, 5]: x is its slower output (poles
#: -1 +- i sqrt(2), decay 1; y's decay 2.5 - sqrt(1.75) = 1.18), so omega_n = sqrt(3) and every
#: speed loop's default k_v = 4 sqrt(3) = 6.93 1/s, faster than the leader's (4 sqrt(2)).
DEFAULT_KV = SPEED_LOOP_RATIO * math.sqrt(3.0)


def law_text(dt: float, law: str = "kanayama", dynamic: bool = False) -> str:
    text = f"dt = {dt}\n" + ONE_FOLLOWER
    text += '[plant]\nmodel = "dynamic"\n' if dynamic else ""
    if law == "desai":
        return text + '[formation]\nfollower_law = "desai"\n'
    return text + f'[controller]\nlaw = "{law}"\n'


@pytest.mark.parametrize(
    ("law", "dynamic", "bound"),
    # RK4 with the law in every stage keeps e' = -k e only while k dt < 2.785; sampled and
    # held, while k dt < 2 (the bounds of the written gains)
    [("kanayama", False, 2.785), ("kanayama", True, 2.0), ("desai", False, 2.785)],
)
def test_a_default_speed_loop_gain_too_fast_for_dt_names_the_option(
    capsys, tmp_path, no_run, law, dynamic, bound
):
    # Before: no gain was written, so none was checked; at this dt the default k_v made the
    # loop unstable and the run ended "dt: the simulation diverged" (Kanayama) or blamed
    # dt and the follower's gains after the run (Desai). The flatness gains themselves are
    # stable there (their bound is larger).
    dt = 1.05 * bound / DEFAULT_KV  # 5 % past the bound
    limit = bound / dt
    line = refused(capsys, tmp_path, law_text(round(dt, 4), law, dynamic),
                   f"controller.{law}.kv", f"its default {DEFAULT_KV:.4g} 1/s",
                   "'f1' (followers[0].gains)", f"set kv < {limit:.3g} 1/s at this dt")
    assert "stable only below" in line


@pytest.mark.parametrize("law", ["kanayama", "desai"])
def test_a_default_speed_loop_gain_just_within_dt_runs(law):
    # 5 % within RK4's bound the defaults are accepted and the run stays bounded (a coarse
    # dt: 40 steps of 15 s); the leader's and follower's errors stay well within the scene
    dt = round(0.95 * 2.785 / DEFAULT_KV, 4)
    sc = loads_scenario(law_text(dt, law), "ok.toml")
    with np.errstate(all="ignore"):
        _, res = flatlab.run.run_scenario(sc)
    assert divergence(res) is None


def test_a_written_speed_loop_gain_replaces_the_failing_default():
    # the default kv fails at this dt, a slower kv written is what the message asks for: the
    # scenario is then accepted (the other defaults, kx = 2 and the rates omega_n, 2 zeta
    # omega_n of ky and ktheta, are within 2.785 / dt = 6.3 1/s)
    dt = 1.05 * 2.785 / DEFAULT_KV
    with pytest.raises(ScenarioError) as err:
        loads_scenario(law_text(dt), "kv.toml")
    assert err.value.key == "controller.kanayama.kv"
    loads_scenario(law_text(dt) + "[controller.kanayama]\nkv = 5.0\n", "kv.toml")


def test_a_default_longitudinal_gain_names_kx(capsys, tmp_path, no_run):
    # kx's default 2 zeta omega_n is the slower output's rho1, the sum of its two poles: with
    # the leader's gains [25, 10] (a double pole at -5, |s| dt = 1.5 at dt = 0.3, stable) it
    # is 10 1/s, and 10 x 0.3 = 3 > 2.785. kx is the law's first option, so it is named first
    # (kv's default 20 1/s fails too: one key at a time, as for the written gains).
    text = law_text(0.3).replace("gains = { x = [2.0, 1.0], y = [9.0, 6.0] }",
                                 "gains = { x = [25.0, 10.0], y = [25.0, 10.0] }", 1)
    refused(capsys, tmp_path, text, "controller.kanayama.kx", "its default 10 1/s",
            "'leader' (leader.gains)", "set kx < 9.28 1/s at this dt")
