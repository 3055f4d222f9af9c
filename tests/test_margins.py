"""flatlab.margins and ``flatlab margins``: closed forms, sampled loops, delay limits, the CLI."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import control as ct
import numpy as np
import pytest
from scenarios import ONE_FOLLOWER

from flatlab import limits
from flatlab.cli import main
from flatlab.margins import (
    closed_form,
    delay_limit_steps,
    design_gains,
    disturbance_errors,
    format_margins,
    loop,
    loop_margins,
    margins,
    predicted_delay_limit,
    radius_error_range,
    scenario_margins,
    sensitivities,
)
from flatlab.scenario import load_scenario
from flatlab.tracking import FlatGains

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "examples" / "paper.toml"
MONTE_CARLO = ROOT / "examples" / "monte_carlo.toml"
PAPER_GAINS = [(2.0, 1.0), (9.0, 6.0), (3.0, 2.0), (8.0, 5.0)]


def run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def strict_loads(text):
    def bad(name):
        raise ValueError(f"non-strict JSON constant {name}")

    return json.loads(text, parse_constant=bad)


# --- closed forms -----------------------------------------------------------------------------


@pytest.mark.parametrize(("gains", "pm", "wc", "dm"), [
    ((2.0, 1.0), 38.7, 1.60, 0.42),
    ((9.0, 6.0), 76.3, 6.17, 0.216),
])
def test_continuous_margins_of_the_paper_gains(gains, pm, wc, dm):
    m = loop_margins(*gains)
    cf = closed_form(*gains)
    assert m.phase_margin_deg == pytest.approx(pm, abs=0.05)
    assert m.crossover_rad_s == pytest.approx(wc, abs=0.005)
    assert m.delay_margin_s == pytest.approx(dm, abs=0.0005 if dm < 0.3 else 0.005)
    # python-control's stability_margins against the closed form
    assert m.phase_margin_deg == pytest.approx(cf["phase_margin_deg"], rel=1e-8)
    assert m.crossover_rad_s == pytest.approx(cf["crossover_rad_s"], rel=1e-8)
    assert m.delay_margin_s == pytest.approx(cf["delay_margin_s"], rel=1e-8)
    assert m.peak_sensitivity == pytest.approx(cf["peak_sensitivity"], rel=1e-4)
    assert m.stable


def test_closed_form_agrees_with_sympy():
    sp = pytest.importorskip("sympy")
    w, r0, r1 = sp.symbols("omega rho0 rho1", positive=True)
    L = (r1 * sp.I * w + r0) / (sp.I * w) ** 2
    mag2 = sp.simplify(L * sp.conjugate(L))
    for g0, g1 in PAPER_GAINS:
        roots = sp.solve(sp.Eq(mag2.subs({r0: g0, r1: g1}), 1), w)
        (wc,) = [float(r) for r in roots]
        phase = float(sp.arg(L.subs({r0: g0, r1: g1, w: wc})))
        pm = math.degrees(phase + math.pi)  # phase is -180 deg + atan2(rho1 w, rho0)
        cf = closed_form(g0, g1)
        assert cf["crossover_rad_s"] == pytest.approx(wc, rel=1e-12)
        assert cf["phase_margin_deg"] == pytest.approx(pm, rel=1e-10)
        assert cf["delay_margin_s"] == pytest.approx(math.radians(pm) / wc, rel=1e-10)


def test_continuous_gain_margin_is_infinite_and_the_lower_one_zero():
    doc = loop_margins(2.0, 1.0).to_json()
    assert doc["gain_margin_db"] is None
    assert doc["notes"]["gain_margin_db"].startswith("infinite: the phase never crosses -180")
    assert doc["lower_gain_margin"] == 0.0
    assert "any smaller gain" in doc["notes"]["lower_gain_margin"]
    # and indeed: every positive gain factor leaves s^2 + k rho1 s + k rho0 Hurwitz
    L = loop(2.0, 1.0)
    for k in (1e-3, 0.1, 10.0, 1e4):
        assert np.all(ct.feedback(k * L, 1).poles().real < 0)


@pytest.mark.parametrize(("gains", "dt", "delay"), [
    ((2.0, 1.0), None, 0.0), ((9.0, 6.0), None, 0.0), ((2.0, 1.0), 0.01, 0.0),
    ((9.0, 6.0), 0.01, 0.02), ((3.0, 2.0), 0.001, 0.0), ((8.0, 5.0), 0.05, 0.1),
])
def test_margins_agree_with_python_controls_stability_margins(gains, dt, delay):
    L = loop(*gains, dt, delay)
    m = margins(L)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # its fallback from the polynomial method warns
        gm, pm, sm, _wpc, wgc, _ = ct.stability_margins(L)
    assert m.phase_margin_deg == pytest.approx(pm, rel=1e-5)
    assert m.crossover_rad_s == pytest.approx(wgc, rel=1e-5)
    if math.isfinite(sm):
        assert m.peak_sensitivity == pytest.approx(1.0 / sm, rel=5e-3)
    else:  # min |1 + L| reached at infinite frequency: |S| <= 1 everywhere
        assert m.peak_sensitivity <= 1.0 + 1e-6
    if math.isfinite(gm) and gm > 1:
        assert m.gain_margin == pytest.approx(gm, rel=1e-5)


def test_sensitivities_sum_to_one_and_match_the_error_dynamics():
    L = loop(9.0, 6.0)
    S, T = sensitivities(L)
    w = np.logspace(-2, 2, 50)
    np.testing.assert_allclose(S(1j * w) + T(1j * w), 1.0, atol=1e-12)
    # S = s^2 / (s^2 + rho1 s + rho0): the closed loop's poles are those of eq. (29)
    np.testing.assert_allclose(sorted(S.poles(), key=np.imag), sorted(np.roots([1, 6, 9]),
                               key=np.imag), atol=1e-6)


@pytest.mark.parametrize("dt", [None, 0.01, 0.05])
@pytest.mark.parametrize("gains", PAPER_GAINS[:2])
def test_disk_margin_matches_python_control(gains, dt):
    L = loop(*gains, dt)
    m = margins(L)
    w = np.logspace(-2, math.log10(math.pi / dt if dt else 1e3), 4000)
    dm, dgm, dpm = ct.disk_margins(L, w)
    assert m.disk_margin == pytest.approx(dm, rel=2e-3)
    assert m.disk_gain_margin_db == pytest.approx(dgm, rel=5e-3)
    assert m.disk_phase_margin_deg == pytest.approx(dpm, rel=2e-3)
    # the disk guarantees less than the one-at-a-time phase margin
    assert m.disk_phase_margin_deg <= m.phase_margin_deg + 1e-9


# --- sampled loops ----------------------------------------------------------------------------


@pytest.mark.parametrize("gains", PAPER_GAINS)
def test_sampled_margins_converge_to_the_continuous_ones(gains):
    cont = loop_margins(*gains)
    errors = []
    for dt in (1e-2, 1e-3, 1e-4):
        m = loop_margins(*gains, dt)
        assert m.stable
        # the hold lags by half a sample: PM falls by wc dt / 2 to first order
        lag = math.degrees(cont.crossover_rad_s * dt / 2)
        assert cont.phase_margin_deg - m.phase_margin_deg == pytest.approx(lag, rel=0.05)
        errors.append([abs(m.phase_margin_deg - cont.phase_margin_deg),
                       abs(m.delay_margin_s - cont.delay_margin_s),
                       abs(m.crossover_rad_s - cont.crossover_rad_s),
                       abs(m.peak_sensitivity - cont.peak_sensitivity),
                       abs(m.disk_margin - cont.disk_margin)])
    errors = np.array(errors)
    # first order in dt: ten times smaller per decade for PM and DM
    ratios = errors[:-1, :2] / errors[1:, :2]
    assert np.all((ratios > 8) & (ratios < 12)), ratios
    assert errors[-1, 0] < 0.02 and errors[-1, 1] < 1e-4 and errors[-1, 2] < 1e-3
    assert errors[-1, 3] < 2e-3 and errors[-1, 4] < 2e-3


@pytest.mark.parametrize("gains", PAPER_GAINS[:2])
def test_sampled_gain_margin_at_nyquist_is_two_over_rho1_dt(gains):
    # L(z=-1) = -rho1 dt / 2 for the held double integrator: the locus ends on the real axis
    for dt in (0.01, 0.05):
        m = loop_margins(*gains, dt)
        assert m.gain_margin == pytest.approx(2.0 / (gains[1] * dt), rel=1e-9)
        assert m.phase_crossover_rad_s == pytest.approx(math.pi / dt)


def test_an_exact_delay_lowers_the_delay_margin_by_itself():
    for g in PAPER_GAINS:
        free = loop_margins(*g, 0.01)
        delayed = loop_margins(*g, 0.01, 0.02)
        assert delayed.crossover_rad_s == pytest.approx(free.crossover_rad_s, rel=1e-6)
        assert delayed.delay_margin_s == pytest.approx(free.delay_margin_s - 0.02, abs=1e-6)
        assert "exact discrete delay of 2 samples" in delayed.notes["delay"]
    pade = loop_margins(9.0, 6.0, None, 0.1)
    assert "Pade" in pade.notes["delay"]
    assert pade.delay_margin_s == pytest.approx(closed_form(9.0, 6.0)["delay_margin_s"] - 0.1,
                                                abs=1e-3)


@pytest.mark.parametrize("gains", PAPER_GAINS)
def test_whole_step_delay_limit_agrees_with_limits_error_loop(gains):
    dt = 0.01
    d = delay_limit_steps(*gains, dt)
    assert limits.error_loop_radius(*gains, dt, "dynamic", d) < 1.0
    assert limits.error_loop_radius(*gains, dt, "dynamic", d + 1) >= 1.0
    # the delay margin read as a continuous delay brackets the whole-step limit
    dm = loop_margins(*gains, dt).delay_margin_s
    assert d * dt <= dm + dt and (d + 1) * dt >= dm - dt


def test_lateral_loop_has_the_routh_lower_gain_margin():
    # bw (s^2 + rho1 s + rho0) / s^3: s^3 + k bw s^2 + k bw rho1 s + k bw rho0 is Hurwitz iff
    # k > rho0 / (bw rho1)
    for (g0, g1), bw in ((PAPER_GAINS[0], 20.0), (PAPER_GAINS[1], 20.0), (PAPER_GAINS[1], 5.0)):
        m = loop_margins(g0, g1, bandwidth=bw)
        assert m.lower_gain_margin == pytest.approx(g0 / (bw * g1), rel=1e-6)
        assert m.stable
        # its delay margin is about the turn-rate loop's (pi/2) / bw, less
        assert m.delay_margin_s < (math.pi / 2) / bw


def test_predicted_limit_names_the_loop_that_fails_first():
    g = FlatGains.from_pairs((2.0, 1.0), (9.0, 6.0))
    p = predicted_delay_limit(g, 0.01, 20.0, "leader")
    assert p.flat_steps == 21 and p.limiting == "y lateral"
    assert p.actuated_steps == delay_limit_steps(9.0, 6.0, 0.01, bandwidth=20.0) < p.flat_steps
    q = predicted_delay_limit(g, 0.01, None, "leader").to_json()
    assert q["predicted_delay_limit_actuated_s"] is None
    assert "computed torque only" in q["delay_notes"]["predicted_delay_limit_actuated_s"]


# --- design, disturbances, gain errors --------------------------------------------------------


@pytest.mark.parametrize("pm", [30.0, 45.0, 60.0, 75.0])
@pytest.mark.parametrize("wc", [0.5, 2.0, 10.0])
def test_design_by_margins_gives_back_the_wanted_margins(pm, wc):
    rho0, rho1 = design_gains(pm, wc)
    m = loop_margins(rho0, rho1)
    assert m.phase_margin_deg == pytest.approx(pm, rel=1e-8)
    assert m.crossover_rad_s == pytest.approx(wc, rel=1e-8)
    r0, r1 = design_gains(pm, delay_margin_s=m.delay_margin_s)
    assert (r0, r1) == pytest.approx((rho0, rho1), rel=1e-10)


def test_design_gains_rejects_bad_requests():
    with pytest.raises(ValueError, match="phase_margin_deg"):
        design_gains(95.0, 1.0)
    with pytest.raises(ValueError, match="exactly one"):
        design_gains(60.0)
    with pytest.raises(ValueError, match="crossover_rad_s"):
        design_gains(60.0, -1.0)


def test_constant_disturbance_leaves_d_over_rho0_and_a_ramp_grows():
    rho0, rho1, d, r = 9.0, 6.0, 0.3, 0.05
    err = disturbance_errors(rho0, rho1, d, r)
    assert err["constant_error_m"] == pytest.approx(d / rho0)
    # e'' + rho1 e' + rho0 e = d + r t, from rest
    sys = ct.tf([1.0], [1.0, rho1, rho0])
    t = np.linspace(0, 20, 4001)
    e = ct.forced_response(sys, t, d + r * t).outputs
    assert e[-1] == pytest.approx(d / rho0 + err["ramp_error_rate_m_s"] * t[-1]
                                  + err["ramp_error_offset_m"], rel=1e-4)
    assert e[-1] > e[len(t) // 2] > 0  # growing: not asymptotically stable to this input


def test_radius_error_range_from_the_gain_margins():
    m = loop_margins(9.0, 6.0, 0.01, 0.02)
    lo, hi = radius_error_range(m)
    assert lo == pytest.approx(1.0 / m.gain_margin - 1.0) and -1.0 < lo < -0.8
    assert hi == math.inf
    assert radius_error_range(loop_margins(9.0, 6.0)) == (-1.0, math.inf)


def test_an_unstable_sampled_loop_says_so():
    m = loop_margins(9.0, 6.0, 0.4)  # 2 / (rho1 dt) < 1: unstable at the Nyquist frequency
    assert not m.stable and "unstable" in m.to_json()["notes"]["stable"]
    assert delay_limit_steps(9.0, 6.0, 0.4) == -1
    assert loop_margins(9.0, 6.0, 0.1).stable


def test_bad_gains_are_refused_with_the_name():
    with pytest.raises(ValueError, match="rho1"):
        loop(2.0, -1.0)
    with pytest.raises(ValueError, match="dt"):
        loop(2.0, 1.0, dt=0.0)


# --- the paper's formation: predicted against simulated delay limits --------------------------


@pytest.fixture(scope="module")
def paper_doc():
    with np.errstate(all="ignore"):
        return scenario_margins(load_scenario(PAPER))


def test_simulated_delay_limit_is_reported_next_to_the_prediction(paper_doc):
    robots = paper_doc["robots"]
    assert [r["name"] for r in robots] == ["leader", "follower1", "follower2"]
    for r in robots:
        sim, flat, act = (r["simulated_delay_limit_s"], r["predicted_delay_limit_s"],
                          r["predicted_delay_limit_actuated_s"])
        assert sim is not None and flat is not None and act is not None
        assert r["ratio"] == pytest.approx(sim / flat)
        assert r["ratio_actuated"] == pytest.approx(sim / act)
        # The computed-torque turn-rate loop (20 rad/s) fails long before the flat loops:
        # the flat prediction overstates the delay the robot takes by a factor of 3 or more.
        assert r["ratio"] < 0.5
        assert "lateral" in r["limiting_loop"]
        # With the lateral channel modelled the prediction holds within a step or so of the
        # 5-6 step limits: the band allows +-1 sample of the whole-sample search (<= 20 %) and
        # the nonlinear heading coupling, which only lowers the simulated limit.
        assert 0.75 <= r["ratio_actuated"] <= 1.25
    assert "kinematic" in paper_doc["notes"]["plant"]


def test_the_document_is_strict_json_with_the_contract(paper_doc):
    text = json.dumps(paper_doc, allow_nan=False)
    doc = strict_loads(text)
    keys = {"output", "gain_margin_db", "phase_margin_deg", "delay_margin_s", "crossover_rad_s",
            "peak_sensitivity", "disk_margin", "sampled"}
    for r in doc["robots"]:
        assert {"name", "outputs", "simulated_delay_limit_s"} <= set(r)
        assert [o["output"] for o in r["outputs"]] == ["x", "y"]
        for o in r["outputs"]:
            assert keys <= set(o)
            assert keys - {"output", "sampled"} <= set(o["sampled"])
            assert o["gain_margin_db"] is None and "infinite" in o["notes"]["gain_margin_db"]
            assert o["sampled"]["gain_margin_db"] > 20.0  # finite once sampled
            assert o["sampled"]["dt"] == 0.01
    print(format_margins(paper_doc))


# --- the command ------------------------------------------------------------------------------


def test_margins_json_without_simulation(capsys):
    rc, out, err = run(capsys, "margins", PAPER, "--json", "--no-simulate")
    assert rc == 0 and "Traceback" not in err
    doc = strict_loads(out)
    lead = doc["robots"][0]
    x, y = lead["outputs"]
    assert round(x["phase_margin_deg"], 1) == 38.7 and round(x["crossover_rad_s"], 2) == 1.60
    assert round(y["phase_margin_deg"], 1) == 76.3 and round(y["delay_margin_s"], 3) == 0.216
    assert lead["simulated_delay_limit_s"] is None
    assert "not simulated" in lead["delay_notes"]["simulated_delay_limit_s"]


def test_margins_with_the_scenario_delay(capsys):
    rc, out, _ = run(capsys, "margins", MONTE_CARLO, "--json", "--no-simulate")
    assert rc == 0
    doc = strict_loads(out)
    assert doc["scenario"]["delay_s"] == 0.02 and doc["scenario"]["actuation"] == "wheel_pi"
    assert "integral" in doc["notes"] and "plant" not in doc["notes"]
    for r in doc["robots"]:
        assert r["predicted_delay_limit_actuated_s"] is None  # no wheel-PI model
        for o in r["outputs"]:
            assert o["sampled"]["delay_s"] == 0.02
            assert o["sampled"]["stable"] and o["sampled"]["notes"]["delay"].startswith("exact")
            assert o["sampled"]["delay_margin_s"] < o["delay_margin_s"] - 0.02
            assert "sampled_lateral" not in o


def test_margins_human_table(capsys):
    rc, out, err = run(capsys, "margins", PAPER, "--no-simulate")
    assert rc == 0 and err == ""
    assert "leader" in out and "38.7" in out and "76.3" in out and "0.216" in out
    assert "follower2" in out and "limiting loop" in out


def _one_line_error(err, *must):
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("flatlab: error: ") and "Traceback" not in err
    for text in must:
        assert text in lines[0], (text, lines[0])


@pytest.mark.parametrize(("text", "must"), [
    (None, ["cannot read scenario file", "no such file"]),
    (ONE_FOLLOWER.replace("start = [0.0, 0.0]", "start = [0.0, 0.0] oops"), ["malformed TOML"]),
    (ONE_FOLLOWER.replace("x = [2.0, 1.0]", "x = [2.0, -1.0]"), ["leader.gains.x", "unstable"]),
    (ONE_FOLLOWER.replace("x = [2.0, 1.0]", "x = [2.0, 0.0]"), ["leader.gains.x"]),
    (ONE_FOLLOWER.replace("duration = 15.0", 'duration = "15"'), ["duration"]),
], ids=["missing", "malformed", "unstable gains", "marginal gains", "wrong type"])
def test_margins_bad_input_exits_2_with_one_line(capsys, tmp_path, text, must):
    path = tmp_path / ("nope.toml" if text is None else "bad.toml")
    if text is not None:
        path.write_text(text)
    for extra in ([], ["--json"]):
        rc, out, err = run(capsys, "margins", path, *extra)
        assert rc == 2 and out == ""
        _one_line_error(err, str(path), *must)
