"""Planar kinematics of the two 2-link arms (spec section 1, the paper's eq. 1 corrected).

Origin midway between the bases; arm 1 (joints 1, 2) has its base at (+d2/2, 0) and holds the
right end of the load, arm 2 (joints 3, 4) has its base at (-d2/2, 0) and holds the left end::

    hand 1 = ( d2/2 + l1 c1 + l2 c12,  l1 s1 + l2 s12)
    hand 2 = (-d2/2 + l3 c3 + l4 c34,  l3 s3 + l4 s34)
    load centre = hand 1 - (d1/2, 0) = hand 2 + (d1/2, 0)

Hand Jacobians J_a = d(hand 1)/d(q1, q2), J_b = d(hand 2)/d(q3, q4), each 2x2, and their time
derivatives. ``p`` is any parameter set with ``l`` (4 lengths [m]), ``d1`` and ``d2`` [m].
Scalar ``math`` on the 2x2 blocks: it is several times faster than numpy for these sizes.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import UnreachableError
from .libm import *  # noqa: F403 - the C library's functions (libm.py)

#: |sin| of the elbow angle below which a point counts as singular (J^-1 ill-conditioned).
SINGULAR_SIN = 1e-3


def hand_xy(q, p) -> tuple[float, float, float, float]:
    """Hand positions as floats (x1, y1, x2, y2) [m] (the scalar core of ``hand_positions``)."""
    l1, l2, l3, l4 = p.l
    q1, q2, q3, q4 = q
    return (0.5 * p.d2 + l1 * math.cos(q1) + l2 * math.cos(q1 + q2),
            l1 * math.sin(q1) + l2 * math.sin(q1 + q2),
            -0.5 * p.d2 + l3 * math.cos(q3) + l4 * math.cos(q3 + q4),
            l3 * math.sin(q3) + l4 * math.sin(q3 + q4))


def hand_positions(q: np.ndarray, p) -> np.ndarray:
    """Hand positions, shape (2, 2): rows hand 1, hand 2; columns x, y [m]."""
    return np.array(hand_xy(q, p)).reshape(2, 2)


def load_centre_xy(q, p) -> tuple[float, float]:
    """Load centre (x_m, y_m) [m] as floats: the mean of the two hands' estimates.

    When the grasp holds both estimates coincide; the mean keeps the output defined while the
    arms approach or drift apart.
    """
    x1, y1, x2, y2 = hand_xy(q, p)
    return 0.5 * (x1 + x2), 0.5 * (y1 + y2)


def load_centre(q: np.ndarray, p) -> np.ndarray:
    """Load centre (x_m, y_m) [m], shape (2,): ``load_centre_xy`` as an array."""
    return np.array(load_centre_xy(q, p))


def arm_jacobian_entries(qa: float, qb: float, la: float,
                         lb: float) -> tuple[float, float, float, float]:
    """(j11, j12, j21, j22) [m/rad] of one arm's hand Jacobian, row by row (floats)."""
    sab, cab = sin(qa + qb), cos(qa + qb)
    return (-la * sin(qa) - lb * sab, -lb * sab, la * cos(qa) + lb * cab, lb * cab)


def arm_jacobian(qa: float, qb: float, la: float, lb: float) -> np.ndarray:
    """Jacobian of one arm's hand with respect to its two joints, shape (2, 2) [m/rad]."""
    return np.array(arm_jacobian_entries(qa, qb, la, lb)).reshape(2, 2)


def arm_jacobian_derivative_entries(qa: float, qb: float, qda: float, qdb: float, la: float,
                                    lb: float) -> tuple[float, float, float, float]:
    """Time derivative of ``arm_jacobian_entries``, row by row [m/(rad s)] (floats)."""
    sa, ca = sin(qa), cos(qa)
    sab, cab = sin(qa + qb), cos(qa + qb)
    wab = qda + qdb
    return (-la * ca * qda - lb * cab * wab, -lb * cab * wab,
            -la * sa * qda - lb * sab * wab, -lb * sab * wab)


def arm_jacobian_derivative(qa: float, qb: float, qda: float, qdb: float,
                            la: float, lb: float) -> np.ndarray:
    """Time derivative of ``arm_jacobian``, shape (2, 2) [m/(rad s)]."""
    return np.array(arm_jacobian_derivative_entries(qa, qb, qda, qdb, la, lb)).reshape(2, 2)


def arm_hand_acceleration(qa: float, qb: float, qda: float, qdb: float, qdda: float,
                          qddb: float, la: float, lb: float) -> tuple[float, float]:
    """One hand's acceleration J qdd + dJ/dt qd [m/s^2] as floats (x, y)."""
    j11, j12, j21, j22 = arm_jacobian_entries(qa, qb, la, lb)
    d11, d12, d21, d22 = arm_jacobian_derivative_entries(qa, qb, qda, qdb, la, lb)
    return (j11 * qdda + j12 * qddb + (d11 * qda + d12 * qdb),
            j21 * qdda + j22 * qddb + (d21 * qda + d22 * qdb))


def hand_jacobians(q: np.ndarray, p) -> tuple[np.ndarray, np.ndarray]:
    """(J_a, J_b), each shape (2, 2): hand velocity = J qd_arm."""
    l1, l2, l3, l4 = p.l
    return arm_jacobian(q[0], q[1], l1, l2), arm_jacobian(q[2], q[3], l3, l4)


def hand_jacobian_derivatives(q: np.ndarray, qd: np.ndarray, p) -> tuple[np.ndarray, np.ndarray]:
    """(dJ_a/dt, dJ_b/dt), each shape (2, 2)."""
    l1, l2, l3, l4 = p.l
    return (arm_jacobian_derivative(q[0], q[1], qd[0], qd[1], l1, l2),
            arm_jacobian_derivative(q[2], q[3], qd[2], qd[3], l3, l4))


def load_acceleration_xy(q, qd, qdd, p) -> tuple[float, float]:
    """Load acceleration a_m = mean of the hands' accelerations [m/s2] as floats (x, y)."""
    l1, l2, l3, l4 = p.l
    x1, y1 = arm_hand_acceleration(q[0], q[1], qd[0], qd[1], qdd[0], qdd[1], l1, l2)
    x2, y2 = arm_hand_acceleration(q[2], q[3], qd[2], qd[3], qdd[2], qdd[3], l3, l4)
    return 0.5 * (x1 + x2), 0.5 * (y1 + y2)


def load_acceleration(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, p) -> np.ndarray:
    """Load acceleration a_m = mean of the hands' accelerations [m/s2], shape (2,)."""
    return np.array(load_acceleration_xy(q, qd, qdd, p))


def arm_inverse_kinematics(x: float, y: float, base_x: float, la: float, lb: float,
                           elbow: float, arm: int) -> tuple[float, float]:
    """Closed-form inverse kinematics of one 2-link arm.

    Parameters
    ----------
    x, y : hand position [m].
    base_x : x of the arm's base [m] (the base lies on y = 0).
    la, lb : link lengths [m].
    elbow : +1 for the branch with sin(q_b) > 0 (arm 1 at q(0)), -1 for sin(q_b) < 0 (arm 2).
    arm : 1 or 2, named in the error message.

    Returns
    -------
    (q_a, q_b) [rad], each in (-pi, pi].

    Raises
    ------
    UnreachableError
        The point is outside the annulus the arm can reach, or at a singularity
        (|sin q_b| < SINGULAR_SIN).
    """
    dx, dy = x - base_x, y
    cb = (dx * dx + dy * dy - la * la - lb * lb) / (2.0 * la * lb)
    if not isfinite(cb) or abs(cb) > 1.0:
        raise UnreachableError(
            f"arm {arm} cannot reach ({x:.6g}, {y:.6g}) m: distance from its base "
            f"{math.hypot(dx, dy):.6g} m is outside [{abs(la - lb):.6g}, {la + lb:.6g}] m")
    sb = elbow * sqrt(max(0.0, 1.0 - cb * cb))
    if abs(sb) < SINGULAR_SIN:
        raise UnreachableError(
            f"arm {arm} is singular at ({x:.6g}, {y:.6g}) m: |sin q{2 * arm}| = {abs(sb):.3g} "
            f"< {SINGULAR_SIN}")
    qb = atan2(sb, cb)
    qa = atan2(dy, dx) - atan2(lb * sb, la + lb * cb)
    return qa, qb
