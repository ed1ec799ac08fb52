"""Reference trajectory: approach, semicircular carry, hold (spec section 4; paper eqs 32-37).

Cartesian path, all analytic (position, velocity, acceleration)::

    approach, 0 <= t < t_g (eqs 32-35), for each hand h = 1, 2 and each coordinate:
        x_h(t) = x_fh + (x_ih - x_fh) exp(-a t^2)
        dx_h   = (x_ih - x_fh) (-2 a t) exp(-a t^2)
        ddx_h  = (x_ih - x_fh) (4 a^2 t^2 - 2 a) exp(-a t^2)
    (x_ih, y_ih) = hands of q0 + dq_offset; grasp points
        x_f1 = x0 - r_m + d1/2,  x_f2 = x0 - r_m - d1/2,  y_f1 = y_f2 = y0

    carry, t_g <= t <= t_end = t_g + pi/phi (eqs 36-37 with theta from -pi to 0):
        x_m = x0 + r_m cos(theta),  y_m = y0 + r_m sin(theta),  hands at x_m +- d1/2, y_m
        "constant": theta = -pi + phi (t - t_g)          (the paper's; velocity jump r_m phi at t_g)
        "quintic":  theta = -pi + pi s(tau), tau = (t - t_g) / (pi/phi),
                    s = 10 tau^3 - 15 tau^4 + 6 tau^5  (zero speed and acceleration at both ends)

    hold, t > t_end: the final point, zero velocity and acceleration.  t < 0 is treated as t = 0.

The phase switches at t_g and t_end are time events: a time within the tolerance of
``timing.event_threshold`` below t_g (t_end) is already in the carry (the hold), so that every
FMI host's clock switches at the same communication point.

The exponential approach ends at t_g with a residual (x_i - x_f) exp(-a t_g^2) (4e-18 of the
distance for the defaults a = 10 1/s^2, t_g = 2 s), so the position is continuous to rounding.

Joint references, per arm with its 2x2 hand Jacobian J (det J = l_a l_b sin q_b)::

    q_arm = IK(hand),  qd_arm = J^-1 v,  qdd_arm = J^-1 (a - dJ/dt qd_arm)

arm 1 with its base at (+d2/2, 0), arm 2 at (-d2/2, 0). The elbow branch is the one of the start
posture q0 + dq_offset (sign of sin q2 and sin q4: +1 and -1 for the defaults), so that q_ref(0)
is that posture and the reference never asks an arm to flip its elbow through a singularity.

Angle continuity without state. ``atan2`` returns angles in (-pi, pi]; q3(0) = pi sits on its
branch cut, so a raw IK angle jumps by 2 pi as soon as the hand moves slightly. Each IK angle is
therefore shifted by the multiple of 2 pi that brings it closest to its start value
q_start = q0 + dq_offset, i.e. mapped into (q_start - pi, q_start + pi]. This map depends only on
the angle modulo 2 pi, so it is a function of t alone (``evaluate`` stays pure), and it is
continuous wherever the continuous joint path stays inside that window; the 2 pi cut has merely
been moved to q_start + pi, half a turn away from where the joint starts. The constructor checks
on its grid that no joint reaches that cut (no step of more than pi between grid points).
"""

from __future__ import annotations

import math

from typing import NamedTuple

import numpy as np

from .errors import InputError, UnreachableError
from .kinematics import (arm_inverse_kinematics, arm_jacobian_derivative_entries,
                         arm_jacobian_entries, hand_positions)
from .libm import *  # noqa: F403 - the C library's functions (libm.py)
from .params import TrajectoryParams
from .timing import event_threshold

TWO_PI = 2.0 * math.pi

#: The order of ``Reference.values``: (name, length), as the FMU's output buffer takes it.
VALUES = (("q_ref", 4), ("qd_ref", 4), ("qdd_ref", 4), ("x_load_ref", 1), ("y_load_ref", 1))

#: Spacing of the reachability / continuity grid of the constructor [s].
CHECK_STEP = 1e-3

#: Memo of the constructor's path check, TrajectoryParams -> (q_ref low, q_ref high), each
#: (4,) [rad]. The check is a pure function of the (frozen, hashable) parameters and costs
#: ~40 ms (8000 grid points), which every FMU instantiation would pay again; the arrays are
#: only ever copied out. Failed checks are not stored (they raise again). At most
#: _PATH_MEMO_SIZE entries.
_PATH_MEMO: dict = {}
_PATH_MEMO_SIZE = 32


class ReferencePoint(NamedTuple):
    """One point of the reference: joint values (each shape (4,)) and the load centre."""

    q_ref: np.ndarray    # joint angles [rad]
    qd_ref: np.ndarray   # joint speeds [rad/s]
    qdd_ref: np.ndarray  # joint accelerations [rad/s2]
    x_load_ref: float    # load centre x [m] (mean of the two hand references)
    y_load_ref: float    # load centre y [m]


def _nearest_turn(angle: float, anchor: float) -> float:
    """``angle`` + 2 pi k, with k the integer that brings it into (anchor - pi, anchor + pi]."""
    return angle + TWO_PI * math.floor((anchor - angle) / TWO_PI + 0.5)


def _arm_angles(x: float, y: float, base_x: float, la: float, lb: float, elbow: float,
                arm: int, anchor_a: float, anchor_b: float) -> tuple[float, float]:
    """(q_a, q_b) [rad] of one arm for a hand position: IK, unwrapped near the anchors."""
    qa, qb = arm_inverse_kinematics(x, y, base_x, la, lb, elbow, arm)
    return _nearest_turn(qa, anchor_a), _nearest_turn(qb, anchor_b)


def _arm_reference(x: float, y: float, vx: float, vy: float, ax: float, ay: float,
                   base_x: float, la: float, lb: float, elbow: float, arm: int,
                   anchor_a: float, anchor_b: float) -> tuple:
    """(q_a, q_b, qd_a, qd_b, qdd_a, qdd_b) of one arm for a hand position, velocity, accel."""
    qa, qb = _arm_angles(x, y, base_x, la, lb, elbow, arm, anchor_a, anchor_b)
    j11, j12, j21, j22 = arm_jacobian_entries(qa, qb, la, lb)
    inv_det = 1.0 / (j11 * j22 - j12 * j21)        # = 1 / (la lb sin qb), IK keeps it finite
    qda = (j22 * vx - j12 * vy) * inv_det
    qdb = (j11 * vy - j21 * vx) * inv_det
    # qdd = J^-1 (a - dJ/dt qd)
    d11, d12, d21, d22 = arm_jacobian_derivative_entries(qa, qb, qda, qdb, la, lb)
    rx = ax - (d11 * qda + d12 * qdb)
    ry = ay - (d21 * qda + d22 * qdb)
    qdda = (j22 * rx - j12 * ry) * inv_det
    qddb = (j11 * ry - j21 * rx) * inv_det
    return qa, qb, qda, qdb, qdda, qddb


def _carry_angle(t: float, path: tuple) -> tuple:
    """(theta [rad], dtheta [rad/s], ddtheta [rad/s2]) of the carry at t >= t_g, with the
    constants ``Reference._path``."""
    hold_from, quintic, phi, t_grasp, T = path[10], path[11], path[12], path[13], path[14]
    if t >= hold_from:
        return 0.0, 0.0, 0.0
    if not quintic:
        return -math.pi + phi * (t - t_grasp), phi, 0.0
    tau = (t - t_grasp) / T
    s = tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau))
    ds = 30.0 * tau * tau * (1.0 + tau * (-2.0 + tau))
    dds = 60.0 * tau * (1.0 + tau * (-3.0 + 2.0 * tau))
    return -math.pi + math.pi * s, math.pi * ds / T, math.pi * dds / (T * T)


def _hand_values(t: float, path: tuple) -> tuple:
    """``Reference._hands``: the hands' positions, velocities, accelerations at t as 12
    scalars, with the constants ``Reference._path`` (a function, so that trajectory.pxd can
    type it)."""
    if t < path[0]:
        a = path[1]
        xi1, yi1, xi2, yi2, xf1, yf1, xf2, yf2 = path[2:10]
        e = exp(-a * t * t)
        fv = -2.0 * a * t * e
        fa = (4.0 * a * a * t * t - 2.0 * a) * e
        d1, d2, d3, d4 = xi1 - xf1, yi1 - yf1, xi2 - xf2, yi2 - yf2
        return (xf1 + d1 * e, yf1 + d2 * e, xf2 + d3 * e, yf2 + d4 * e,
                d1 * fv, d2 * fv, d3 * fv, d4 * fv,
                d1 * fa, d2 * fa, d3 * fa, d4 * fa)
    th, thd, thdd = _carry_angle(t, path)
    c, s = cos(th), sin(th)
    r, x0, y0, h = path[15], path[16], path[17], path[18]
    xm, ym = x0 + r * c, y0 + r * s
    vx, vy = -r * s * thd, r * c * thd
    ax = -r * c * thd * thd - r * s * thdd
    ay = -r * s * thd * thd + r * c * thdd
    return (xm + h, ym, xm - h, ym, vx, vy, vx, vy, ax, ay, ax, ay)


def _joint_values(hands: tuple, arms: tuple) -> tuple:
    """``Reference.values`` as 14 floats from the 12 hand scalars of ``Reference._hands`` and
    the arms' constants ``Reference._arms`` (half_d2, l1..l4, the two elbow signs, the four
    start angles) (a function, so that trajectory.pxd can type it)."""
    x1, y1, x2, y2, vx1, vy1, vx2, vy2, ax1, ay1, ax2, ay2 = hands
    half_d2, l1, l2, l3, l4, elbow1, elbow2, st1, st2, st3, st4 = arms
    qa1, qb1, qda1, qdb1, qdda1, qddb1 = _arm_reference(x1, y1, vx1, vy1, ax1, ay1, half_d2, l1,
                                                        l2, elbow1, 1, st1, st2)
    qa2, qb2, qda2, qdb2, qdda2, qddb2 = _arm_reference(x2, y2, vx2, vy2, ax2, ay2, -half_d2,
                                                        l3, l4, elbow2, 2, st3, st4)
    return (qa1, qb1, qa2, qb2, qda1, qdb1, qda2, qdb2, qdda1, qddb1, qdda2, qddb2,
            0.5 * (x1 + x2), 0.5 * (y1 + y2))


class Reference:
    """The joint reference of both arms, a pure function of time.

    Parameters
    ----------
    params : TrajectoryParams

    Raises
    ------
    UnreachableError
        Some point of the path on a 1 ms grid over [0, t_end] is outside an arm's reach or
        singular (message names the time and the arm), or a joint would wrap by 2 pi.
    """

    def __init__(self, params: TrajectoryParams) -> None:
        p = params
        self.params = p
        self.t_grasp = p.t_grasp
        self.t_end = p.t_end
        self._carry_from = event_threshold(p.t_grasp)    # carry for t >= this (time event)
        self._hold_from = event_threshold(p.t_end)       # hold for t >= this
        self._duration = math.pi / p.phi
        self._quintic = p.time_scaling == "quintic"
        self._l = tuple(p.l)
        self._half_d1 = 0.5 * p.d1
        self._half_d2 = 0.5 * p.d2
        self._start = tuple(float(a) + float(d) for a, d in zip(p.q0, p.dq_offset))
        s2, s4 = math.sin(self._start[1]), math.sin(self._start[3])
        if s2 == 0.0 or s4 == 0.0:
            raise UnreachableError(
                f"reference unreachable at t=0 s: the start posture q0 + dq_offset = "
                f"{self._start} is singular (sin q2 = {s2:.3g}, sin q4 = {s4:.3g})")
        self._elbow = (math.copysign(1.0, s2), math.copysign(1.0, s4))
        # _joint_values' constants: base x of arm 1 (arm 2's is its negative), the links, the
        # elbow branches and the start angles
        self._arms = (self._half_d2, *(float(v) for v in self._l), *self._elbow,
                      *self._start)
        hands = hand_positions(np.array(self._start), p)
        self._hand_start = (float(hands[0, 0]), float(hands[0, 1]),
                            float(hands[1, 0]), float(hands[1, 1]))
        x_grasp = p.x0 - p.r_m
        self._hand_grasp = (x_grasp + self._half_d1, p.y0, x_grasp - self._half_d1, p.y0)
        # _hand_values' constants: the approach (its end, rate, start and grasp points), the
        # carry (its end, time scaling, phi, t_g, duration, radius, centre) and half of d1
        self._path = (self._carry_from, float(p.approach_rate), *self._hand_start,
                      *self._hand_grasp, self._hold_from, self._quintic, float(p.phi),
                      float(self.t_grasp), self._duration, float(p.r_m), float(p.x0),
                      float(p.y0), self._half_d1)
        checked = _PATH_MEMO.get(p)
        if checked is None:
            checked = self._check_path()
            if len(_PATH_MEMO) < _PATH_MEMO_SIZE:
                _PATH_MEMO[p] = checked
        self._lo, self._hi = checked

    # --- Cartesian path ---------------------------------------------------------------------

    def _carry_angle(self, t: float) -> tuple[float, float, float]:
        """(theta [rad], dtheta [rad/s], ddtheta [rad/s2]) of the carry at t >= t_g."""
        return _carry_angle(t, self._path)

    def _hands(self, t: float) -> tuple:
        """Hand 1 and hand 2 position, velocity, acceleration as 12 scalars.

        Order: x1, y1, x2, y2, vx1, vy1, vx2, vy2, ax1, ay1, ax2, ay2 (SI units).
        """
        return _hand_values(t, self._path)

    def hand_reference(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Hand positions, velocities, accelerations at t, each shape (2, 2) (rows: hands)."""
        t = float(t)
        if not math.isfinite(t):
            raise InputError(f"t={t!r} is invalid: time must be finite")
        v = self._hands(max(t, 0.0))
        return (np.array(v[0:4]).reshape(2, 2), np.array(v[4:8]).reshape(2, 2),
                np.array(v[8:12]).reshape(2, 2))

    # --- joint reference --------------------------------------------------------------------

    def evaluate(self, t: float) -> ReferencePoint:
        """The reference at time t [s] (t < 0 is treated as 0, t > t_end holds the end).

        Raises
        ------
        InputError
            t is not finite.
        UnreachableError
            The point is outside an arm's reach or singular ("reference unreachable at
            t=... s: arm N ...").
        """
        v = self.values(t)
        return ReferencePoint(np.array(v[0:4]), np.array(v[4:8]), np.array(v[8:12]), v[12],
                              v[13])

    def values(self, t: float) -> tuple:
        """``evaluate(t)`` as 14 floats: q_ref (4), qd_ref (4), qdd_ref (4) [rad, rad/s,
        rad/s2], x_load_ref, y_load_ref [m]: one tuple for an FMU's output buffer."""
        t = float(t)
        if not math.isfinite(t):
            raise InputError(f"t={t!r} is invalid: time must be finite")
        return self._values(max(t, 0.0))

    def _values(self, t: float) -> tuple:
        try:
            return _joint_values(self._hands(t), self._arms)
        except UnreachableError as exc:
            raise UnreachableError(f"reference unreachable at t={t:.6g} s: {exc}") from exc

    def _angles(self, t: float) -> tuple:
        """q_ref at t as 4 floats: the position part of ``_values`` (for the path check)."""
        x1, y1, x2, y2 = self._hands(t)[:4]
        l1, l2, l3, l4 = self._l
        st = self._start
        try:
            a1 = _arm_angles(x1, y1, self._half_d2, l1, l2, self._elbow[0], 1, st[0], st[1])
            a2 = _arm_angles(x2, y2, -self._half_d2, l3, l4, self._elbow[1], 2, st[2], st[3])
        except UnreachableError as exc:
            raise UnreachableError(f"reference unreachable at t={t:.6g} s: {exc}") from exc
        return a1 + a2

    def _check_path(self) -> tuple[np.ndarray, np.ndarray]:
        """Evaluate on a CHECK_STEP grid over [0, t_end] (plus t_g, t_end); return q_ref range.

        A step of more than pi between neighbouring grid points can only be a 2 pi wrap (the
        joints move far less than pi in 1 ms), i.e. a joint reached q_start +- pi.
        """
        n = int(math.ceil(self.t_end / CHECK_STEP))
        times = sorted({k * CHECK_STEP for k in range(n)} | {self.t_grasp, self.t_end})
        q = np.empty((len(times), 4))
        for i, t in enumerate(times):
            q[i] = self._angles(t)
        jumps = np.abs(np.diff(q, axis=0)) > math.pi
        if jumps.any():
            i, j = np.argwhere(jumps)[0]
            raise UnreachableError(
                f"reference not continuous at t={times[i + 1]:.6g} s: joint {j + 1} moves "
                f"more than pi from its start {self._start[j]:.6g} rad, where the stateless "
                "unwrapping wraps it by 2 pi")
        return q.min(axis=0), q.max(axis=0)

    def q_ref_range(self) -> tuple[np.ndarray, np.ndarray]:
        """(lowest, highest) q_ref over [0, t_end] on the 1 ms grid, each shape (4,) [rad]."""
        return self._lo.copy(), self._hi.copy()
