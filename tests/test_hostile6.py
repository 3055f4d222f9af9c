"""Hostile input, round 5: the baseline laws' default gains against ``dt``; the plan check's
blind spots (slots that jump near a rest, grids coarser than ``dt``, the follower frame).

Every case is refused before the run or judged by the plan check alone, except the few
accepted edges that are run (short, coarse ``dt``) to show that they do not diverge.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from checks import refused, run_cli
from scenarios import ONE_FOLLOWER

import flatlab.limits
import flatlab.run
from flatlab.errors import ScenarioError
from flatlab.laws import SPEED_LOOP_RATIO
from flatlab.limits import check_plan, divergence
from flatlab.scenario import loads_scenario

ROOT = Path(__file__).resolve().parents[1]


run = run_cli  # (exit code, stdout, stderr) of flatlab in this process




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


# --- the plan check: slots that jump near a rest ----------------------------------------------

GAINS = "gains = { x = [2.0, 1.0], y = [9.0, 6.0] }\n"
FGAINS = "gains = { x = [3.0, 2.0], y = [8.0, 5.0] }\n"


def turning_start(heading: float, distance: float | None = 0.5, frame: str = "leader",
                  duration: float = 10.0, feedforward: bool = False) -> str:
    """A 1 m rest-to-rest leader that starts facing ``heading`` and one follower behind it.

    Without ``feedforward`` the law fades its turn below ``v_floor`` (``[controller]
    rest_feedforward = false``) and the slots are planned on headings regularised there,
    as the robots then turn: the case where a slot can dash near a rest.
    """
    ff = f"[controller]\nrest_feedforward = {str(feedforward).lower()}\n"
    text = (f"duration = {duration}\ndt = 0.01\n[leader]\nstart = [0, 0]\ngoal = [1, 0]\n"
            f"start_heading = {heading}\n{GAINS}{ff}[formation]\nbearing_frame = \"{frame}\"\n")
    if distance is None:
        return text
    return text + f'[[followers]]\nname = "f1"\ndistance = {distance}\nbearing = 0.0\n{FGAINS}'


def message_numbers(err) -> list[float]:
    import re

    return [float(x) for x in re.findall(r"(-?\d+\.?\d*(?:e[-+]?\d+)?) m/s", str(err))]


def test_a_slot_that_dashes_off_near_a_rest_is_refused(capsys, tmp_path, no_run, monkeypatch):
    # The leader starts facing back (3 rad) and turns round while still crawling (3.6 mm/s at
    # t = 1.42 s, below v_floor = 0.01 m/s, where the slots' heading rates are regularised):
    # the slot 0.5 m behind it hangs on the exact heading and moves 3.7 cm in one step, 3.7
    # m/s, while its own derivatives (and its plan anywhere else) say at most 0.78 m/s. Its
    # direction was never judged there (and with REST_WINDOW = 0.2 the instant lies within
    # the excuse near the rest): the run asked the follower to jump, exit 0.
    line = refused(capsys, tmp_path, turning_start(3.0), "leader.start_heading",
                   "'f1' moves 0.037 m in one step of dt = 0.01 s at t = 1.42 s",
                   "faster than its plan drives anywhere", "accepted: at most 2 x that speed")
    dash, peak = message_numbers(line)
    assert dash > flatlab.limits.MAX_DASH * peak
    monkeypatch.setattr(flatlab.limits, "REST_WINDOW", 0.2)
    with pytest.raises(ScenarioError, match="moves 0.037 m in one step") as err:
        check_plan(loads_scenario(turning_start(3.0)))
    assert err.value.key == "leader.start_heading"
    # the same distance measured independently: the slot's planned positions every dt
    sc = loads_scenario(turning_start(3.0))
    fm = flatlab.limits._formation(sc)
    t = np.arange(0.0, 10.0 + 1e-9, 0.01)
    p = fm.planned_jets(t, 0)[:, 1, :, 0]
    assert np.max(np.hypot(*np.diff(p, axis=0).T)) == pytest.approx(0.037, abs=5e-4)  # 3 digits


def test_with_the_feedforward_the_same_start_plans_its_slot_without_a_dash():
    # with the law's rest feed-forward (the default) the slots are built on the exact heading
    # down to 1e-8 m/s: the slot swings round with the leader instead of hanging and dashing,
    # and between two samples it moves no further than its own derivatives say (the mean
    # value theorem: at most its peak speed x dt, up to the peak being sampled on the grid)
    sc = loads_scenario(turning_start(3.0, feedforward=True))
    check_plan(sc)
    fm = flatlab.limits._formation(sc)
    t = np.arange(0.0, 10.0 + 1e-9, 0.01)
    jets = fm.planned_jets(t, 1)[:, 1]
    step = np.hypot(*np.diff(jets[..., 0], axis=0).T)
    peak = np.hypot(*jets[..., 1].T).max()
    assert step.max() <= 1.01 * peak * 0.01


def test_near_a_rest_a_slot_may_turn_freely_only_while_it_barely_moves():
    # Starting 1 rad off the line, the leader's heading swings round at the start while it is
    # at rest: the slot 0.5 m behind moves less than twice what the leader may drive there
    # (2 x 3 v_floor), and its turns are excused as before; 50 m behind, the same swing moves
    # the slot 0.2 m per step (20 m/s): now judged as mid-leg, and it turns by 0.63 rad in a
    # step (it was excused: exit 0).
    check_plan(loads_scenario(turning_start(1.0, 0.5)))
    with pytest.raises(ScenarioError, match=r"'f1' turns by 0\.6\d* rad in one step") as err:
        check_plan(loads_scenario(turning_start(1.0, 50.0)))
    assert err.value.key == "followers[0].distance"


def test_the_examples_pass_the_plan_check_with_their_dashes_measured():
    # every example moves, between two samples, by at most its peak speed x their spacing (the
    # mean value theorem for a plan whose positions and derivatives agree), half MAX_DASH
    for path in sorted((ROOT / "examples").glob("*.toml")):
        if "mujoco" in path.name:
            continue
        seen = {}
        real = flatlab.limits._Judged.raise_if_bad

        def spy(self, sc, error, seen=seen, real=real):
            seen["ratio"] = float(np.max(self.dash / np.maximum(self.peak, 1e-300)))
            return real(self, sc, error)

        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(flatlab.limits._Judged, "raise_if_bad", spy)
            check_plan(loads_scenario(path.read_text(), str(path)))
        # 1 up to rounding and the peak sampled on the same grid (a few parts in 1e4 here)
        assert seen["ratio"] <= 1.0 + 1e-3, (path.name, seen)


# --- the plan check on a grid coarser than dt ---------------------------------------------------


def test_a_short_turn_between_coarse_samples_is_found(monkeypatch):
    # Starting 3.13 rad off the line, the leader turns round in a few steps at t = 1.42 s
    # (0.79 rad in one step of dt = 0.01 s). With 203 samples over 10 s (h = 4.9 dt: what
    # PLAN_SAMPLES gives a formation of 10,000 robots on a 2,000-step run) the turn was split
    # between two intervals of about pi / 2 each, whose ends turn slowly: its mean rate,
    # 1.5 rad / 4.9 steps, passed (exit 0). Now such intervals, where the derivatives cannot
    # bound the turn, are sampled again every dt.
    sc = loads_scenario(turning_start(3.13, None))
    with pytest.raises(ScenarioError, match="turns by") as fine:
        check_plan(sc)
    monkeypatch.setattr(flatlab.limits, "PLAN_SAMPLES", 203)
    with pytest.raises(ScenarioError, match="turns by") as coarse:
        check_plan(sc)
    assert fine.value.key == coarse.value.key == "leader.start_heading"
    # the refined samples start at the coarse ones, so the step's phase differs from the
    # fine grid's: both above the bound (0.79 and 0.74 rad)
    for err in (fine, coarse):
        turn = float(str(err.value).split("turns by ")[1].split(" rad")[0])
        assert turn > flatlab.limits.MAX_TURN_PER_STEP


def test_the_examples_pass_on_coarse_grids_and_the_cost_stays_bounded(monkeypatch):
    # 600 robot-samples: 200 samples per run (h = 7.5 to 25 dt); every example still passes
    # (the intervals sampled again are those near rests, where the speed vanishes)
    monkeypatch.setattr(flatlab.limits, "PLAN_SAMPLES", 600)
    for path in sorted((ROOT / "examples").glob("*.toml")):
        if "mujoco" not in path.name:
            check_plan(loads_scenario(path.read_text(), str(path)))
    # the cost: on the grid at most PLAN_SAMPLES robot-samples, or 201 samples of every robot
    # (the grid's floor), and at most PLAN_SAMPLES more sampled again
    real = flatlab.limits._planned_derivatives
    count = []

    def counting(fm, t, *a, **k):
        for block in real(fm, t, *a, **k):
            width = block[2].shape[1]
            count.append(len(block[0]) * width)
            yield block

    monkeypatch.setattr(flatlab.limits, "_planned_derivatives", counting)
    monkeypatch.setattr(flatlab.limits, "PLAN_SAMPLES", 20_000)
    text = (ROOT / "examples" / "wedge_shape.toml").read_text()
    text = text.replace("count = 40", "count = 400").replace("spacing = 0.3", "spacing = 0.02")
    check_plan(loads_scenario(text, "wedge.toml"))  # 401 robots: 200 samples of 2,000 steps
    grid, again = count[0], sum(count[1:])
    assert grid == 201 * 401 and 0 < again <= 20_000, count


# --- the plan check in the follower frame -------------------------------------------------------


def reversing(frame: str, distance: float, bearing: float, dt: float) -> str:
    """examples/stop_and_reverse.toml (forwards, stop, back up) with another follower slot."""
    text = (ROOT / "examples" / "stop_and_reverse.toml").read_text()
    text = text.replace("[[followers]]", f'[formation]\nbearing_frame = "{frame}"\n[[followers]]')
    text = text.replace("distance = 0.4", f"distance = {distance}")
    text = text.replace("bearing = 0.0 ", f"bearing = {bearing} ")
    return text.replace("duration = 30.0", f"duration = 30.0\ndt = {dt}")


def test_a_follower_frame_slot_is_judged_by_its_own_heading(capsys, tmp_path, no_run):
    # With bearing_frame = "follower" the slot 1 cm from the leader, at bearing 1.4 (lever
    # l cos(phi) = 1.7 mm), hangs on the follower's own heading, a trailer of the leader:
    # when the leader backs up the trailer jackknifes, its heading swinging round at up to
    # 22 rad/s (0.65 rad per step of dt = 0.03 s). The leader-frame geometry the check used
    # (the slot 1 cm off the leader's own path) saw nothing; in the leader frame it is fine.
    text = reversing("follower", 0.01, 1.4, 0.03)
    refused(capsys, tmp_path, text, "followers[0].distance",
            "hanging on its own heading, bearing_frame = 'follower'", "t = 19.5",
            "use a longer distance or a bearing nearer 0 or pi")
    check_plan(loads_scenario(reversing("leader", 0.01, 1.4, 0.03)))
    # at dt = 0.01 s the same swing is 0.22 rad per step: accepted
    check_plan(loads_scenario(reversing("follower", 0.01, 1.4, 0.01)))


def test_the_follower_frame_heading_is_the_one_the_run_drives():
    # The trailer heading the check integrates against the simulated follower's (the complete
    # follower-frame law, dt = 0.01 s): the swing after the cusp at 15 s starts from the
    # unstable equilibrium (heading against the motion), so when it comes depends on the
    # perturbation, growing as exp(s / L): the robot's millimetre errors against the plan's
    # rounding shift it by L ln(1e13) = 30 L = 5 cm of the leader's travel, under a second at
    # its speed there; after it, both settle on the stable branch and agree to the robot's
    # tracking error over its lever (here about 1e-5 rad; 1e-3 allowed).
    sc = loads_scenario(reversing("follower", 0.01, 1.4, 0.01))
    check_plan(sc)
    _, res = flatlab.run.run_scenario(sc)
    fm = flatlab.limits._formation(sc)
    theta = [b[5][0][:, 0] for b in flatlab.limits._follower_frame(sc, fm, res.t) if b[5]][0]
    robot = res.state[:, 1, 2]
    crossing = [res.t[np.argmax(np.abs(th) > np.pi / 2)] for th in (robot, theta)]
    assert 15.0 < crossing[1] and abs(crossing[0] - crossing[1]) < 1.0, crossing
    k = np.searchsorted(res.t, 25.0)
    assert abs(np.angle(np.exp(1j * (robot[k] - theta[k])))) < 1e-3


def test_a_leader_frame_jump_is_no_jump_in_the_follower_frame():
    # the leader turning round at a crawl swings a leader-frame slot round with its heading
    # (refused above); a follower-frame slot hangs on the follower's own heading and only
    # follows the leader's motion, which is slow there: accepted, and the run keeps the
    # follower within its 0.5 m link of its slot
    with pytest.raises(ScenarioError, match="moves 0.037 m"):
        check_plan(loads_scenario(turning_start(3.0)))
    sc = loads_scenario(turning_start(3.0, frame="follower"))  # dt = 0.01 s: a 3 s run
    check_plan(sc)
    with np.errstate(all="ignore"):
        _, res = flatlab.run.run_scenario(sc)
    assert divergence(res) is None and np.nanmax(res.tracking_error[:, 1]) < 0.5


def test_the_trailer_scan_is_the_step_by_step_integration():
    # _trailer_offsets computes every step of the trailer at once (products of 2 x 2 maps);
    # step by step, the same splitting (turn with the parent, then tan(delta / 2) scaled by
    # the decay): equal to rounding, 5,000 steps of about 1e-16 rad each (1e-12 allowed), for
    # a settling (L > 0) and a jackknifing (L < 0) trailer
    rng = np.random.default_rng(0)
    n, k = 5000, 3
    alpha = np.cumsum(rng.normal(0.0, 0.05, (n, k)), axis=0)
    for sign in (1.0, -1.0):
        decay = np.exp(-sign * np.abs(rng.normal(0.0, 0.01, (n - 1, k))))
        theta0 = rng.uniform(-3.0, 3.0, k)
        theta, steps = theta0.copy(), [theta0.copy()]
        for j in range(1, n):
            x = np.angle(np.exp(1j * (alpha[j] - theta)))
            theta = alpha[j] - 2.0 * np.arctan(np.tan(0.5 * x) * decay[j - 1])
            steps.append(theta.copy())
        scan = alpha - flatlab.limits._trailer_offsets(alpha[0] - theta0, np.diff(alpha, axis=0),
                                                       decay)
        assert np.max(np.abs(np.angle(np.exp(1j * (np.array(steps) - scan))))) < 1e-12
