"""State estimation in the sampled loop: the law runs on an estimate, not on the true pose.

With :attr:`flatlab.sim.sampled.RobustSetup.estimation` set, the sampled loop's sensor is
replaced by the sensors below and an estimator per robot, and the law, the integral
action and the actuator see the estimator's output ``[x, y, theta, v, omega]`` instead of
:class:`~flatlab.sim.sampled.EncoderSensor`'s measurement. Without it
(``estimation=None``, the default) nothing changes.

Sensors (per robot, every control period ``dt`` unless said otherwise)
----------------------------------------------------------------------
- **Pose fixes** ``z = (x, y, theta) + n_z``, ``n_z ~ N(0, diag(fix_std^2))``, every
  ``round(1 / (fix_rate dt))`` control periods starting with the first (an absolute
  position system: camera, UWB, motion capture).
- **Wheel odometry**: each encoder reads its wheel's true rate times ``1 + n_o``,
  ``n_o ~ N(0, odometry_std^2)`` (relative noise, independent per wheel and period);
  ``v`` is the readings converted with the controller's *nominal* ``r``.
- **Gyro**: ``omega_g = omega + gyro_bias + n_g``, ``n_g ~ N(0, gyro_std^2)``.

Every draw of trial ``i`` comes from that trial's own generator,
``default_rng([seed, i])``, after the trial's parameter errors
(:func:`flatlab.sim.sampled._trial_draws`), so a trial's numbers do not depend on how the
trials are chunked, and ``kind="none"`` and ``kind="ekf"`` see the same sensor noise for the
same seed.

Estimators (``Estimation.kind``)
--------------------------------
- ``"none"``: the latest fix as it is, held between fixes; ``v`` from odometry, ``omega``
  from the gyro.
- ``"ekf"``: an extended Kalman filter of the pose ``s = (x, y, theta)`` per robot,
  vectorised over trials and robots (arrays ``(trials, robots, 3)`` and
  ``(trials, robots, 3, 3)``, no loop over robots). ``v, omega`` given to the law are
  odometry's and the gyro's.

  *Model* (:func:`unicycle_step`): at control sample ``k`` the estimate is advanced from
  ``k - 1`` with the trapezoidal means ``v = (v_{k-1} + v_k) / 2``,
  ``omega = (omega_{k-1} + omega_k) / 2`` of the odometry and gyro readings at both ends
  of the period (the robot accelerates within a period; the mean makes the
  discretisation error ``O(h^3)``), along the midpoint heading::

      x+ = x + h v cos(theta + h omega / 2)
      y+ = y + h v sin(theta + h omega / 2)
      theta+ = theta + h omega

  *Q*: ``G diag(var_v, gyro_std^2) G^T`` with ``G = d s+ / d (v, omega)``
  (:func:`unicycle_jacobians`, with ``F = d s+ / d s``) and
  ``var_v = (r odometry_std / 2)^2 (w_R^2 + w_L^2)`` from the encoder readings. Each
  reading enters two consecutive means with weight 1/2, so over many periods its total
  weight is one period: the per-period variance of the sum is that of *one* reading, not
  the half that the mean of two independent readings would suggest. With the half the
  filter is over-confident where the process noise matters: with 1 Hz fixes of 5 mm, 10 %
  odometry noise and a 0.05 rad/s gyro on the paper's formation (100 trials) its mean
  NEES is 3.7-4.2 instead of 3.0-3.3 (3 expected). With 10 Hz fixes of 2 cm the fixes
  dominate and ``Q`` hardly matters.

  *R*: ``diag(fix_std^2)``; the fix measures the pose directly (``H = I``), the heading
  innovation is wrapped to ``(-pi, pi]``, the covariance update is Joseph's form.
  *P0*: ``diag(initial_std^2)`` around a start estimate drawn from it.

  The gyro bias is not estimated: with ``gyro_bias != 0`` the filter is biased between
  fixes and its NEES is larger than chi-square (the consistency test uses no bias). Nor is
  wheel slip: on the ``"mujoco"`` plant the wheels slip when the law, acting on noisy
  poses near rest, asks for more torque than the grip passes; odometry then misreads ``v``
  by a few cm/s, the filter trusts it, and its error and NEES grow until the fixes pull
  it back (the law still tracks better on it than on the held fix).

python-control's ``create_estimator_iosystem`` builds a continuous-time input/output
system of a (linearised) Kalman filter for one system; the sampled loop advances many
trials and robots at once, one control period at a time, with fixes arriving every few
periods, so the filter here is a few lines of numpy instead.

Left for later (issue 22's next phases): scenario keys ``[sensors]``/``[estimator]``,
communication links between robots (``[comms]``: delays and losses of the parent's state
the followers use), an unscented filter, the gyro bias as a filter state, and the notebook.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..formation import wrap_angle
from ..models import body_velocity
from ..params import RobotParams, check_finite, check_nonnegative, check_positive

__all__ = [
    "KINDS",
    "Estimation",
    "PoseEstimator",
    "unicycle_step",
    "unicycle_jacobians",
]

KINDS = ("ekf", "none")


def _three(name: str, values, positive: bool) -> tuple[float, float, float]:
    vals = tuple(values) if np.ndim(values) == 1 else None
    if vals is None or len(vals) != 3:
        raise ValueError(f"{name} must be 3 numbers (m, m, rad), got {values!r}")
    out = []
    for i, s in enumerate(vals):
        x = check_nonnegative(f"{name}[{i}]", s)
        if positive and x == 0:
            raise ValueError(f"{name}[{i}] must be in (0, inf) for kind='ekf' (the filter's "
                             f"covariance must be positive definite), got {s!r}")
        out.append(x)
    return tuple(out)


@dataclass(frozen=True)
class Estimation:
    """Sensors and estimator of the sampled loop (:mod:`flatlab.sim.estimation`).

    Parameters
    ----------
    kind : {"ekf", "none"}
        ``"ekf"``: the extended Kalman filter; ``"none"``: the latest fix, held.
    fix_rate : float
        Pose fixes per second, Hz, in ``(0, 1/dt]`` (at most one per control period;
        checked by :class:`~flatlab.sim.sampled.RobustSetup`); the fixes come every
        ``round(1 / (fix_rate dt))`` periods.
    fix_std : (float, float, float)
        Standard deviation of the fixes' noise, m, m, rad, in ``[0, inf)`` (``(0, inf)``
        for ``"ekf"``: ``R`` must be invertible).
    odometry_std : float
        Relative standard deviation of each encoder's wheel-rate reading, in ``[0, 1)``.
    gyro_std : float
        Standard deviation of the gyro's noise, rad/s, in ``[0, inf)``.
    gyro_bias : float
        The gyro's constant bias, rad/s, finite (not estimated).
    initial_std : (float, float, float)
        Standard deviation of the filter's start estimate around the true start pose,
        m, m, rad (``P0``), in ``(0, inf)`` for ``"ekf"``; unused by ``"none"``.

    Raises
    ------
    ValueError
        If a field is out of range (the message names the field and the range).
    """

    kind: str = "ekf"
    fix_rate: float = 10.0
    fix_std: tuple[float, float, float] = (0.02, 0.02, 0.02)
    odometry_std: float = 0.02
    gyro_std: float = 0.01
    gyro_bias: float = 0.0
    initial_std: tuple[float, float, float] = (0.02, 0.02, 0.02)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"estimation.kind must be one of {KINDS}, got {self.kind!r}")
        ekf = self.kind == "ekf"
        object.__setattr__(self, "fix_rate", check_positive("estimation.fix_rate (Hz)",
                                                            self.fix_rate))
        object.__setattr__(self, "fix_std", _three("estimation.fix_std", self.fix_std, ekf))
        object.__setattr__(self, "initial_std",
                           _three("estimation.initial_std", self.initial_std, ekf))
        odo = check_nonnegative("estimation.odometry_std (relative)", self.odometry_std)
        if odo >= 1.0:
            raise ValueError(f"estimation.odometry_std (relative) must be in [0, 1), got "
                             f"{self.odometry_std!r}")
        object.__setattr__(self, "odometry_std", odo)
        object.__setattr__(self, "gyro_std", check_nonnegative("estimation.gyro_std (rad/s)",
                                                               self.gyro_std))
        object.__setattr__(self, "gyro_bias", check_finite("estimation.gyro_bias (rad/s)",
                                                           self.gyro_bias))

    def fix_every(self, dt: float) -> int:
        """Control periods from one fix to the next, ``round(1 / (fix_rate dt))``.

        Parameters
        ----------
        dt : float
            Control period, s.

        Returns
        -------
        int
            At least 1.

        Raises
        ------
        ValueError
            If ``fix_rate`` is above the control rate ``1 / dt``.
        """
        if self.fix_rate * dt > 1.0 + 1e-9:
            raise ValueError(f"estimation.fix_rate (Hz) must be in (0, 1/dt = {1.0 / dt:.6g}] "
                             f"(at most one fix per control period), got {self.fix_rate!r}")
        return max(1, int(round(1.0 / (self.fix_rate * dt))))

    def draw(self, rng: np.random.Generator, n: int, robots: int, every: int) -> dict:
        """One trial's sensor noise, from its generator (in this order, whatever ``kind``).

        Parameters
        ----------
        rng : numpy.random.Generator
            The trial's generator.
        n : int
            Control samples.
        robots : int
        every : int
            Periods between fixes (:meth:`fix_every`).

        Returns
        -------
        dict of str to ndarray
            ``"initial"`` ``(robots, 3)``, ``"fix"`` ``(fixes, robots, 3)``, ``"odometry"``
            ``(n, robots, 2)`` (relative), ``"gyro"`` ``(n, robots)`` (rad/s, bias
            included).
        """
        fixes = -(-n // every)
        return {
            "initial": rng.standard_normal((robots, 3)) * np.array(self.initial_std),
            "fix": rng.standard_normal((fixes, robots, 3)) * np.array(self.fix_std),
            "odometry": rng.standard_normal((n, robots, 2)) * self.odometry_std,
            "gyro": rng.standard_normal((n, robots)) * self.gyro_std + self.gyro_bias,
        }


def unicycle_step(s: np.ndarray, v, omega, h: float) -> np.ndarray:
    """The filter's model: the pose advanced by ``h`` along the midpoint heading.

    Parameters
    ----------
    s : ndarray, shape (..., 3)
        ``(x, y, theta)``.
    v, omega : ndarray, shape (...)
        Speed (m/s) and turn rate (rad/s) over the step.
    h : float
        Step, s.

    Returns
    -------
    ndarray, shape (..., 3)
    """
    mid = s[..., 2] + 0.5 * h * omega
    return np.stack([s[..., 0] + h * v * np.cos(mid), s[..., 1] + h * v * np.sin(mid),
                     s[..., 2] + h * omega], axis=-1)


def unicycle_jacobians(s: np.ndarray, v, omega, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians of :func:`unicycle_step`: ``F = d s+ / d s`` and ``G = d s+ / d (v, omega)``.

    Parameters
    ----------
    s : ndarray, shape (..., 3)
    v, omega : ndarray, shape (...)
    h : float

    Returns
    -------
    F : ndarray, shape (..., 3, 3)
    G : ndarray, shape (..., 3, 2)
    """
    v = np.broadcast_to(v, s.shape[:-1])
    mid = s[..., 2] + 0.5 * h * np.asarray(omega)
    c, sn = np.cos(mid), np.sin(mid)
    F = np.zeros(s.shape[:-1] + (3, 3))
    F[..., 0, 0] = F[..., 1, 1] = F[..., 2, 2] = 1.0
    F[..., 0, 2] = -h * v * sn
    F[..., 1, 2] = h * v * c
    G = np.zeros(s.shape[:-1] + (3, 2))
    G[..., 0, 0], G[..., 1, 0] = h * c, h * sn
    G[..., 0, 1], G[..., 1, 1] = -0.5 * h * h * v * sn, 0.5 * h * h * v * c
    G[..., 2, 1] = h
    return F, G


class PoseEstimator:
    """The sensors and the estimator of every trial and robot, in place of the sensor.

    Parameters
    ----------
    estimation : Estimation
    nominal : RobotParams
        The controller's model (encoder conversion, ``r``).
    draws : dict of str to ndarray
        :meth:`Estimation.draw` of every trial stacked on a trial axis (after the time
        axis where there is one): ``"initial"`` ``(trials, robots, 3)``, ``"fix"``
        ``(fixes, trials, robots, 3)``, ``"odometry"`` ``(n, trials, robots, 2)``,
        ``"gyro"`` ``(n, trials, robots)``.
    x0 : ndarray, shape (trials, robots, >= 3)
        True start states.
    t : ndarray, shape (n,)
        Control sample times, s.
    dt : float
        Control period, s (the fixes' schedule, :meth:`Estimation.fix_every`).
    record : bool
        Keep the estimate and the NEES of every sample.
    """

    def __init__(self, estimation: Estimation, nominal: RobotParams, draws: dict,
                 x0: np.ndarray, t: np.ndarray, dt: float, record: bool = False) -> None:
        self.est, self.nominal, self.draws, self.t = estimation, nominal, draws, t
        self.every = estimation.fix_every(dt)
        self.ekf = estimation.kind == "ekf"
        shape = x0.shape[:-1]
        self.s = np.array(x0[..., :3], dtype=float) + draws["initial"]
        self.P = np.broadcast_to(np.diag(np.square(estimation.initial_std)),
                                 shape + (3, 3)).copy()
        self.R = np.diag(np.square(estimation.fix_std))
        self._prev = None  # (v, omega, var_v) of the previous sample
        n = len(t)
        self.samples = 0
        self._sum2, self._max = np.zeros(shape), np.zeros(shape)
        self._nees = np.zeros(shape)
        self.record = record
        if record:
            self.estimate = np.empty((n,) + shape + (3,))
            self.nees = np.empty((n,) + shape) if self.ekf else None

    def _predict(self, h: float, v, omega, var_v) -> None:
        F, G = unicycle_jacobians(self.s, v, omega, h)
        self.s = unicycle_step(self.s, v, omega, h)
        noise = np.zeros(var_v.shape + (2, 2))
        noise[..., 0, 0], noise[..., 1, 1] = var_v, self.est.gyro_std ** 2
        Ft = F.swapaxes(-1, -2)
        self.P = F @ self.P @ Ft + G @ noise @ G.swapaxes(-1, -2)

    def _update(self, z: np.ndarray) -> None:
        nu = z - self.s
        nu[..., 2] = wrap_angle(nu[..., 2])
        S = self.P + self.R
        K = np.linalg.solve(S, self.P).swapaxes(-1, -2)  # P S^-1 (P, S symmetric)
        self.s = self.s + (K @ nu[..., None])[..., 0]
        A = np.eye(3) - K
        self.P = A @ self.P @ A.swapaxes(-1, -2) + K @ self.R @ K.swapaxes(-1, -2)

    def measure(self, k: int, pose: np.ndarray, wheels: np.ndarray):
        """``(meas, wheels)`` at sample ``k``: the estimate and the encoders' readings.

        Parameters
        ----------
        k : int
            Sample index (called once per sample, in order).
        pose : ndarray, shape (trials, robots, 5)
            True ``[x, y, theta, v, omega]``.
        wheels : ndarray, shape (trials, robots, 2)
            True wheel rates, rad/s.

        Returns
        -------
        meas : ndarray, shape (trials, robots, 5)
            ``[x, y, theta]`` estimated, ``v`` from odometry, ``omega`` from the gyro.
        wheels : ndarray, shape (trials, robots, 2)
            The encoders' (noisy) readings, rad/s.
        """
        d = self.draws
        enc = wheels * (1.0 + d["odometry"][k])
        v, _ = body_velocity(enc, self.nominal)
        omega = pose[..., 4] + d["gyro"][k]
        var_v = (0.5 * self.nominal.r * self.est.odometry_std) ** 2 * np.sum(enc * enc, -1)
        if self.ekf and self._prev is not None:
            pv, pom, pvar = self._prev
            self._predict(float(self.t[k] - self.t[k - 1]), 0.5 * (pv + v), 0.5 * (pom + omega),
                          0.5 * (pvar + var_v))
        self._prev = (v, omega, var_v)
        if k % self.every == 0:
            z = pose[..., :3] + d["fix"][k // self.every]
            if self.ekf:
                self._update(z)
            else:
                self.s = z
        self._score(k, pose)
        meas = np.concatenate([self.s, v[..., None], omega[..., None]], axis=-1)
        return meas, enc

    def _score(self, k: int, pose: np.ndarray) -> None:
        e = pose[..., :3] - self.s
        e[..., 2] = wrap_angle(e[..., 2])
        pos2 = e[..., 0] ** 2 + e[..., 1] ** 2
        self.samples += 1
        self._sum2 += pos2
        np.maximum(self._max, np.sqrt(pos2), out=self._max)
        if self.ekf:
            nees = np.einsum("...i,...i->...", e, np.linalg.solve(self.P, e[..., None])[..., 0])
            self._nees += nees
        if self.record:
            self.estimate[k] = self.s
            if self.ekf:
                self.nees[k] = nees

    def metrics(self) -> dict[str, np.ndarray]:
        """The estimator's per-robot summaries so far, each ``(trials, robots)``.

        Returns
        -------
        dict of str to ndarray
            ``rms_estimation_error`` and ``max_estimation_error`` (position, m, of the
            estimate the law used at every sample); for ``"ekf"`` also ``mean_nees``, the
            normalised estimation error squared ``e^T P^-1 e`` of the pose averaged over
            the samples (3 on average for a consistent filter).
        """
        n = max(self.samples, 1)
        m = {"rms_estimation_error": np.sqrt(self._sum2 / n),
             "max_estimation_error": self._max.copy()}
        if self.ekf:
            m["mean_nees"] = self._nees / n
        return m
