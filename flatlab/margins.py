"""Frequency-domain robustness of the flat tracking loop: margins, sensitivities, delay limits.

The flatness law (eqs. 25-29) makes every flat output's error a double
integrator under PD feedback. Broken at the plant input, each output's loop is

    L(s) = (rho1 s + rho0) / s^2

and the closed loop ``1 / (1 + L)`` has the characteristic polynomial
``s^2 + rho1 s + rho0`` of eq. (29). This module gives, per flat output:

* the loop ``L``, the sensitivity ``S = 1 / (1 + L)`` and the complementary
  sensitivity ``T = L / (1 + L)`` as python-control systems, in continuous time
  or sampled with a zero-order hold at ``dt`` (:func:`loop`). An actuation
  delay is an **exact** discrete delay ``z^-d`` of ``d = round(delay / dt)``
  samples in the sampled loop; the continuous loop takes a delay only as a
  Pade approximation (``pade_order``, said so in :attr:`Margins.notes`).
* gain, phase and delay margins, the gain crossover, the peak sensitivity
  ``Ms`` and the balanced disk margin (:func:`margins`, as python-control's
  ``stability_margins`` and ``disk_margins`` define them), with ``None`` and a reason
  where a margin is infinite or undefined (:meth:`Margins.to_json`).
* closed forms for the continuous loop (:func:`closed_form`): with
  ``|L(j wc)| = 1``, ``wc^4 = rho1^2 wc^2 + rho0^2``, the phase margin is
  ``atan2(rho1 wc, rho0)`` and the delay margin ``PM / wc``; the upper gain
  margin is infinite (the phase stays above -180 deg) and the lower one is 0
  (any positive gain factor keeps ``s^2 + k rho1 s + k rho0`` Hurwitz).
* the inverse problem (:func:`design_gains`): ``rho0 = wc^2 cos(PM)``,
  ``rho1 = wc sin(PM)`` give phase margin ``PM`` at crossover ``wc``.
* the steady error under a constant or ramp acceleration disturbance
  (:func:`disturbance_errors`): ``d / rho0`` and a ramp that grows without
  bound, which is why the error dynamics are not asymptotically stable "for
  every disturbance".

The actuated loop
-----------------
On the torque-driven plant with computed torque the along-heading component of
the flat input acts directly (``v' = u_bar``) but the lateral one goes through
the turn-rate loop ``omega' = bw (omega_cmd - omega)``, itself delayed. The
lateral channel's loop, broken at the actuator input, is then

    L_lat(s) = bw (s^2 + rho1 s + rho0) / s^3

(:func:`loop` with ``bandwidth=bw``; sampled exactly with the hold and delay
of the simulator). It is what limits the delay the simulated robot takes
(:func:`predicted_delay_limit`), checked against the simulated loop by an
integer search over the delay in :func:`simulated_delay_limit`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import control as ct
import numpy as np

from .params import check_finite, check_nonnegative, check_positive

__all__ = [
    "PADE_ORDER",
    "MAX_DELAY_STEPS",
    "Margins",
    "DelayLimit",
    "loop",
    "sensitivities",
    "margins",
    "loop_margins",
    "closed_form",
    "design_gains",
    "delay_limit_steps",
    "disturbance_errors",
    "radius_error_range",
    "predicted_delay_limit",
    "simulated_delay_limit",
    "scenario_margins",
    "format_margins",
    "design_tradeoff",
]

#: Order of the Pade approximation of a delay in the continuous loop.
PADE_ORDER = 5
#: Longest delay line (samples) searched by :func:`delay_limit_steps`.
MAX_DELAY_STEPS = 400

_INF_GM = "infinite: the phase never crosses -180 deg"
_DC = 1e-3  # phase crossings below this fraction of the crossover: the double integrator's DC


def _gain_pair(rho0, rho1) -> tuple[float, float]:
    r0 = check_positive("rho0", rho0)
    r1 = check_positive("rho1", rho1)
    return r0, r1


def _chain(dt: float | None, lateral: bool) -> ct.StateSpace:
    """The integrator chain from the loop's input: ``[e, e']`` or ``[e, e', a_lat]``."""
    n = 3 if lateral else 2
    A = np.eye(n, k=1)
    B = np.zeros((n, 1))
    B[-1, 0] = 1.0
    sys = ct.ss(A, B, np.eye(n), np.zeros((n, 1)))
    return sys if dt is None else ct.sample_system(sys, dt, method="zoh")


def loop(
    rho0: float,
    rho1: float,
    dt: float | None = None,
    delay: float = 0.0,
    *,
    bandwidth: float | None = None,
    pade_order: int = PADE_ORDER,
    name: str = "L",
) -> ct.TransferFunction:
    """The loop transfer function of one flat output's error loop, broken at the input.

    Parameters
    ----------
    rho0, rho1 : float
        Gains of ``e'' + rho1 e' + rho0 e = 0`` (1/s^2, 1/s), > 0.
    dt : float, optional
        Sampling period, s: the loop is sampled with a zero-order hold
        (python-control's ``sample_system(..., method="zoh")``). ``None``:
        continuous time.
    delay : float
        Actuation delay, s, >= 0. Sampled loop: an exact ``z^-d`` with
        ``d = round(delay / dt)``. Continuous loop: a Pade approximation of
        order ``pade_order``.
    bandwidth : float, optional
        Turn-rate loop bandwidth ``bw`` (rad/s) of computed torque: the lateral
        channel's loop ``bw (s^2 + rho1 s + rho0) / s^3``. ``None``: the flat loop
        ``(rho1 s + rho0) / s^2``.
    pade_order : int
        Order of the Pade approximation (continuous loop with a delay only).
    name : str
        Name of the python-control system.

    Returns
    -------
    control.TransferFunction
        ``L(s)`` or ``L(z)`` (``dt`` set).
    """
    r0, r1 = _gain_pair(rho0, rho1)
    tau = check_nonnegative("delay", delay)
    if dt is not None:
        check_positive("dt", dt)
    lateral = bandwidth is not None
    P = _chain(dt, lateral)
    K = np.array([[r0, r1]]) if not lateral else check_positive("bandwidth", bandwidth) * np.array(
        [[r0, r1, 1.0]])
    sys = ct.ss(P.A, P.B, K @ P.C, np.zeros((1, 1)), P.dt)
    L = ct.tf(sys)
    if tau > 0:
        if dt is None:
            num, den = ct.pade(tau, int(pade_order))
            L = L * ct.tf(num, den)
        else:
            d = int(round(tau / dt))
            if d:
                L = L * ct.tf([1.0], [1.0] + [0.0] * d, dt)
    return ct.tf(L.num, L.den, L.dt, name=name)


def sensitivities(L: ct.TransferFunction) -> tuple[ct.TransferFunction, ct.TransferFunction]:
    """Sensitivity ``S = 1 / (1 + L)`` and complementary sensitivity ``T = L / (1 + L)``.

    Parameters
    ----------
    L : control.TransferFunction
        A SISO loop transfer function (continuous or discrete).

    Returns
    -------
    S, T : control.TransferFunction
        Of the same time base as ``L``; ``S + T = 1``.
    """
    one = ct.tf([1.0], [1.0], L.dt)
    S = ct.feedback(one, L)
    T = ct.feedback(L, one)
    return ct.tf(S.num, S.den, L.dt, name="S"), ct.tf(T.num, T.den, L.dt, name="T")


def _db(x: float) -> float:
    return 20.0 * math.log10(x) if x > 0 else -math.inf


@dataclass(frozen=True)
class Margins:
    """Stability margins of one loop (``inf`` or ``nan`` where infinite or undefined).

    Parameters
    ----------
    gain_margin : float
        Upper gain margin (factor > 1; ``inf`` if the phase never crosses -180 deg
        where ``|L| < 1``).
    lower_gain_margin : float
        Lower gain margin (factor in [0, 1)): the loop stays stable down to this
        gain factor; 0 for the double integrator (any reduction is tolerated).
    phase_crossover_rad_s : float
        Frequency of the upper gain margin, rad/s (``nan`` if none).
    phase_margin_deg : float
        Smallest phase margin over the gain crossovers, deg.
    crossover_rad_s : float
        Gain crossover ``|L| = 1`` of that phase margin, rad/s.
    delay_margin_s : float
        Smallest ``PM_i / w_i`` over the crossovers, s: the extra input delay
        that destabilises the loop (in a sampled loop, read as a continuous
        delay added to the held input).
    peak_sensitivity : float
        ``Ms = max |S|``.
    peak_complementary : float
        ``Mt = max |T|``.
    disk_margin : float
        Balanced disk margin ``alpha = 2 / max |S - T| = 1 / max |S - 1/2|``.
    disk_gain_margin_db, disk_phase_margin_deg : float
        Gain and phase variations the disk margin guarantees (simultaneous).
    stable : bool
        Whether the closed loop ``1 / (1 + L)`` is stable (the margins mean
        nothing otherwise).
    dt : float or None
        Sampling period of the loop, s (``None``: continuous).
    delay : float
        Delay inside the loop, s.
    notes : dict of str to str
        Reasons for margins that are infinite or undefined, and how the delay
        was modelled.
    """

    gain_margin: float
    lower_gain_margin: float
    phase_crossover_rad_s: float
    phase_margin_deg: float
    crossover_rad_s: float
    delay_margin_s: float
    peak_sensitivity: float
    peak_complementary: float
    disk_margin: float
    disk_gain_margin_db: float
    disk_phase_margin_deg: float
    stable: bool
    dt: float | None = None
    delay: float = 0.0
    notes: dict[str, str] = field(default_factory=dict)

    @property
    def gain_margin_db(self) -> float:
        """The upper gain margin in dB (``inf`` if infinite)."""
        return _db(self.gain_margin) if math.isfinite(self.gain_margin) else math.inf

    def to_json(self) -> dict:
        """The margins as strict JSON: ``None`` and a reason in ``"notes"`` where not finite.

        Returns
        -------
        dict
            ``gain_margin_db``, ``lower_gain_margin``, ``phase_margin_deg``,
            ``delay_margin_s``, ``crossover_rad_s``, ``phase_crossover_rad_s``,
            ``peak_sensitivity``, ``peak_complementary``, ``disk_margin``,
            ``disk_gain_margin_db``, ``disk_phase_margin_deg``, ``stable``,
            ``dt``, ``delay_s`` and ``notes`` (key -> reason).
        """
        notes = dict(self.notes)
        out = {}
        for key in ("gain_margin_db", "lower_gain_margin", "phase_margin_deg", "delay_margin_s",
                    "crossover_rad_s", "phase_crossover_rad_s", "peak_sensitivity",
                    "peak_complementary", "disk_margin", "disk_gain_margin_db",
                    "disk_phase_margin_deg"):
            v = float(getattr(self, key))
            if math.isfinite(v):
                out[key] = v
            else:
                out[key] = None
                notes.setdefault(key, "infinite" if v == math.inf else "undefined")
        out["stable"] = bool(self.stable)
        out["dt"] = self.dt
        out["delay_s"] = float(self.delay)
        out["notes"] = notes
        return out


def _frequency_grid(L: ct.TransferFunction, n: int = 4000) -> np.ndarray:
    """Log-spaced frequencies covering the loop's dynamics (up to Nyquist when sampled)."""
    poles_zeros = np.abs(np.concatenate([L.poles(), L.zeros()]))
    if L.dt:
        poles_zeros = np.abs(np.log(poles_zeros[poles_zeros > 0].astype(complex))) / L.dt
    scale = poles_zeros[poles_zeros > 1e-9]
    lo = 1e-3 * (scale.min() if scale.size else 1.0)
    hi = 1e3 * (scale.max() if scale.size else 1.0)
    if L.dt:
        hi = math.pi / L.dt
        lo = min(lo, 1e-3 * hi)
    return np.logspace(math.log10(lo), math.log10(hi), n)


def _response(L: ct.TransferFunction, w: np.ndarray) -> np.ndarray:
    """``L(j w)`` or ``L(exp(j w dt))`` by polynomial evaluation (fast on long grids)."""
    x = np.exp(1j * w * L.dt) if L.dt else 1j * w
    num, den = np.asarray(L.num[0][0], float), np.asarray(L.den[0][0], float)
    with np.errstate(all="ignore"):
        return np.polyval(num, x) / np.polyval(den, x)


def _disk(S: np.ndarray) -> tuple[float, float, float]:
    """Balanced (skew 0) disk margin and its gain (dB) and phase (deg) variations.

    ``alpha = 1 / max |S - 1/2|`` (``S - 1/2 = (S - T) / 2``), the definition of
    python-control's ``disk_margins(L, omega, skew=0)``; the gain range is
    ``[(1 - alpha/2) / (1 + alpha/2), (1 + alpha/2) / (1 - alpha/2)]`` and the
    phase ``+-2 atan(alpha / 2)``.
    """
    with np.errstate(all="ignore"):
        peak = float(np.max(np.abs(S - 0.5)))
    alpha = 1.0 / peak if peak > 0 else math.inf
    half = alpha / 2.0
    dgm = _db((1 + half) / (1 - half)) if half < 1 else math.inf
    dpm = math.degrees(2.0 * math.atan(half)) if math.isfinite(half) else 180.0
    return alpha, dgm, dpm


def _crossings(L: ct.TransferFunction):
    """Gain crossovers with their phase margins, phase crossovers with their gain margins.

    Sign changes of ``log |L|`` and of ``Im L`` (where ``Re L < 0``) on a dense grid
    (log-spaced, plus linear up to the Nyquist frequency of a sampled loop, fine
    enough for the phase of a long delay line), refined by Brent's method on the
    polynomial response. A sampled loop's Nyquist frequency, where the locus ends on
    the real axis, counts as a phase crossover when ``L`` is negative there.
    """
    from scipy.optimize import brentq

    w = _frequency_grid(L, 8000)
    if L.dt:
        order = len(L.den[0][0])
        w = np.union1d(w, np.linspace(w[0], math.pi / L.dt, 40 * order + 2000))

    num, den = np.asarray(L.num[0][0], float), np.asarray(L.den[0][0], float)
    dt = L.dt

    def resp(x):  # scalar Horner: far cheaper than numpy calls inside Brent's loop
        z = complex(math.cos(x * dt), math.sin(x * dt)) if dt else complex(0.0, x)
        n = d = 0j
        for c in num:
            n = n * z + c
        for c in den:
            d = d * z + c
        return n / d

    Lw = _response(L, w)
    with np.errstate(all="ignore"):
        logmag = np.log(np.abs(Lw))
    wgc, pm = [], []
    for k in np.flatnonzero(np.sign(logmag[:-1]) * np.sign(logmag[1:]) < 0):
        if math.log(abs(resp(w[k]))) * math.log(abs(resp(w[k + 1]))) > 0:
            continue  # a sign change of rounding only
        x = brentq(lambda v: math.log(abs(resp(v))), w[k], w[k + 1], xtol=1e-14, rtol=1e-13)
        wgc.append(x)
        pm.append((math.degrees(np.angle(resp(x))) + 360.0) % 360.0 - 180.0)
    wpc, gm = [], []
    im = Lw.imag
    ref = min(wgc) if wgc else 1.0  # below _DC * ref: the -180 deg (or -270 deg) of DC
    flips = ((np.sign(im[:-1]) * np.sign(im[1:]) < 0) & ((Lw.real[:-1] < 0) | (Lw.real[1:] < 0))
             & (w[1:] > _DC * ref))
    for k in np.flatnonzero(flips):
        if resp(w[k]).imag * resp(w[k + 1]).imag > 0:
            continue
        x = brentq(lambda v: resp(v).imag, w[k], w[k + 1], xtol=1e-14, rtol=1e-13)
        val = resp(x)
        if val.real < 0:
            wpc.append(x)
            gm.append(1.0 / abs(val))
    if L.dt:  # the Nyquist frequency: L is real there
        wn = math.pi / L.dt
        ln = resp(wn)
        if ln.real < 0 and not any(abs(x - wn) < 1e-9 * wn for x in wpc):
            wpc.append(wn)
            gm.append(1.0 / abs(ln))
    return np.array(wgc), np.array(pm), np.array(wpc), np.array(gm)


def _closed_loop_stable(L: ct.TransferFunction) -> bool:
    poles = ct.feedback(L, 1).poles()
    if L.dt:
        return bool(np.all(np.abs(poles) < 1.0 - 1e-12))
    return bool(np.all(poles.real < 0))


def margins(L: ct.TransferFunction, *, omega: Sequence[float] | None = None) -> Margins:
    """Gain, phase, delay and disk margins and sensitivity peaks of a SISO loop.

    The definitions are python-control's ``stability_margins`` (all crossings,
    the smallest margins) and ``disk_margins`` (balanced, skew 0), checked
    against them in the tests. The crossings are found here, on the loop's
    polynomial response: python-control's polynomial method loses the sampled
    loop's crossover for ``dt`` below about 1e-4 s (its coefficients cancel)
    and misses the Nyquist frequency, where the sampled locus ends on the real
    axis. Phase crossings below a thousandth of the crossover are the double
    integrator's -180 deg at DC, not margins, and are left out.

    Parameters
    ----------
    L : control.TransferFunction
        The loop (e.g. :func:`loop`).
    omega : sequence of float, optional
        Frequencies (rad/s) for the sensitivity peaks and the disk margin;
        default 4000 log-spaced points over the loop's dynamics (up to the
        Nyquist frequency for a sampled loop).

    Returns
    -------
    Margins
    """
    notes = {}
    w = _frequency_grid(L) if omega is None else np.asarray(omega, dtype=float)
    wgc, pm, wpc, gm = _crossings(L)
    if wgc.size:
        dms = np.where(pm > 0, np.radians(pm) / wgc, 0.0)
        i = int(np.argmin(pm))
        pm_deg, wc = float(pm[i]), float(wgc[i])
        delay_margin = float(np.min(dms))
    else:
        pm_deg, wc, delay_margin = math.inf, math.nan, math.inf
        notes["phase_margin_deg"] = "infinite: |L| never crosses 1"
        notes["crossover_rad_s"] = "undefined: |L| never crosses 1"
        notes["delay_margin_s"] = "infinite: |L| never crosses 1"
    ref = wc if math.isfinite(wc) else 1.0
    keep = wpc > _DC * ref
    gm, wpc = list(gm[keep]), list(wpc[keep])
    upper = [(g, x) for g, x in zip(gm, wpc, strict=True) if g > 1.0]
    lower = [g for g in gm if g < 1.0]
    if upper:
        gmax, wpcx = min(upper)
    else:
        gmax, wpcx = math.inf, math.nan
        notes["gain_margin_db"] = _INF_GM
        notes["phase_crossover_rad_s"] = "undefined: " + _INF_GM[len("infinite: "):]
    glow = max(lower) if lower else 0.0
    if not lower:
        notes["lower_gain_margin"] = ("0: any smaller gain keeps the loop stable (the phase "
                                      "reaches -180 deg only at DC)")
    x = np.exp(1j * w * L.dt) if L.dt else 1j * w
    nw = np.polyval(np.asarray(L.num[0][0], float), x)
    dw = np.polyval(np.asarray(L.den[0][0], float), x)
    S, T = dw / (dw + nw), nw / (dw + nw)  # no 0/0 at the loop's poles
    ms, mt = float(np.max(np.abs(S))), float(np.max(np.abs(T)))
    alpha, dgm, dpm = _disk(S)
    stable = _closed_loop_stable(L)
    if not stable:
        notes["stable"] = ("the closed loop is unstable (poles outside the unit circle or in the "
                           "right half-plane): the margins describe no stable loop")
    return Margins(
        gain_margin=float(gmax), lower_gain_margin=float(glow),
        phase_crossover_rad_s=float(wpcx), phase_margin_deg=pm_deg, crossover_rad_s=wc,
        delay_margin_s=float(delay_margin), peak_sensitivity=ms, peak_complementary=mt,
        disk_margin=float(alpha), disk_gain_margin_db=float(dgm),
        disk_phase_margin_deg=float(dpm),
        stable=stable, dt=float(L.dt) if L.dt else None, notes=notes,
    )


def loop_margins(
    rho0: float,
    rho1: float,
    dt: float | None = None,
    delay: float = 0.0,
    *,
    bandwidth: float | None = None,
    pade_order: int = PADE_ORDER,
) -> Margins:
    """:func:`margins` of :func:`loop` ``(rho0, rho1, dt, delay, bandwidth)``.

    Parameters
    ----------
    rho0, rho1 : float
        Gains of the error dynamics (1/s^2, 1/s), > 0.
    dt : float, optional
        Sampling period, s (``None``: continuous).
    delay : float
        Actuation delay, s (exact ``z^-d`` when sampled, Pade when continuous).
    bandwidth : float, optional
        Turn-rate loop bandwidth, rad/s: the lateral channel's loop.
    pade_order : int
        Order of the Pade approximation of a continuous delay.

    Returns
    -------
    Margins
        With ``delay`` and the delay's model in ``notes["delay"]``.
    """
    L = loop(rho0, rho1, dt, delay, bandwidth=bandwidth, pade_order=pade_order)
    m = margins(L)
    notes = dict(m.notes)
    if dt is None:
        notes["delay"] = (f"Pade approximation of order {pade_order} of {delay:g} s" if delay
                          else "none (continuous loop)")
    else:
        d = int(round(delay / dt))
        notes["delay"] = (f"exact discrete delay of {d} samples (z^-{d}); zero-order hold at "
                          f"dt = {dt:g} s")
    return replace(m, delay=float(delay if dt is None else round(delay / dt) * dt), notes=notes)


def closed_form(rho0: float, rho1: float) -> dict[str, float]:
    """Crossover, phase margin and delay margin of ``(rho1 s + rho0) / s^2`` in closed form.

    ``|L(j w)| = 1`` gives ``w^4 - rho1^2 w^2 - rho0^2 = 0``, so
    ``wc^2 = (rho1^2 + sqrt(rho1^4 + 4 rho0^2)) / 2``; the phase is
    ``-180 deg + atan2(rho1 w, rho0)``, so ``PM = atan2(rho1 wc, rho0)`` and the
    delay margin is ``PM / wc`` (rad over rad/s).

    Parameters
    ----------
    rho0, rho1 : float
        Gains (1/s^2, 1/s), > 0.

    Returns
    -------
    dict
        ``crossover_rad_s``, ``phase_margin_deg``, ``delay_margin_s``, and
        ``peak_sensitivity`` (found on a dense grid of the closed-form ``|S|``).
    """
    r0, r1 = _gain_pair(rho0, rho1)
    wc = math.sqrt(0.5 * (r1 * r1 + math.sqrt(r1**4 + 4.0 * r0 * r0)))
    pm = math.atan2(r1 * wc, r0)
    w = wc * np.logspace(-3, 3, 20001)
    s = 1j * w
    ms = float(np.max(np.abs(s * s / (s * s + r1 * s + r0))))
    return {"crossover_rad_s": wc, "phase_margin_deg": math.degrees(pm),
            "delay_margin_s": pm / wc, "peak_sensitivity": ms}


def design_gains(
    phase_margin_deg: float,
    crossover_rad_s: float | None = None,
    *,
    delay_margin_s: float | None = None,
) -> tuple[float, float]:
    """Gains ``(rho0, rho1)`` giving a wanted phase margin at a wanted crossover.

    From ``|L(j wc)| = 1`` and ``atan2(rho1 wc, rho0) = PM``:
    ``rho0 = wc^2 cos(PM)``, ``rho1 = wc sin(PM)``. With ``delay_margin_s``
    instead of the crossover, ``wc = PM / DM``.

    Parameters
    ----------
    phase_margin_deg : float
        Wanted phase margin, deg, in (0, 90).
    crossover_rad_s : float, optional
        Wanted gain crossover, rad/s, > 0.
    delay_margin_s : float, optional
        Wanted delay margin, s, > 0 (exclusive with ``crossover_rad_s``).

    Returns
    -------
    rho0, rho1 : float
        The gains (1/s^2, 1/s).

    Raises
    ------
    ValueError
        If the phase margin is outside (0, 90) deg, or not exactly one of
        ``crossover_rad_s`` and ``delay_margin_s`` is given.
    """
    pm = check_finite("phase_margin_deg", phase_margin_deg)
    if not 0.0 < pm < 90.0:
        raise ValueError(f"phase_margin_deg must be in (0, 90) for a PD double-integrator loop, "
                         f"got {phase_margin_deg}")
    if (crossover_rad_s is None) == (delay_margin_s is None):
        raise ValueError("give exactly one of crossover_rad_s and delay_margin_s")
    pr = math.radians(pm)
    if crossover_rad_s is None:
        wc = pr / check_positive("delay_margin_s", delay_margin_s)
    else:
        wc = check_positive("crossover_rad_s", crossover_rad_s)
    return wc * wc * math.cos(pr), wc * math.sin(pr)


def delay_limit_steps(
    rho0: float,
    rho1: float,
    dt: float,
    *,
    bandwidth: float | None = None,
    max_steps: int = MAX_DELAY_STEPS,
) -> int | None:
    """Longest whole-sample delay ``d`` for which the sampled loop stays stable.

    The closed loop of :func:`loop` ``(rho0, rho1, dt, d dt, bandwidth=...)`` is
    checked for ``d = 0, 1, ...`` (its poles inside the unit circle) until it
    fails.

    Parameters
    ----------
    rho0, rho1 : float
        Gains (1/s^2, 1/s), > 0.
    dt : float
        Sampling period, s, > 0.
    bandwidth : float, optional
        Turn-rate loop bandwidth, rad/s (the lateral channel); ``None``: the flat loop.
    max_steps : int
        Search no further than this many samples.

    Returns
    -------
    int or None
        ``d`` (``-1`` if unstable even without delay); ``None`` if still stable at
        ``max_steps``.
    """
    L0 = loop(rho0, rho1, check_positive("dt", dt), bandwidth=bandwidth)
    num, den = np.asarray(L0.num[0][0], float), np.asarray(L0.den[0][0], float)

    def stable(d: int) -> bool:  # 1 + L z^-d = 0  <=>  den z^d + num = 0
        char = np.polyadd(np.concatenate([den, np.zeros(d)]), num)
        return bool(np.max(np.abs(np.roots(char))) < 1.0)

    if not stable(0):
        return -1
    # start just below the sampled loop's delay margin and walk to the boundary
    dm = margins(L0).delay_margin_s
    d = int(min(max_steps, max(0, math.floor(dm / dt) - 1))) if math.isfinite(dm) else max_steps
    while d > 0 and not stable(d):
        d -= 1
    while d < max_steps and stable(d + 1):
        d += 1
    return None if d >= max_steps else d


def disturbance_errors(rho0: float, rho1: float, disturbance: float = 1.0,
                       ramp: float = 0.0) -> dict[str, float]:
    """Steady flat-space error under ``e'' + rho1 e' + rho0 e = d + r t``.

    A constant acceleration disturbance ``d`` leaves ``e = d / rho0``
    (:func:`flatlab.robust.steady_error`): the closed loop's DC gain from an input
    disturbance is ``1 / rho0``, not 0. A ramp ``r t`` (e.g. a slope that
    steepens, a friction that grows with a speed that grows) gives
    ``e(t) -> r t / rho0 - r rho1 / rho0^2``: an error growing without bound.

    Parameters
    ----------
    rho0, rho1 : float
        Gains (1/s^2, 1/s), > 0.
    disturbance : float
        Constant acceleration disturbance ``d``, m/s^2.
    ramp : float
        Slope ``r`` of a ramp disturbance, m/s^3.

    Returns
    -------
    dict
        ``constant_error_m`` (``d / rho0``), ``ramp_error_rate_m_s`` (``r / rho0``,
        the error's growth, m/s) and ``ramp_error_offset_m`` (``-r rho1 / rho0^2``).
    """
    from .robust import steady_error

    r0, r1 = _gain_pair(rho0, rho1)
    d = check_finite("disturbance", disturbance)
    r = check_finite("ramp", ramp)
    return {"constant_error_m": steady_error(d, r0), "ramp_error_rate_m_s": r / r0,
            "ramp_error_offset_m": -r * r1 / (r0 * r0)}


def radius_error_range(m: Margins) -> tuple[float, float]:
    """The common wheel-radius error ``r_true / r_nominal - 1`` that a loop's gain margins allow.

    With computed torque and encoders converted by the nominal radius, the flat
    loop's gain is ``r_nominal / r_true``: a smaller true wheel means more gain.
    The loop stays stable while that factor is between the lower and upper
    gain margins, i.e. ``1 / GM - 1 < error < 1 / GM_lower - 1``.

    Parameters
    ----------
    m : Margins
        The loop's margins.

    Returns
    -------
    lo, hi : float
        Relative radius errors; ``hi`` is ``inf`` when the lower gain margin is 0.
    """
    lo = 1.0 / m.gain_margin - 1.0 if math.isfinite(m.gain_margin) else -1.0
    hi = 1.0 / m.lower_gain_margin - 1.0 if m.lower_gain_margin > 0 else math.inf
    return lo, hi


# --------------------------------------------------------------------------- delay limits


@dataclass(frozen=True)
class DelayLimit:
    """Predicted and simulated delay limits of one robot.

    Parameters
    ----------
    name : str
        The robot.
    flat_steps : int or None
        Longest stable whole-sample delay of the robot's sampled flat loops
        (the smaller of x and y); ``-1``: unstable without delay; ``None``:
        stable up to :data:`MAX_DELAY_STEPS`.
    actuated_steps : int or None
        The same including the lateral channel through the turn-rate loop
        (computed torque only; ``None`` otherwise).
    simulated_steps : int or None
        Longest delay the simulated loop took (``None``: not simulated).
    dt : float
        Sampling period, s.
    limiting : str
        The loop predicted to fail first (``"x"``, ``"y"``, ``"x lateral"``,
        ``"y lateral"``).
    notes : dict of str to str
        Reasons for missing values and what was simulated.
    """

    name: str
    flat_steps: int | None
    actuated_steps: int | None
    simulated_steps: int | None
    dt: float
    limiting: str
    notes: dict[str, str] = field(default_factory=dict)

    def _s(self, steps):
        return None if steps is None or steps < 0 else steps * self.dt

    def to_json(self) -> dict:
        """The limits in seconds and their ratios (``None`` where missing).

        Returns
        -------
        dict
            ``predicted_delay_limit_s`` (flat loops), ``predicted_delay_limit_actuated_s``,
            ``simulated_delay_limit_s``, ``ratio`` (simulated / predicted flat),
            ``ratio_actuated`` (simulated / predicted actuated), ``limiting_loop``,
            ``delay_notes``.
        """
        flat, act, sim = (self._s(s) for s in (self.flat_steps, self.actuated_steps,
                                               self.simulated_steps))

        def ratio(a, b):
            return None if a is None or not b else a / b

        notes = dict(self.notes)
        for key, steps in (("predicted_delay_limit_s", self.flat_steps),
                           ("predicted_delay_limit_actuated_s", self.actuated_steps),
                           ("simulated_delay_limit_s", self.simulated_steps)):
            if steps is not None and steps < 0:
                notes[key] = "unstable without delay"
        return {"predicted_delay_limit_s": flat, "predicted_delay_limit_actuated_s": act,
                "simulated_delay_limit_s": sim, "ratio": ratio(sim, flat),
                "ratio_actuated": ratio(sim, act), "limiting_loop": self.limiting,
                "delay_notes": notes}


def predicted_delay_limit(gains, dt: float, bandwidth: float | None = None,
                          name: str = "") -> DelayLimit:
    """Predicted longest stable delay of one robot, from its sampled loops.

    Parameters
    ----------
    gains : flatlab.tracking.FlatGains
        The robot's gains.
    dt : float
        Control period, s.
    bandwidth : float, optional
        Turn-rate bandwidth of computed torque, rad/s; ``None`` when the
        actuation is not computed torque (no lateral-channel model).
    name : str
        The robot's name.

    Returns
    -------
    DelayLimit
        Without ``simulated_steps``.
    """
    cands = {}
    for out, g in (("x", gains.x), ("y", gains.y)):
        cands[out] = delay_limit_steps(g.rho0, g.rho1, dt)
        if bandwidth is not None:
            cands[f"{out} lateral"] = delay_limit_steps(g.rho0, g.rho1, dt, bandwidth=bandwidth)
    big = MAX_DELAY_STEPS + 1

    def smallest(keys):
        vals = [(big if cands[k] is None else cands[k], k) for k in keys]
        v, k = min(vals)
        return (None if v == big else v), k

    flat, kflat = smallest(["x", "y"])
    notes = {}
    if bandwidth is None:
        act, kact = None, kflat
        notes["predicted_delay_limit_actuated_s"] = (
            "no actuator model: the lateral channel is modelled for computed torque only")
    else:
        act, kact = smallest(list(cands))
    return DelayLimit(name, flat, act, None, dt, kact, notes)


def _robot_errors(setup, steps: int, initial, threshold: float) -> np.ndarray:
    """Per robot, whether the simulated loop with ``steps`` samples of delay lost stability."""
    from .robust import simulate_robust

    s = replace(setup, delay=steps * setup.dt)
    with np.errstate(all="ignore"):
        try:
            res = simulate_robust(s, [0], seed=0, initial=initial, record=True)
        except FloatingPointError:
            return np.full(setup.formation.n_robots, np.inf)
        err = np.linalg.norm(res.error[:, 0], axis=-1)  # (n, robots)
    tail = err[3 * len(err) // 4:]
    with np.errstate(invalid="ignore"):
        worst = np.where(np.all(np.isfinite(tail), axis=0), tail.max(axis=0), np.inf)
    return worst


def simulated_delay_limit(
    setup,
    predicted: Sequence[DelayLimit] | None = None,
    *,
    initial=None,
    threshold: float | None = None,
    max_steps: int = 200,
) -> list[int | None]:
    """Longest actuation delay (whole samples) each robot's simulated loop takes.

    The torque-driven robots of :func:`flatlab.robust.simulate_robust` are run
    (nominal parameters, no noise: trial 0 of ``setup``) with ``d`` samples of
    delay. A robot has lost stability when its tracking error over the last
    quarter of the run exceeds ``threshold`` (and twice its error without
    delay) or is not finite; a run that goes non-finite counts for every robot
    (the simulator stops). Per robot, an integer search brackets the boundary
    from the prediction (up by doubling steps, or down to 0) and bisects it,
    sharing the runs between robots.

    Parameters
    ----------
    setup : flatlab.robust.RobustSetup
        The sampled loop (``setup.delay`` is replaced).
    predicted : sequence of DelayLimit, optional
        Where to start each robot's search (its actuated, else flat,
        prediction); default 0.
    initial : array_like, optional
        Start states, as :func:`flatlab.robust.simulate_robust`.
    threshold : float, optional
        Tracking error (m) taken as lost; default ``setup.tolerance[0]``.
    max_steps : int
        Largest delay searched, samples.

    Returns
    -------
    list of int or None
        Per robot: the longest stable delay in samples (``-1``: unstable
        without delay; ``None``: stable up to ``max_steps``).
    """
    R = setup.formation.n_robots
    thr = setup.tolerance[0] if threshold is None else check_positive("threshold", threshold)
    cache: dict[int, np.ndarray] = {}

    def worst(d: int) -> np.ndarray:
        if d not in cache:
            cache[d] = _robot_errors(setup, d, initial, thr)
        return cache[d]

    base = worst(0)
    bound = np.maximum(thr, 2.0 * np.where(np.isfinite(base), base, 0.0))

    def ok(d: int, i: int) -> bool:
        return bool(worst(d)[i] <= bound[i])

    out: list[int | None] = []
    for i in range(R):
        if not ok(0, i):
            out.append(-1)
            continue
        start = 0
        if predicted is not None:
            p = predicted[i]
            start = p.actuated_steps if p.actuated_steps is not None else p.flat_steps
            start = 0 if start is None or start < 0 else min(start, max_steps)
        # bracket [lo stable, hi unstable]: from the prediction, up by doubling steps or
        # down to the known-stable 0, then bisect (stability assumed monotone in the delay)
        if ok(start, i):
            lo, step, hi = start, 1, None
            while hi is None and lo < max_steps:
                nxt = min(lo + step, max_steps)
                if ok(nxt, i):
                    lo, step = nxt, 2 * step
                else:
                    hi = nxt
            if hi is None:
                out.append(None)
                continue
        else:
            lo, hi = 0, start
        while hi - lo > 1:
            mid = (lo + hi) // 2
            lo, hi = (mid, hi) if ok(mid, i) else (lo, mid)
        out.append(lo)
    return out


# --------------------------------------------------------------------------- a scenario


def _output_json(name: str, g, dt: float, delay: float, bandwidth: float | None) -> dict:
    cont = loop_margins(g.rho0, g.rho1).to_json()
    samp = loop_margins(g.rho0, g.rho1, dt, delay).to_json()
    row = {"output": name, "rho0": g.rho0, "rho1": g.rho1}
    row.update({k: v for k, v in cont.items() if k not in ("dt", "delay_s")})
    row["sampled"] = samp
    if bandwidth is not None:
        row["sampled_lateral"] = loop_margins(g.rho0, g.rho1, dt, delay,
                                              bandwidth=bandwidth).to_json()
    return row


def _start_states(sc, fm) -> np.ndarray:
    """The scenario's start states ``(robots, 5)``: on the plan, or at a given pose at rest."""
    from .simulate import formation_initial_state

    x0 = formation_initial_state(fm, None, 5)
    given = {sc.leader.name: sc.leader.initial} | {f.name: f.initial for f in sc.followers}
    for i, name in enumerate(fm.names):
        if given.get(name) is not None:
            x0[i, :3] = given[name]
            x0[i, 3:] = 0.0
    return x0


def scenario_margins(sc, *, simulate: bool = True) -> dict:
    """The ``flatlab margins`` document of a scenario.

    Per robot and flat output: the continuous loop's margins at the top, the
    loop sampled at the scenario's ``dt`` with its ``plant.delay`` under
    ``"sampled"``, and with computed torque the lateral channel through the
    turn-rate loop under ``"sampled_lateral"``. Per robot: the predicted delay
    limits and, with ``simulate``, the simulated one and the ratios.

    The delay limit is simulated on the torque-driven plant with the
    scenario's ``[robot]`` (nominal, no parameter errors, noise or friction
    beyond ``[true_robot]``), actuation and controller and the flatness law (the
    law these margins are for, whatever ``[controller] law`` says), also for a
    scenario on the kinematic plant, which has no delay to vary.

    Parameters
    ----------
    sc : flatlab.scenario.Scenario
        A loaded scenario.
    simulate : bool
        Find the simulated delay limits (a few runs of the scenario).

    Returns
    -------
    dict
        ``{"scenario", "robots": [{"name", "outputs": [...], "simulated_delay_limit_s",
        ...}], "notes"}``; may hold ``inf``/``nan`` only where
        :func:`flatlab.outputs.strict_json` would catch them (none by construction).
    """
    from .run import robust_setup, scenario_formation

    fm = scenario_formation(sc)
    setup = robust_setup(sc, fm)
    dt = setup.dt
    delay = setup.delay_steps * dt
    bw = setup.omega_bandwidth if setup.actuation == "computed_torque" else None
    predicted = [predicted_delay_limit(g, dt, bw, name)
                 for name, g in zip(fm.names, fm.gains, strict=True)]
    notes = {
        "continuous": "outputs[]: the loop (rho1 s + rho0) / s^2 without hold or delay",
        "sampled": (f"outputs[].sampled: zero-order hold at dt = {dt:g} s and an exact delay of "
                    f"{setup.delay_steps} samples ({delay:g} s)"),
        "delay_limits": ("longest stable delay in whole samples; predicted from the sampled "
                         "loops' closed-loop poles, simulated on the torque-driven plant"),
    }
    if bw is not None:
        notes["sampled_lateral"] = (f"outputs[].sampled_lateral: the lateral channel through the "
                                    f"computed-torque turn-rate loop of {bw:g} rad/s")
    if setup.integral is not None:
        notes["integral"] = ("the scenario's integral action ([controller] variant = \"pid\") is "
                             "not in these loops (it adds a pole at 0 and lowers the phase "
                             "margin); the simulated limit includes it")
    if sc.plant.model != "dynamic":
        notes["plant"] = (f"the scenario's plant is {sc.plant.model}; the delay limit is simulated "
                          f"on flatlab's torque-driven plant with the scenario's [robot], "
                          f"actuation ({setup.actuation}) and controller")
    sim = [None] * fm.n_robots
    if simulate:
        nominal = replace(setup, true=None, uncertainty=type(setup.uncertainty)(),
                          pose_noise=(0.0, 0.0, 0.0))
        sim = simulated_delay_limit(nominal, predicted, initial=_start_states(sc, fm))
    robots = []
    for i, (name, g) in enumerate(zip(fm.names, fm.gains, strict=True)):
        lim = replace(predicted[i], simulated_steps=sim[i])
        doc = lim.to_json()
        if not simulate:
            doc["delay_notes"]["simulated_delay_limit_s"] = "not simulated (--no-simulate)"
        elif sim[i] is None:
            doc["delay_notes"]["simulated_delay_limit_s"] = "stable up to the searched 200 samples"
        outputs = [_output_json(o, gg, dt, delay, bw) for o, gg in (("x", g.x), ("y", g.y))]
        robots.append({"name": name, "outputs": outputs, **doc})
    return {"scenario": {"source": sc.source, "dt": dt, "delay_s": delay,
                         "actuation": setup.actuation, "plant": sc.plant.model,
                         "simulated": bool(simulate)},
            "robots": robots, "notes": notes}


def _cell(v, fmt: str, width: int) -> str:
    if v is None:
        return f"{'inf':>{width}}"
    return f"{v:>{width}{fmt}}"


def format_margins(doc: dict) -> str:
    """The human-readable table of :func:`scenario_margins`' document.

    Parameters
    ----------
    doc : dict
        The document of :func:`scenario_margins`.

    Returns
    -------
    str
        One block per robot: each output's continuous and sampled margins, then
        the predicted and simulated delay limits and their ratios.
    """
    sc = doc["scenario"]
    lines = [f"{sc['source']}: dt = {sc['dt']:g} s, delay {sc['delay_s']:g} s, actuation "
             f"{sc['actuation']}, plant {sc['plant']}"]
    if "plant" in doc["notes"]:
        lines.append(f"note: {doc['notes']['plant']}")
    cols = (("PM[deg]", "phase_margin_deg", ".1f", 8), ("wc[rad/s]", "crossover_rad_s", ".3g", 10),
            ("DM[s]", "delay_margin_s", ".3g", 7), ("GM[dB]", "gain_margin_db", ".1f", 7),
            ("Ms", "peak_sensitivity", ".3g", 6), ("disk", "disk_margin", ".3g", 6))
    head = " ".join(f"{h:>{w}}" for h, _, _, w in cols)
    lines.append(f"{'robot':<12} {'out':<3} {'rho0':>6} {'rho1':>6} | continuous: {head} | "
                 f"sampled: {head}")
    for r in doc["robots"]:
        for o in r["outputs"]:
            cont = " ".join(_cell(o[k], f, w) for _, k, f, w in cols)
            samp = " ".join(_cell(o["sampled"][k], f, w) for _, k, f, w in cols)
            lines.append(f"{r['name']:<12} {o['output']:<3} {o['rho0']:>6.3g} {o['rho1']:>6.3g} "
                         f"| {'':11} {cont} | {'':8} {samp}")
    lines.append("GM inf: the phase never crosses -180 deg (the lower gain margin is 0: any "
                 "smaller gain keeps the loop stable)")
    lines.append("")
    lines.append(f"{'robot':<12} {'delay limit [s]: flat loops':>28} {'with turn-rate loop':>20} "
                 f"{'simulated':>10} {'ratio':>7} {'ratio (turn-rate)':>18}  limiting loop")

    def num(v, fmt=".3g"):
        return "n/a" if v is None else f"{v:{fmt}}"

    for r in doc["robots"]:
        lines.append(f"{r['name']:<12} {num(r['predicted_delay_limit_s']):>28} "
                     f"{num(r['predicted_delay_limit_actuated_s']):>20} "
                     f"{num(r['simulated_delay_limit_s']):>10} {num(r['ratio'], '.2f'):>7} "
                     f"{num(r['ratio_actuated'], '.2f'):>18}  {r['limiting_loop']}")
    lines.append("delay limits: the longest stable delay in whole samples; ratio = simulated / "
                 "predicted")
    return "\n".join(lines)


def design_tradeoff(
    crossovers: Sequence[float],
    phase_margin_deg: float = 60.0,
    *,
    dt: float = 0.01,
    duration: float = 15.0,
    initial: Sequence[float] = (0.0, 0.1, 0.0),
    params=None,
) -> dict[str, np.ndarray]:
    """Margins, bandwidth and peak wheel speed of gains designed for a phase margin.

    For each crossover ``wc`` the gains of :func:`design_gains` ``(PM, wc)`` are
    used on both flat outputs of the paper's leader (rest to rest from
    ``(0, 0)`` to ``(1.5, 0.5)`` in ``duration`` s, starting from ``initial``,
    by default 10 cm to the side of the plan's start), all designs in one batch
    of :func:`flatlab.simulate.simulate_tracking` on the kinematic plant. The
    wheel-speed peak of the fast designs is shaped by the turn-rate clip
    ``omega_max`` (:class:`flatlab.tracking.ControllerConfig`).

    Parameters
    ----------
    crossovers : sequence of float
        Wanted gain crossovers, rad/s, > 0.
    phase_margin_deg : float
        Wanted phase margin, deg, in (0, 90).
    dt : float
        Step of the simulation and period of the sampled margins, s.
    duration : float
        The plan's duration, s.
    initial : sequence of 3 floats
        The robot's start pose ``[x, y, theta]``, m, m, rad.
    params : flatlab.params.RobotParams, optional
        The robot (wheel radius and half axle for the wheel speeds); default
        flatlab's.

    Returns
    -------
    dict of str to ndarray
        Each of shape ``(len(crossovers),)``: ``crossover_rad_s``, ``rho0``, ``rho1``,
        ``delay_margin_s`` (continuous), ``sampled_delay_margin_s`` (at ``dt``),
        ``peak_sensitivity``, ``bandwidth_rad_s`` (-3 dB of ``T``),
        ``damping_ratio``, ``peak_wheel_speed`` (rad/s) and ``max_tracking_error`` (m).
    """
    from .params import RobotParams
    from .simulate import Plant, simulate_tracking
    from .tracking import FlatGains
    from .trajectory import rest_to_rest

    wcs = np.array([check_positive("crossover", w) for w in crossovers], dtype=float)
    pairs = [design_gains(phase_margin_deg, w) for w in wcs]
    out: dict[str, list] = {k: [] for k in (
        "rho0", "rho1", "delay_margin_s", "sampled_delay_margin_s", "peak_sensitivity",
        "bandwidth_rad_s", "damping_ratio")}
    for r0, r1 in pairs:
        cont = loop_margins(r0, r1)
        samp = loop_margins(r0, r1, dt)
        T = sensitivities(loop(r0, r1))[1]
        out["rho0"].append(r0)
        out["rho1"].append(r1)
        out["delay_margin_s"].append(cont.delay_margin_s)
        out["sampled_delay_margin_s"].append(samp.delay_margin_s if samp.stable else math.nan)
        out["peak_sensitivity"].append(cont.peak_sensitivity)
        out["bandwidth_rad_s"].append(float(ct.bandwidth(T)))
        out["damping_ratio"].append(r1 / (2.0 * math.sqrt(r0)))
    traj = rest_to_rest((0.0, 0.0), (1.5, 0.5), duration)
    gains = [FlatGains.from_pairs(p, p) for p in pairs]
    robot = RobotParams() if params is None else params
    with np.errstate(all="ignore"):
        res = simulate_tracking([traj] * len(pairs), gains, dt=dt,
                                initial=np.tile(np.asarray(initial, float), (len(pairs), 1)),
                                plant=Plant("kinematic", robot))
    doc = {k: np.array(v) for k, v in out.items()}
    doc["crossover_rad_s"] = wcs
    doc["peak_wheel_speed"] = np.abs(res.wheel_speeds).max(axis=(0, 2))
    doc["max_tracking_error"] = res.tracking_error.max(axis=0)
    return doc
