"""Leader-follower formations: follower references, formation errors.

A follower keeps a distance ``l`` and a bearing ``phi`` to the robot it follows
(its *parent*: the leader, or another follower in a chain). Its reference
position is eq. (10)::

    p_ref = p_parent - l (cos(phi + theta), sin(phi + theta))

where ``theta`` is chosen by the bearing frame:

- ``"leader"`` (default): the parent's heading — the standard separation-bearing
  geometry. The references are explicit functions of the parent's motion; their
  derivatives (eqs. 11-12 with ``theta_i`` replaced by ``theta_j``) come from the
  parent's flat-output derivatives through :mod:`flatlab.jets`, one order being
  used up per link of a chain.
- ``"follower"``: the follower's own heading, eq. (10) read literally. The
  reference then depends on the follower's state and, through ``theta_i'`` and
  ``theta_i''``, on its own control. The complete law
  (:func:`flatlab.tracking.follower_frame_inputs`, the default) keeps those
  terms of eqs. (11)-(12): ``omega`` becomes a controller state and the law solves
  for ``(u_bar, omega')`` through a matrix of determinant ``l cos(phi)``.
  ``follower_frame_law="frozen"`` is the older approximation that evaluates the
  reference at the measured heading and drops them.

The inverse of eq. (10) is ``l = |p_parent - p_i|``,
``phi = atan2(y_parent - y_i, x_parent - x_i) - theta``; the paper's eq. (9),
``phi = pi - atan2(y_i - y_j, x_i - x_j) - theta_j``, evaluates to
``-phi - 2 theta`` on the geometry of eq. (10) and is not used.

Reference source: ``"planned"`` builds follower references from the leader's
planned flat trajectory (what Fig. 5 and Table 2 show: references and terminal
conditions known in advance); ``"measured"`` from the parent's measured pose,
velocity and acceleration (what eq. (30) writes, ``F_1`` being the leader's
actual flat output), with the heading acceleration taken from the plan.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .jets import heading_jet, jet_sin_cos
from .params import check_finite, check_positive
from .paths import path_direction, path_stopping
from .tracking import FlatGains
from .trajectory import PolynomialTrajectory, heading_at_rest

__all__ = [
    "BEARING_FRAMES",
    "FOLLOWER_FRAME_LAWS",
    "REFERENCE_SOURCES",
    "Follower",
    "Formation",
    "slot_position",
    "separation_bearing",
    "wrap_angle",
]

BEARING_FRAMES = ("leader", "follower")
FOLLOWER_FRAME_LAWS = ("complete", "frozen")
REFERENCE_SOURCES = ("planned", "measured")


def wrap_angle(a):
    """Wrap angles to ``(-pi, pi]``.

    Parameters
    ----------
    a : float or array_like
        Angles, rad.

    Returns
    -------
    ndarray
        The same angles in ``(-pi, pi]``.
    """
    a = np.asarray(a, dtype=float)
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


def slot_position(parent_xy, theta, distance, bearing) -> np.ndarray:
    """Eq. (10): ``p_parent - l (cos(phi + theta), sin(phi + theta))``, shape (..., 2).

    Parameters
    ----------
    parent_xy : array_like, shape (..., 2)
        Parent position, m.
    theta : array_like, shape (...)
        Heading of the bearing frame, rad.
    distance, bearing : float or array_like
        Desired separation ``l`` (m) and bearing ``phi`` (rad).

    Returns
    -------
    ndarray, shape (..., 2)
        The follower's slot.
    """
    parent_xy = np.asarray(parent_xy, dtype=float)
    a = np.asarray(bearing) + np.asarray(theta)
    return parent_xy - np.asarray(distance)[..., None] * np.stack([np.cos(a), np.sin(a)], -1)


def separation_bearing(parent_xy, follower_xy, theta) -> tuple[np.ndarray, np.ndarray]:
    """Actual separation ``l`` and bearing ``phi`` (inverse of eq. 10), bearing wrapped.

    ``theta`` is the heading of the bearing frame (parent's or follower's).

    Parameters
    ----------
    parent_xy, follower_xy : array_like, shape (..., 2)
        Positions, m.
    theta : array_like, shape (...)
        Heading of the bearing frame, rad.

    Returns
    -------
    distance : ndarray, shape (...)
        ``l``, m.
    bearing : ndarray, shape (...)
        ``phi`` in ``(-pi, pi]``, rad.
    """
    dp = np.asarray(parent_xy, dtype=float) - np.asarray(follower_xy, dtype=float)
    dist = np.hypot(dp[..., 0], dp[..., 1])
    return dist, wrap_angle(np.arctan2(dp[..., 1], dp[..., 0]) - theta)


@dataclass(frozen=True)
class Follower:
    """One follower: its slot relative to its parent and its tracking gains.

    Parameters
    ----------
    name : str
    distance : float
        ``l_ref``, m, > 0.
    bearing : float
        ``phi_ref``, rad.
    gains : FlatGains
    leader : str
        Name of the robot it follows (the formation's leader by default).
    """

    name: str
    distance: float
    bearing: float
    gains: FlatGains
    leader: str = "leader"

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"follower name must be a non-empty string, got {self.name!r}")
        object.__setattr__(
            self, "distance", check_positive(f"{self.name}.distance (m)", self.distance)
        )
        bearing = check_finite(f"{self.name}.bearing (rad)", self.bearing)
        object.__setattr__(self, "bearing", bearing)


@dataclass(frozen=True)
class Formation:
    """A leader on a flat trajectory and followers keeping distance and bearing.

    Robots are indexed leader first, then followers in dependency order (every
    follower after its parent); :attr:`names` gives that order.

    Parameters
    ----------
    trajectory : PolynomialTrajectory
        The leader's planned flat trajectory.
    leader_gains : FlatGains
    followers : sequence of Follower
    bearing_frame : {"leader", "follower"}
    reference : {"planned", "measured"}
    leader_name : str
    v_floor : float
        Speed floor of the heading-rate regularisation near rest, m/s.
    follower_frame_law : {"complete", "frozen"}
        With ``bearing_frame="follower"``: ``"complete"`` (default) keeps the
        follower's own ``theta_i'`` and ``theta_i''`` terms of eqs. (11)-(12)
        (:func:`flatlab.tracking.follower_frame_inputs`; ``omega`` becomes a state,
        kinematic plant); ``"frozen"`` evaluates eq. (10) at the measured heading and
        drops them (the earlier approximation, kept for comparison: it does not
        converge from Table 2's start). The complete law needs
        ``|cos(bearing)| >= FOLLOWER_FRAME_MIN_COS`` for every follower.
    rest_feedforward : bool
        The robots' law keeps its reference's turn rate below ``v_floor`` (the flatness
        law's default, :class:`flatlab.tracking.ControllerConfig`): the planned headings
        the slots are built on are then regularised only far below ``v_floor``
        (:attr:`heading_floor`). False: at ``v_floor``, as a robot whose law fades its turn
        there really turns (the other laws).
    """

    trajectory: PolynomialTrajectory
    leader_gains: FlatGains
    followers: Sequence[Follower] = ()
    bearing_frame: str = "leader"
    reference: str = "planned"
    leader_name: str = "leader"
    v_floor: float = 0.01
    follower_frame_law: str = "complete"
    rest_feedforward: bool = False
    _order: tuple[int, ...] = field(init=False, repr=False)
    _ends_moving: tuple[bool, bool] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "followers", tuple(self.followers))
        if not isinstance(self.rest_feedforward, bool | np.bool_):
            raise ValueError(
                f"rest_feedforward must be True or False, got {self.rest_feedforward!r}")
        if self.bearing_frame not in BEARING_FRAMES:
            raise ValueError(
                f"bearing_frame must be one of {BEARING_FRAMES}, got {self.bearing_frame!r}"
            )
        if self.reference not in REFERENCE_SOURCES:
            raise ValueError(
                f"reference must be one of {REFERENCE_SOURCES}, got {self.reference!r}"
            )
        check_positive("v_floor", self.v_floor)
        if self.follower_frame_law not in FOLLOWER_FRAME_LAWS:
            raise ValueError(
                f"follower_frame_law must be one of {FOLLOWER_FRAME_LAWS}, got "
                f"{self.follower_frame_law!r}"
            )
        if self.bearing_frame == "follower" and self.follower_frame_law == "complete":
            from .tracking import FOLLOWER_FRAME_MIN_COS

            for i, f in enumerate(self.followers):
                if abs(math.cos(f.bearing)) < FOLLOWER_FRAME_MIN_COS:
                    raise ValueError(
                        f"followers[{i}].bearing: {f.name}'s bearing {f.bearing:g} rad has "
                        f"|cos(bearing)| = {abs(math.cos(f.bearing)):.3g} < "
                        f"{FOLLOWER_FRAME_MIN_COS}: with bearing_frame = 'follower' the law's "
                        "matrix (determinant l cos(bearing)) is singular or near it; accepted "
                        "|cos(bearing)| >= 0.1 (bearing within about 84 degrees of 0 or pi)"
                    )
        names = [self.leader_name] + [f.name for f in self.followers]
        dup = {n for n, k in Counter(names).items() if k > 1}
        if dup:
            raise ValueError(f"robot names must be unique, repeated: {sorted(dup)}")
        by_name = {f.name: f for f in self.followers}
        for f in self.followers:
            if f.leader not in names:
                raise ValueError(f"follower {f.name!r} follows unknown robot {f.leader!r}")
        order: list[int] = []
        placed = {self.leader_name}
        pending = list(range(len(self.followers)))
        while pending:
            ready = [i for i in pending if self.followers[i].leader in placed]
            if not ready:
                chain = [self.followers[pending[0]].name]
                while by_name[chain[-1]].leader not in chain:
                    chain.append(by_name[chain[-1]].leader)
                start = chain.index(by_name[chain[-1]].leader)
                cycle = chain[start:] + [chain[start]]
                raise ValueError(f"followers form a cycle: {' -> '.join(cycle)}")
            order += ready
            placed |= {self.followers[i].name for i in ready}
            done = set(ready)
            pending = [i for i in pending if i not in done]
        object.__setattr__(self, "_order", tuple(order))
        tr = self.trajectory
        speed = np.linalg.norm(tr.flag(np.array([tr.t0, tr.tf]), 1)[..., 1], axis=-1)
        moving = speed > 1e-9 * tr.speed_scale  # does the plan start / end moving?
        object.__setattr__(self, "_ends_moving", (bool(moving[0]), bool(moving[1])))
        # Rest is relative to the plan's own speed (a 1 nm move is a move), and a plan that
        # never moves keeps the heading it was given: the slots stay where the leader faces.
        object.__setattr__(self, "_rest_tol", 1e-12 * tr.speed_scale)
        coefficients = getattr(tr, "coefficients", None)  # paths (circle, ...) always move
        still = coefficients is not None and not np.any(coefficients[:, 1:])
        object.__setattr__(self, "_still_heading", heading_at_rest(tr)[0] if still else None)

    # --- structure --------------------------------------------------------------------
    @property
    def ordered_followers(self) -> tuple[Follower, ...]:
        return tuple(self.followers[i] for i in self._order)

    @property
    def names(self) -> tuple[str, ...]:
        return (self.leader_name,) + tuple(f.name for f in self.ordered_followers)

    @property
    def n_robots(self) -> int:
        return 1 + len(self.followers)

    @property
    def parent(self) -> np.ndarray:
        """Index of each robot's parent (-1 for the leader), shape (n_robots,)."""
        idx = {n: i for i, n in enumerate(self.names)}
        return np.array([-1] + [idx[f.leader] for f in self.ordered_followers])

    @property
    def depth(self) -> np.ndarray:
        """Links from the leader: 0 for the leader, 1 for its followers, ..."""
        par = self.parent
        depth = np.zeros(len(par), dtype=int)
        for i in range(1, len(par)):
            depth[i] = depth[par[i]] + 1
        return depth

    @property
    def levels(self) -> list[np.ndarray]:
        """Robot indices grouped by depth (the evaluation order of the references)."""
        d = self.depth
        return [np.flatnonzero(d == k) for k in range(d.max() + 1)]

    @property
    def distances(self) -> np.ndarray:
        """``l_ref`` per robot (nan for the leader)."""
        return np.array([np.nan] + [f.distance for f in self.ordered_followers])

    @property
    def bearings(self) -> np.ndarray:
        """``phi_ref`` per robot (nan for the leader)."""
        return np.array([np.nan] + [f.bearing for f in self.ordered_followers])

    @property
    def gains(self) -> tuple[FlatGains, ...]:
        return (self.leader_gains,) + tuple(f.gains for f in self.ordered_followers)

    @property
    def rho0(self) -> np.ndarray:
        """Gains per robot, shape (n_robots, 2)."""
        return np.array([g.rho0 for g in self.gains])

    @property
    def rho1(self) -> np.ndarray:
        return np.array([g.rho1 for g in self.gains])

    # --- references -------------------------------------------------------------------
    def planned_jets(self, t, order: int = 2) -> np.ndarray:
        """Planned position jets of every robot (leader-frame geometry).

        Parameters
        ----------
        t : array_like, shape (n,)
        order : int
            Highest derivative returned for every robot.

        Returns
        -------
        ndarray, shape (n, n_robots, 2, order + 1)
            Flat flags: the leader's plan, and each follower's slot computed
            from its parent's planned motion with the parent's heading.
        """
        return self._planned(t, order)[0]

    def _planned(self, t, order: int, headings: dict | None = None) -> tuple[np.ndarray, dict]:
        """:meth:`planned_jets`, and into ``headings`` every parent's heading jet (on ``t``)."""
        headings = {} if headings is None else headings
        if order < 1:  # the extension outside [t0, tf] needs the velocity
            return self._planned(t, 1, headings)[0][..., :1], headings
        shape = np.shape(t)
        t = np.asarray(t, dtype=float).reshape(-1)
        n = t.size
        # The plan's rest instants ride along as extra rows: near rest every heading is
        # the Taylor polynomial of its limit there (see _near_rest_headings).
        tc, stopping, lead = self._leader_flag(t, order, with_rests=True)
        reverse = np.where(path_direction(self.trajectory, tc) < 0, np.pi, 0.0)
        K = lead.shape[-1]
        out = np.empty(tc.shape + (self.n_robots, 2, order + 1))
        out[:, 0, :, :] = lead[..., : order + 1]
        par = self.parent
        full = {0: lead}  # every order, for the robots others follow
        for level in self.levels[1:]:
            # One heading per distinct parent (a level often has a single one: the leader).
            up, inv = np.unique(par[level], return_inverse=True)
            src = np.stack([full[q] for q in up], axis=-3)
            with np.errstate(all="ignore"):  # exact rates: 0/0 at rest, replaced by its limit
                theta = heading_jet(
                    src[..., 0, :],
                    src[..., 1, :],
                    v_floor=self.heading_floor,
                    stopping=stopping[..., None],
                    rest_tol=self._rest_tol,
                    rest_limits=self._chained,
                )
            if self._chained:
                _near_rest_headings(theta, src, tc, n, self.v_floor)
            theta[..., 0] += reverse[..., None]
            if self._still_heading is not None:
                theta[..., 0] = self._still_heading
            headings.update({int(q): theta[:n, jj] for jj, q in enumerate(up)})
            k = theta.shape[-1]
            followed = np.isin(level, par)
            if followed.any():  # every order (k, then nan: what this depth cannot provide)
                robots, j = level[followed], inv[followed]
                a = theta[..., j, :] + self.bearings[robots][..., None] * (np.arange(k) == 0)
                s, c = jet_sin_cos(a)
                l_ref = self.distances[robots][:, None]
                jets = np.full(tc.shape + (len(robots), 2, K), np.nan)
                jets[..., 0, :k] = src[..., j, 0, :k] - l_ref * c
                jets[..., 1, :k] = src[..., j, 1, :k] - l_ref * s
                full.update({r: jets[..., i, :, :] for i, r in enumerate(robots)})
                out[:, robots, :, :] = jets[..., : order + 1]
            if not followed.all():  # the others: only the orders returned
                _leaf_slots(
                    out,
                    level[~followed],
                    inv[~followed],
                    len(up) == 1,
                    theta,
                    src,
                    self.distances,
                    self.bearings,
                )
        out, tc = out[:n], tc[:n]
        _extend_outside(out, t, tc)
        return out.reshape(shape + out.shape[1:]), headings

    @property
    def heading_floor(self) -> float:
        """Speed (m/s) below which the planned headings' rates are regularised.

        ``v_floor`` (the default), or with :attr:`rest_feedforward`
        ``FEEDFORWARD_FLOOR**2 v_floor`` (1e-8 m/s): the tracking law then keeps its
        reference's turn rate down to ``FEEDFORWARD_FLOOR v_floor``
        (:func:`flatlab.tracking.reference_turn_rate`), and the slots of the robots that
        follow are built on a heading that turns with the plan until then. Where a
        heading is regularised a slot's direction swings to its parent's (by
        ``atan(kappa l)`` on a curve of curvature ``kappa``) in the last instants before
        rest; at 1e-8 m/s that is where the followers' feed-forward has long faded (at
        1e-5 m/s it asked them to spin on the spot), but the slots' flags are steep
        there: an adaptive integrator with tight tolerances (``solve_ivp``,
        python-control) crawls through them, which is why the option is off by default.
        """
        from .tracking import FEEDFORWARD_FLOOR

        return FEEDFORWARD_FLOOR**2 * self.v_floor if self.rest_feedforward else self.v_floor

    @property
    def _chained(self) -> bool:
        """Someone follows a follower: planned headings near rest then follow the limits.

        A first-level slot's heading is nobody's reference, so formations without
        chains keep the regularised heading rates near rest (see
        :func:`_near_rest_headings`).
        """
        return int(self.depth.max()) >= 2

    def planned_heading_jets(self, t, robot: int, order: int = 2) -> np.ndarray:
        """Jet of ``robot``'s planned heading as its followers' slots use it.

        The heading of its planned flat output (plus pi on reversed legs), with the
        heading rate regularised below ``v_floor``; in a formation with chains,
        near a rest instant, the exact heading, then the rest limit's Taylor
        polynomial (see :func:`_near_rest_headings`).

        Parameters
        ----------
        t : array_like, shape (n,)
            Times, s (outside ``[t0, tf]``: the heading at the end evaluated).
        robot : int
            Index in :attr:`names` order of a robot someone follows.
        order : int
            Highest derivative returned.

        Returns
        -------
        ndarray, shape (n, order + 1)
            nan for orders the robot's depth in a chain cannot provide.
        """
        t = np.asarray(t, dtype=float).reshape(-1)
        if robot not in set(self.parent.tolist()):
            raise ValueError(f"robot {robot} ({self.names[robot]!r}) is followed by nobody")
        theta = self._planned(t, max(order, 2))[1][robot]
        return theta[..., : order + 1]

    def _leader_flag(self, t: np.ndarray, order: int, with_rests: bool = False):
        """The leader's flag on ``t`` before the extension outside [t0, tf].

        Returns ``(tc, stopping, flag)``: the times the plan is evaluated at, where
        it comes to rest (headings at rest are limits), and the flag, shape
        ``t.shape + (2, top + 1)`` with every order the followers' headings need.
        ``with_rests`` (``t`` 1-D): the plan's rest instants are appended twice,
        as the end of a stop and as the start of the next motion.
        """
        if with_rests:
            tr = self.trajectory
            rests = getattr(tr, "rest_times", None)
            rests = np.unique(np.asarray([tr.t0, tr.tf] if rests is None else rests, float))
            # The end of a stop is evaluated an ulp earlier: a path made of legs gives the
            # rest instant itself to the leg that starts there.
            ends = np.nextafter(rests, -np.inf)
            tc, stopping, flag = self._leader_flag(np.concatenate([t, ends, rests]), order)
            stopping[t.size :] = np.arange(2 * rests.size) < rests.size
            return tc, stopping, flag
        tr = self.trajectory
        # Headings at rest come from the first non-zero derivative: keep every order the
        # polynomial has, plus one per link of the deepest chain; a followed follower's
        # heading rates at rest use up to ``degree`` more (jets.heading_jet's limits).
        depth = int(self.depth.max())
        top = max(order, tr.degree) + depth + max(depth - 1, 0) * tr.degree
        # Outside [t0, tf]: a plan that ends (or starts) moving is extended at constant
        # velocity and the slots follow it; one at rest holds every robot where it is.
        moving = self._ends_moving
        direct = ((t > tr.tf) & moving[1]) | ((t < tr.t0) & moving[0])
        tc = np.where(direct, t, np.clip(t, tr.t0, tr.tf))
        if callable(getattr(tr, "stopping", None)):  # a path that knows its stops
            stopping = path_stopping(tr, tc) & ~((tc >= tr.tf) & moving[1])
        else:
            # A rest in the second half of the plan is its final stop (the heading is then the
            # limit of the arriving motion), whatever the size of the move.
            stopping = (tc >= tr.t0 + 0.5 * tr.duration) & ~moving[1]
        return tc, stopping, tr.flag(tc, top)

    def _slot_basis(self, t, order: int = 2) -> tuple[np.ndarray, np.ndarray]:
        """The leader's flag and the jets of ``cos``/``sin`` of its planned heading.

        Every depth-1 slot is an affine function of them: with ``a = l cos(phi)``,
        ``b = l sin(phi)``, its flag is ``(P_x - a C + b S, P_y - b C - a S)``
        (eq. 10 with the angle-addition formulas), equal to :meth:`planned_jets`
        up to rounding. Used by the fused simulation kernel, which never stores
        per-robot references.

        Returns
        -------
        P : ndarray, shape (n, 2, order + 1)
        CS : ndarray, shape (n, 2, order + 1)
            ``CS[:, 0]`` the jet of ``cos(theta)``, ``CS[:, 1]`` of ``sin(theta)``.
        """
        shape = np.shape(t)
        t = np.asarray(t, dtype=float).reshape(-1)
        n = t.size
        tc, stopping, lead = self._leader_flag(t, order, with_rests=True)
        with np.errstate(all="ignore"):  # exact rates: 0/0 at rest, replaced by its limit
            theta = heading_jet(
                lead[..., 0, :],
                lead[..., 1, :],
                v_floor=self.heading_floor,
                stopping=stopping,
                rest_tol=self._rest_tol,
                rest_limits=self._chained,
            )
        if self._chained:
            _near_rest_headings(theta, lead, tc, n, self.v_floor)
        theta, lead, tc = theta[:n], lead[:n], tc[:n]
        theta[..., 0] += np.where(path_direction(self.trajectory, tc) < 0, np.pi, 0.0)
        if self._still_heading is not None:
            theta[..., 0] = self._still_heading
        s, c = jet_sin_cos(theta)
        P = np.ascontiguousarray(lead[..., : order + 1])
        CS = np.zeros(t.shape + (2, order + 1))  # (a leader alone may have fewer orders)
        k = min(order + 1, theta.shape[-1])
        CS[..., 0, :k], CS[..., 1, :k] = c[..., :k], s[..., :k]
        _extend_outside(P, t, tc)
        _extend_outside(CS, t, tc)
        return P.reshape(shape + P.shape[1:]), CS.reshape(shape + CS.shape[1:])

    def planned_references(self, t) -> np.ndarray:
        """Reference flags ``(F, F', F'')`` of all robots, shape (n, n_robots, 2, 3)."""
        return self.planned_jets(t, 2)

    def formation_errors(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance and bearing errors of every robot to its parent.

        Parameters
        ----------
        state : ndarray, shape (..., n_robots, >=3)

        Returns
        -------
        distance_error, bearing_error : ndarray, shape (..., n_robots)
            ``l - l_ref`` (m) and ``wrap(phi - phi_ref)`` (rad); 0 for the leader.
            The bearing is measured in :attr:`bearing_frame`.
        """
        return errors_from_terms(np.asarray(state, dtype=float), self._error_terms())

    def slot_errors(self, state: np.ndarray) -> np.ndarray:
        """Distance of every follower from its slot computed from the *actual* poses, m.

        The slot of eq. (10) is placed at the parent's actual position with the
        heading of :attr:`bearing_frame` (the parent's, or the follower's own), so a
        leader that ends on its goal with the wrong heading shows up here even when
        every follower tracks its planned reference. 0 for the leader.

        Parameters
        ----------
        state : ndarray, shape (..., n_robots, >=3)

        Returns
        -------
        ndarray, shape (..., n_robots)
        """
        state = np.asarray(state, dtype=float)
        par, frame, is_f, l_ref, phi_ref = self._error_terms()
        slots = slot_position(state[..., par, :2], state[..., frame, 2], l_ref, phi_ref)
        err = np.hypot(*np.moveaxis(state[..., :2] - slots, -1, 0))
        return np.where(is_f, err, 0.0)

    def _error_terms(self):
        """The per-robot constants of :meth:`formation_errors` (once for many calls)."""
        parent = self.parent
        par = np.where(parent < 0, 0, parent)
        frame = par if self.bearing_frame == "leader" else np.arange(self.n_robots)
        return par, frame, parent >= 0, np.nan_to_num(self.distances), np.nan_to_num(self.bearings)


def errors_from_terms(state: np.ndarray, terms) -> tuple[np.ndarray, np.ndarray]:
    """:meth:`Formation.formation_errors` given its :meth:`Formation._error_terms`."""
    par, frame, is_f, l_ref, phi_ref = terms
    dist, bear = separation_bearing(state[..., par, :2], state[..., :, :2], state[..., frame, 2])
    derr = np.where(is_f, dist - l_ref, 0.0)
    berr = np.where(is_f, wrap_angle(bear - phi_ref), 0.0)
    return derr, berr


def _near_rest_headings(theta, pos, tc, n, v_floor, rest_tol: float = 1e-12) -> None:
    """Headings near the plan's rest instants, in place: exact, then the limit's Taylor polynomial.

    Below ``v_floor`` :func:`~flatlab.jets.heading_jet` regularises the heading
    rate, so there the rates are no longer the derivatives of the heading, and a
    slot built on them drifts off the path its robot really drives: the robot
    ends along the true limit of its direction of motion. Where a motion (the
    leader's, or a followed follower's) is slower than ``v_floor`` and at rest at
    the nearest rest instant ``t_r``, its heading jet is therefore exact
    (``v_floor = 0``) down to ``_TAYLOR_SPEED * v_floor``; closer still, where
    exact rates would amplify the rounding left in a plan's ``p'``, it is the
    Taylor polynomial at ``t_r`` of the rest limit (the end of the stop before
    ``t_r``, the start of the next motion after it), differentiated exactly. Every
    order is then the derivative of the one below, and the slots end on the
    limit direction.

    ``theta`` (N, ..., K) and ``pos`` (N, ..., 2, K + 1) hold ``n`` samples at
    ``tc[:n]`` followed by the rest instants ``tc[n:]``, once as the end of a stop
    and once as the start of a motion (see ``Formation._leader_flag``).
    """
    r = (tc.size - n) // 2
    if r == 0 or n == 0:
        return
    rests = tc[n : n + r]
    d = tc[:n, None] - rests[None, :]
    i = np.argmin(np.abs(d), axis=1)
    s = d[np.arange(n), i]
    row = n + i + np.where(s > 0, r, 0)  # after t_r: the start of the next motion
    speed = np.hypot(pos[:n, ..., 0, 1], pos[:n, ..., 1, 1])
    rest_speed = np.hypot(pos[row, ..., 0, 1], pos[row, ..., 1, 1])
    moved = (s != 0).reshape((n,) + (1,) * (speed.ndim - 1))
    near = (speed < v_floor) & (rest_speed <= rest_tol) & moved
    if not near.any():
        return
    rows = np.flatnonzero(near.reshape(n, -1).any(axis=1))
    stop = (s[rows] < 0).reshape((-1,) + (1,) * (speed.ndim - 1))
    with np.errstate(all="ignore"):  # (rows closer to rest are replaced below)
        exact = heading_jet(pos[rows, ..., 0, :], pos[rows, ..., 1, :], stopping=stop)
    lim = theta[row[rows]]
    unknown = np.isnan(lim)  # orders this depth of a chain cannot provide: they stay nan
    lim = np.where(unknown, 0.0, lim)
    sp = s[rows].reshape((-1,) + (1,) * (lim.ndim - 2))
    K = theta.shape[-1]
    powers = [sp**q / math.factorial(q) for q in range(K)]
    taylor = np.empty_like(lim)
    for j in range(K):
        taylor[..., j] = sum(lim[..., j + q] * powers[q] for q in range(K - j))
    taylor[unknown] = np.nan
    close = (speed[rows] < _TAYLOR_SPEED * v_floor)[..., None]
    exact[..., 0] = theta[rows][..., 0]  # (the same; and reverse legs are handled outside)
    theta[rows] = np.where(near[rows][..., None], np.where(close, taylor, exact), theta[rows])


#: Below this share of ``v_floor`` (and near a rest instant) planned headings are the
#: Taylor polynomial of their rest limit (:func:`_near_rest_headings`). At 0.01 the exact
#: rates of a third-level parent's heading, just above it, amplified the rounding of its
#: planned velocity (about 1e-4 m/s there) into spurious turn rates of tens of rad/s.
_TAYLOR_SPEED = 0.1


#: Samples x robots per block of the followers' slot arithmetic: its temporaries stay
#: small enough to be reused instead of freshly mapped (page faults cost more than the
#: arithmetic on large arrays).
_BLOCK = 1 << 16


def _leaf_slots(out, robots, j, single, theta, src, distances, bearings) -> None:
    """Eq. (10) with jets for followers nobody follows, in time blocks, into ``out``.

    ``theta`` (n, parents, K) and ``src`` (n, parents, 2, K + 1) are the parents'
    heading and position jets, ``j`` each robot's parent among them (``single``:
    all the same one, broadcast instead of gathered).
    """
    width = out.shape[-1]
    mask = np.arange(width) == 0
    bear = bearings[robots][:, None] * mask
    l_ref = distances[robots][:, None]
    contiguous = np.all(np.diff(robots) == 1)
    idx = slice(robots[0], robots[-1] + 1) if contiguous else robots
    step = max(1, _BLOCK // len(robots))
    for lo in range(0, out.shape[0], step):
        blk = slice(lo, lo + step)
        th, p = (theta[blk, :1], src[blk, :1]) if single else (theta[blk][:, j], src[blk][:, j])
        s, c = jet_sin_cos(th[..., :width] + bear)
        out[blk, idx, 0, :] = p[..., 0, :width] - l_ref * c
        out[blk, idx, 1, :] = p[..., 1, :width] - l_ref * s


def _extend_outside(jets: np.ndarray, t: np.ndarray, tc: np.ndarray) -> None:
    """Outside [t0, tf] at an end where the plan rests, in place: every robot holds.

    ``jets`` has shape ``t.shape + (..., 2, K)``, ``tc`` (shape of ``t``) the
    times the plan was evaluated at (``t`` itself where the plan ends moving:
    those samples are left alone). Beyond a rest end the positions are those at
    the end and every derivative is zero.
    """
    d = t - tc
    if t.ndim != 1:
        _extend(jets, d)
        return
    rows = np.flatnonzero(d)  # only the samples outside (often none) are touched
    if rows.size:
        part = jets[rows]
        _extend(part, d[rows])
        jets[rows] = part


def _extend(jets: np.ndarray, d: np.ndarray) -> None:
    # Only rest ends get here (a plan that ends moving is evaluated directly). The
    # slots hold: a heading that is still turning in the limit (a plan whose
    # heading rate does not vanish with its speed) stops turning with the robot.
    outside = d.reshape(d.shape + (1,) * (jets.ndim - d.ndim - 1))
    jets[..., 1:] *= (outside == 0)[..., None]
