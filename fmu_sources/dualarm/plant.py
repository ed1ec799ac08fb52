"""The robot plant: eq. (9) integrated by classical RK4 with equal substeps, inputs held.

State x = (q, qd), x' = (qd, qdd(q, qd, tau, tau_dist, m)) with qdd from
``dynamics`` (the implicit eq. 9, solved in closed form when the grasp forces act). One
communication step [t, t + h) is split into ``n_substeps`` equal RK4 substeps; tau, tau_dist
and the load mass are held constant over the whole step (zero-order hold, as the master
delivers them). Whether the grasp forces act is decided once per substep from its start time,
by the time-event rule of ``timing`` (a time within its tolerance below t_g counts as at t_g,
so that every host's clock switches at the same step), so no RK4 substep straddles the switch
when t_g is a communication point.

Outputs after ``step``: q, qd at t + h, and qdd, F, slip_margin evaluated at t + h with the held
inputs (one more forward-dynamics solve), load_position from the kinematics. Before the grasp
(F = 0) slip_margin is reported as (0, 0): there is no grip to slip. (With F = 0 the formula
would give -m g / 2, a meaningless alarm for a load that is still resting on its support.)

The warm start of the grasp solve is the last solved qdd: it picks which branch of the grasp-force
kink is tried first (and, where eq. 9 has two solutions, the one taken), so runs repeat bit for bit
only with it; it is part of the plant state (``get_state``).

Speed: ``step`` is the hot loop of every run (17 forward-dynamics solves per step with 4
substeps), so the RK4 stages are unrolled on scalars (``rk4_values``) and call the forward
dynamics on scalars (``dynamics.forward_scalars``; the compiled build passes C doubles, see
plant.pxd).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from . import kinematics
from .dynamics import (constants, forward_dynamics_values, forward_scalars,
                       slip_margin_values)
from .errors import DivergenceError, InputError, ParameterError
from .timing import check_step_size, event_threshold

_STATE_VECTORS = ("q", "qd", "qdd", "F", "slip_margin")

#: (name, size) of the outputs in the order of ``RobotPlant.output_values``.
OUTPUTS = (("q", 4), ("qd", 4), ("qdd", 4), ("load_position", 2), ("F", 4), ("slip_margin", 2))


def _input_vector(name: str, x) -> list:
    """x as a list of 4 Python floats; InputError naming the entry (1-based) if not finite."""
    v = x.tolist() if isinstance(x, np.ndarray) else [float(e) for e in x]
    if len(v) != 4:
        raise InputError(f"{name} must have 4 entries, got {len(v)}")
    if not math.isfinite(sum(v)):       # one test for the common case; locate only on failure
        for i, e in enumerate(v):
            if not math.isfinite(e):
                raise InputError(f"{name}[{i + 1}]={e!r} is not finite")
    return v


def _load_mass(load_mass) -> float:
    m = float(load_mass)
    if not math.isfinite(m):
        raise InputError(f"load_mass={m!r} is not finite")
    if m < 0.0:
        raise InputError(f"load_mass={m!r} is invalid: must be >= 0")
    return m


class RobotPlant:
    """Fixed-step RK4 integrator of the dual-arm robot.

    Parameters
    ----------
    params : RobotParams.
    n_substeps : RK4 substeps per communication step (>= 1).

    Attributes (read-only, fresh numpy arrays on each access)
    ----------
    q, qd : (4,) [rad], [rad/s] at ``t``.
    qdd : (4,) [rad/s^2] and F : (4,) [N], [F1, F_s1y, F2, F_s2y], at ``t`` with the last inputs.
    slip_margin : (2,) [N], mu F_i - sqrt(F_siy^2 + (m g / 2)^2); (0, 0) before the grasp.
    load_position : (2,) [m], the load centre (kinematics.load_centre).
    t : float [s], time of the outputs.  grasped : bool, whether F acts at ``t``.
    """

    def __init__(self, params, n_substeps: int = 4) -> None:
        if isinstance(n_substeps, bool) or not isinstance(n_substeps, int) or n_substeps < 1:
            raise ParameterError(f"n_substeps={n_substeps!r} is invalid: must be an integer >= 1")
        self.params = params
        self.n_substeps = n_substeps
        self._c = constants(params)
        self._grasp_from = event_threshold(params.t_grasp)     # grasped: t >= this
        self.reset()

    # --- outputs ------------------------------------------------------------------------

    @property
    def q(self) -> np.ndarray:
        return np.array(self._q)

    @property
    def qd(self) -> np.ndarray:
        return np.array(self._qd)

    @property
    def qdd(self) -> np.ndarray:
        return np.array(self._qdd)

    @property
    def F(self) -> np.ndarray:
        return np.array(self._F)

    @property
    def slip_margin(self) -> np.ndarray:
        return np.array(self._slip)

    @property
    def load_position(self) -> np.ndarray:
        return kinematics.load_centre(self._q, self.params)

    def output_values(self) -> list:
        """All outputs as one list of 20 floats, in the order of ``OUTPUTS``: q, qd, qdd (4
        each), load_position (2), F (4), slip_margin (2). One call instead of six arrays, for
        the FMU's output buffer."""
        return [*self._q, *self._qd, *self._qdd,
                *kinematics.load_centre_xy(self._q, self.params), *self._F, *self._slip]

    @property
    def t(self) -> float:
        return self._t

    @property
    def grasped(self) -> bool:
        return self._grasped

    # --- life cycle ---------------------------------------------------------------------

    def reset(self) -> None:
        """State := (q0, qd0) at t = 0; outputs at t = 0 with zero torques, nominal load mass."""
        p = self.params
        self._q = [float(v) for v in p.q0]
        self._qd = [float(v) for v in p.qd0]
        self._qdd = None                # no warm start yet
        self.initialize(0.0, (0.0,) * 4, (0.0,) * 4, p.load_mass)

    def initialize(self, t0: float, tau, tau_dist, load_mass: float) -> None:
        """Compute the outputs (qdd, F, slip_margin) at t0 for these inputs; q, qd unchanged."""
        t0 = float(t0)
        if not math.isfinite(t0):
            raise InputError(f"t0={t0!r} is not finite")
        tau = _input_vector("tau", tau)
        tau_dist = _input_vector("tau_dist", tau_dist)
        m = _load_mass(load_mass)
        u = [a - b for a, b in zip(tau, tau_dist)]
        try:
            self._outputs(t0, self._q, self._qd, u, m, self._qdd)
        except DivergenceError as exc:
            raise DivergenceError(f"plant initialize at t={t0!r} s: {exc}") from exc

    def step(self, t: float, h: float, tau, tau_dist, load_mass: float) -> None:
        """Advance [t, t + h) with the inputs held; outputs at t + h.

        Raises
        ------
        InputError
            Non-finite t, tau, tau_dist or load_mass; load_mass < 0; h not > 0.
        DivergenceError
            Eq. (9) has no solution, or the new state is non-finite or has |qd_i| >
            max_joint_speed.
            The plant keeps its state of time t in that case.
        """
        t, h = float(t), float(h)
        if not math.isfinite(t):
            raise InputError(f"t={t!r} is not finite")
        if not (h > 0.0 and math.isfinite(h)):
            check_step_size(h, "step size h")           # raises TimingError (an InputError)
        tau = _input_vector("tau", tau)
        tau_dist = _input_vector("tau_dist", tau_dist)
        m = _load_mass(load_mass)

        n = self.n_substeps
        u = (tau[0] - tau_dist[0], tau[1] - tau_dist[1], tau[2] - tau_dist[2],
             tau[3] - tau_dist[3])
        try:
            q, qd, guess = rk4_values(self._c.values, self._q, self._qd, u, m, t, h / n, n,
                                      self._grasp_from, self._qdd)
            t_end = t + h
            self._check_state(t_end, q, qd)
            self._outputs(t_end, q, qd, u, m, guess)
        except DivergenceError as exc:
            raise DivergenceError(f"plant step from t={t!r} s (h={h!r} s): {exc}") from exc
        except (ValueError, OverflowError) as exc:
            # An RK4 stage that overflowed (math.cos(inf): "math domain error") is divergence
            # of the state, not a bad input.
            raise DivergenceError(f"plant step from t={t!r} s (h={h!r} s): the state "
                                  f"overflowed inside the step ({exc})") from exc
        self._q, self._qd = q, qd

    def grasped_at(self, t: float) -> bool:
        """Whether the grasp forces act at time t (the time-event rule of ``step``)."""
        return t >= self._grasp_from

    def evaluate(self, t: float, q, qd, tau, tau_dist, load_mass: float,
                 grasped: bool) -> list:
        """Model exchange: make (q, qd) the state at t, compute the outputs there, and return
        the state derivative [qd, qdd] (8 floats).

        qdd is the forward dynamics every RK4 stage of ``step`` solves, warm-started by the last
        solved qdd. ``grasped`` is given by the caller (the ME FMU's discrete state, switched
        by its time event at t_grasp), not by the time rule, so an integrator that evaluates
        at t_grasp before the event sees the dynamics without the grasp.
        Raises InputError (non-finite values) and DivergenceError as ``step`` does.
        """
        t = float(t)
        q, qd = _input_vector("q", q), _input_vector("qd", qd)
        tau = _input_vector("tau", tau)
        tau_dist = _input_vector("tau_dist", tau_dist)
        m = _load_mass(load_mass)
        u = [a - b for a, b in zip(tau, tau_dist)]
        try:
            self._check_state(t, q, qd)
            self._outputs(t, q, qd, u, m, self._qdd, bool(grasped))
        except DivergenceError as exc:
            raise DivergenceError(f"plant evaluate at t={t!r} s: {exc}") from exc
        self._q, self._qd = q, qd
        return [*qd, *self._qdd]

    def _outputs(self, t, q, qd, u, m, guess, grasped=None) -> None:
        """qdd, F and slip_margin at t for the state (q, qd) and u = tau - tau_dist (grasped:
        by the time rule unless given)."""
        if grasped is None:
            grasped = t >= self._grasp_from
        qdd, F, _ = forward_dynamics_values(self._c.values, q, qd, u, m, grasped, guess)
        # One sum for the common case; then each value (a sum of finite values can overflow,
        # and math.fsum raises on inf - inf rather than returning nan).
        if not math.isfinite(sum(qdd) + sum(F)) and not all(map(math.isfinite, (*qdd, *F))):
            raise DivergenceError(f"acceleration or grasp force is not finite at t={t!r} s "
                                  f"(qdd={list(qdd)}, F={list(F)})")
        if grasped:
            slip = slip_margin_values(F, m, self._c.mu, self._c.g)
        else:
            slip = [0.0, 0.0]
        self._qdd, self._F, self._slip, self._t, self._grasped = qdd, F, slip, t, grasped

    def _check_state(self, t, q, qd) -> None:
        if not math.isfinite(sum(q) + sum(qd)):
            for name, v in (("q", q), ("qd", qd)):
                for i, e in enumerate(v):
                    if not math.isfinite(e):
                        raise DivergenceError(f"joint {i + 1}: {name}[{i + 1}]={e!r} is not "
                                              f"finite at t={t!r} s")
        vmax = self.params.max_joint_speed
        if max(qd) > vmax or min(qd) < -vmax:
            for i, e in enumerate(qd):
                if abs(e) > vmax:
                    raise DivergenceError(
                        f"joint {i + 1}: speed qd[{i + 1}]={e!r} rad/s exceeds "
                        f"max_joint_speed={vmax!r} rad/s at t={t!r} s")

    # --- state --------------------------------------------------------------------------

    def get_state(self) -> dict:
        """Everything that determines the future and the outputs, as copies.

        Keys: q, qd, qdd (also the warm start of the grasp solve), F (4,); slip_margin (2,); t (float,
        the time of the outputs; ``grasped`` follows from it).
        """
        return {"q": self.q, "qd": self.qd, "qdd": self.qdd, "F": self.F,
                "slip_margin": self.slip_margin, "t": self._t}

    def set_state(self, state: dict) -> None:
        """Restore a ``get_state`` result bit for bit."""
        missing = [k for k in (*_STATE_VECTORS, "t") if k not in state]
        if missing:
            raise InputError(f"plant state lacks {missing}")
        values = {}
        for k in _STATE_VECTORS:
            v = np.asarray(state[k], dtype=float).ravel().tolist()
            size = 2 if k == "slip_margin" else 4
            if len(v) != size:
                raise InputError(f"plant state {k} must have {size} entries, got {len(v)}")
            values[k] = v
        self._q, self._qd, self._qdd = values["q"], values["qd"], values["qdd"]
        self._F, self._slip = values["F"], values["slip_margin"]
        self._t = float(state["t"])
        self._grasped = self._t >= self._grasp_from


def rk4_values(k: tuple, q: Sequence[float], qd: Sequence[float], u: Sequence[float], m: float,
               t: float, hs: float, n: int, t_switch: float,
               guess: Sequence[float] | None) -> tuple[list, list, tuple]:
    """``n`` classical RK4 substeps of ``hs`` [s] from (q, qd) at time ``t`` with u and m held,
    ``RobotPlant.step``'s integrator: (q, qd, the last solved qdd).

    k, u, m, guess as in ``dynamics.forward_dynamics_values`` (guess: the warm start of the first
    solve; every later solve starts from the one before). The grasp forces act in a substep
    when its start time ``t + i hs`` is >= ``t_switch``. Unrolled on scalars, x = (q, w = qd):
    stage i has q_i = q + c_i hs w_(i-1), w_i = w + c_i hs a_(i-1), a_i = qdd(q_i, w_i).
    Raises DivergenceError as ``forward_dynamics_values``, and ValueError or OverflowError when
    a stage overflows (math.cos(inf)).
    """
    half, sixth = 0.5 * hs, hs / 6.0
    q1, q2, q3, q4 = q
    w1, w2, w3, w4 = qd
    u1, u2, u3, u4 = u
    guessed = guess is not None
    g1, g2, g3, g4 = guess if guessed else (0.0, 0.0, 0.0, 0.0)
    for i in range(n):
        grasped = t + i * hs >= t_switch
        a11, a12, a13, a14, f1, fs1, f2, fs2, branches = forward_scalars(
            k, q1, q2, q3, q4, w1, w2, w3, w4, u1, u2, u3, u4, m, grasped, guessed,
            g1, g2, g3, g4)
        x1, x2, x3, x4 = w1 + half * a11, w2 + half * a12, w3 + half * a13, w4 + half * a14
        a21, a22, a23, a24, f1, fs1, f2, fs2, branches = forward_scalars(
            k, q1 + half * w1, q2 + half * w2, q3 + half * w3, q4 + half * w4,
            x1, x2, x3, x4, u1, u2, u3, u4, m, grasped, True, a11, a12, a13, a14)
        y1, y2, y3, y4 = w1 + half * a21, w2 + half * a22, w3 + half * a23, w4 + half * a24
        a31, a32, a33, a34, f1, fs1, f2, fs2, branches = forward_scalars(
            k, q1 + half * x1, q2 + half * x2, q3 + half * x3, q4 + half * x4,
            y1, y2, y3, y4, u1, u2, u3, u4, m, grasped, True, a21, a22, a23, a24)
        z1, z2, z3, z4 = w1 + hs * a31, w2 + hs * a32, w3 + hs * a33, w4 + hs * a34
        a41, a42, a43, a44, f1, fs1, f2, fs2, branches = forward_scalars(
            k, q1 + hs * y1, q2 + hs * y2, q3 + hs * y3, q4 + hs * y4,
            z1, z2, z3, z4, u1, u2, u3, u4, m, grasped, True, a31, a32, a33, a34)
        g1, g2, g3, g4, guessed = a41, a42, a43, a44, True
        q1 += sixth * (w1 + 2.0 * (x1 + y1) + z1)
        q2 += sixth * (w2 + 2.0 * (x2 + y2) + z2)
        q3 += sixth * (w3 + 2.0 * (x3 + y3) + z3)
        q4 += sixth * (w4 + 2.0 * (x4 + y4) + z4)
        w1 += sixth * (a11 + 2.0 * (a21 + a31) + a41)
        w2 += sixth * (a12 + 2.0 * (a22 + a32) + a42)
        w3 += sixth * (a13 + 2.0 * (a23 + a33) + a43)
        w4 += sixth * (a14 + 2.0 * (a24 + a34) + a44)
    return [q1, q2, q3, q4], [w1, w2, w3, w4], (g1, g2, g3, g4) if guessed else guess
