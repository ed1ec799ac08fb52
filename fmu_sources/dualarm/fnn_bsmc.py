"""FNN-BSMC: the BSMC law with an adaptive RBF estimate of K and fuzzy gains (the paper's eq. 26).

Law, eq. (26): the sliding-mode law of ``sliding_mode`` (M-dot z2 included unless ``mdot_term``
is off)::

    tau = -( s (z1' z2) / (s's + sigma) + c2 sw(s) + lam z1_dot + f_hat(Z) + M_dot z2
             - M alpha_dot )

with f_hat(Z) = W_hat' H(Z) (eqs 22-25, see ``rbf``), Z = [q; qd; qdd_ref], W_hat(0) = 0, and the
adaptation, eq. (30) with sigma-modification::

    dW_hat/dt = Gamma (H(Z) s' - delta W_hat)

Gains: (c1_raw, c2_raw) from the Mamdani modifier (``fuzzy``) on e = q1 - q1_ref and
de/dt = qd1 - qd1_ref, low-pass filtered with time constant T (exact discretisation of
T c_dot = c_raw - c over the step h, c_raw held)::

    c <- c + (1 - exp(-h / T)) (c_raw - c)          (T = 0: c = c_raw)

On the first step after ``reset`` the filter starts at the raw value. With the modifier off,
c1 = c1_nominal and c2 = c2_nominal. The gains apply to all four joints. M is the nominal model
of ``params.robot`` at the measured q.

Sampling of ``step(t, h, ...)``, with the inputs of the communication point t_k:

1. the gains: c_raw(t_k), then the filter update above, giving the gains in force at t_k;
2. the torque tau_k from W_hat_k and those gains (held over [t_k, t_k + h) by the caller);
3. the weights advance by explicit Euler over h with H and s of t_k:
   W_hat_(k+1) = W_hat_k + h Gamma (H_k s_k' - delta W_hat_k).

The outputs are ControllerOutput(tau_k, s_k, c1, c2) with the gains used in tau_k.

Implementation: the law, M and M-dot are those of ``sliding_mode`` on Python floats
(``sliding_mode_law``, and ``NominalModel``, the 2x2-block form of the nominal model); the
network and the weight update are the kernels of ``rbf`` on flat ``array('d')`` buffers that the
controller owns (C loops in the compiled build). ``step_values`` returns the ten outputs as
one tuple (the FMU's output buffer) and allocates no numpy array; ``step`` wraps them as a
ControllerOutput.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import InputError
from .fuzzy import FuzzyGainModifier
from .rbf import (activations_into, adapt_into, buffer, input_normalisation,
                  network_output, rbf_centres)
from .sliding_mode import (ControllerOutput, NominalModel, checked_inputs, controller_output,
                           saturated, sliding_mode_law)


class FnnBsmcController:
    """FNN-BSMC controller; its state is W_hat (l, 4) and the gain filter.

    Parameters
    ----------
    params : FnnBsmcParams.
    n_grid : points per output universe of the fuzzy modifier.
    """

    def __init__(self, params, n_grid: int = 1001) -> None:
        self.params = params
        self._lam = [float(v) for v in params.lam]
        n = int(params.n_neurons)
        z_c, z_s = input_normalisation(params.z_centre, params.z_scale)
        self._centres = buffer(rbf_centres(n))            # (l * 12,) mu_j row after row
        self._z_c, self._z_s = buffer(z_c), buffer(z_s)   # (12,) each
        self._z_bar = buffer(np.zeros(len(z_c)))          # (12,) scratch
        self._H = buffer(np.zeros(n))                     # (l,) activations of the step
        self._fuzzy = FuzzyGainModifier(params, n_grid) if params.fuzzy else None
        self._model = NominalModel(params.robot)
        self.reset()

    @property
    def W(self) -> np.ndarray:
        """W_hat, shape (l, 4): a view of the weight buffer (the step updates it in place)."""
        return np.frombuffer(self._W, dtype=float).reshape(-1, 4)

    def reset(self) -> None:
        """W_hat := 0; the gain filter restarts from the raw value at the next step."""
        self._W = buffer(np.zeros(4 * int(self.params.n_neurons)))   # (l * 4,) row after row
        self.c1 = float(self.params.c1_nominal)
        self.c2 = float(self.params.c2_nominal)
        self._first = True

    def get_state(self) -> dict:
        """Copies of W_hat (l, 4), the filter states c1, c2 and the first-step flag."""
        return {"W": self.W.copy(), "c1": self.c1, "c2": self.c2, "first_step": self._first}

    def set_state(self, state: dict) -> None:
        """Restore a state from ``get_state`` bit for bit (W is copied)."""
        try:
            W = np.array(state["W"], dtype=float)
            c1, c2, first = float(state["c1"]), float(state["c2"]), bool(state["first_step"])
        except KeyError as exc:
            raise InputError(f"FnnBsmcController state lacks {exc.args[0]!r}") from None
        if W.shape != self.W.shape:
            raise InputError(f"state W must have shape {self.W.shape}, got {W.shape}")
        self._W, self.c1, self.c2, self._first = buffer(W), c1, c2, first

    def _update_gains(self, h: float, e: float, ed: float) -> None:
        if self._fuzzy is None:
            return
        c1_raw, c2_raw = self._fuzzy.gains(e, ed)
        T = self.params.fuzzy_time_constant
        if self._first or T == 0.0:
            self.c1, self.c2 = c1_raw, c2_raw
        else:
            a = 1.0 - math.exp(-h / T)
            self.c1 += a * (c1_raw - self.c1)
            self.c2 += a * (c2_raw - self.c2)

    def step(self, t: float, h: float, q, qd, q_ref, qd_ref, qdd_ref) -> ControllerOutput:
        """Torque at t_k from W_hat_k and the filtered gains, then W_hat_k -> W_hat_(k+1)."""
        return controller_output(self.step_values(t, h, q, qd, q_ref, qd_ref, qdd_ref))

    def step_values(self, t: float, h: float, q, qd, q_ref, qd_ref, qdd_ref) -> tuple:
        """``step`` as ten floats, tau (4), s (4), c1, c2: one tuple for an FMU's output
        buffer."""
        q, qd, q_ref, qd_ref, qdd_ref = checked_inputs(t, h, q, qd, q_ref, qd_ref, qdd_ref)
        p = self.params
        self._update_gains(h, q[0] - q_ref[0], qd[0] - qd_ref[0])
        self._first = False
        c1, c2 = self.c1, self.c2
        H = self._H
        activations_into(H, self._z_bar, q + qd + qdd_ref, self._centres, self._z_c, self._z_s,
                         p.eta)
        K_hat = network_output(H, self._W)                           # W_hat' H, eq. (22)
        model = self._model
        tau, s = sliding_mode_law(q, qd, q_ref, qd_ref, qdd_ref, K_hat, c1, c2, self._lam,
                                  p.sigma, model.mass_blocks(q),
                                  model.mass_derivative_blocks(q, qd) if p.mdot_term else None,
                                  p.switching, p.boundary_layer, t)
        tau = saturated(tau, p.tau_max, p.tau_limit, t)
        # Euler: W + h dW/dt with the gain h gamma (Gamma is scalar), in place (get_state
        # hands out copies). After the torque's check: a diverged step leaves W as it was.
        adapt_into(self._W, H, s, h * p.gamma, p.delta)
        return (tau[0], tau[1], tau[2], tau[3], s[0], s[1], s[2], s[3], c1, c2)
