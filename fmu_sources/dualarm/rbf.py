"""Gaussian RBF network and its sigma-modified adaptation law (spec section 7; eqs 22-25, 30).

Network, eq. (22): f_hat(Z) = W_hat' H(Z), W_hat of shape (l, 4), with the Gaussian activations
(eq. 23 is garbled in the paper; this is the corrected form)::

    h_j(Z) = exp(-||z_bar - mu_j||^2 / eta^2),   z_bar = (Z - z_c) / z_s,   j = 1..l

so that 0 < h_j <= 1 (eq. 24). Input, eq. (25) with the reference acceleration in place of the
measured one (which would close a second algebraic loop): Z = [q; qd; qdd_ref] in R^12,
z_c = [z_centre; 0; 0], z_s = [z_scale[0] x 4; z_scale[1] x 4; z_scale[2] x 4]. Centres on the
diagonal of the normalised box::

    mu_j = (-1 + 2 (j - 1) / (l - 1)) * [1, ..., 1]   (l = 1: mu_1 = 0)

Adaptation, eq. (30) with sigma-modification (leakage delta), Gamma = gamma * I::

    dW_hat/dt = Gamma (H s' - delta W_hat)

It gives uniform ultimate boundedness of (z1, s, W_tilde), not the strict V-dot < 0 of eq. (31).
"""

from __future__ import annotations

import numpy as np

#: Dimension of the network input Z = [q; qd; qdd_ref].
N_INPUTS = 12

_ONES = np.ones(N_INPUTS)


def rbf_centres(n_neurons: int, n_inputs: int = N_INPUTS) -> np.ndarray:
    """Centres mu_j on the diagonal of [-1, 1]^n_inputs, shape (n_neurons, n_inputs)."""
    if n_neurons == 1:
        levels = np.zeros(1)
    else:
        levels = -1.0 + 2.0 * np.arange(n_neurons) / (n_neurons - 1)
    return np.repeat(levels[:, None], n_inputs, axis=1)


def input_normalisation(z_centre, z_scale) -> tuple[np.ndarray, np.ndarray]:
    """(z_c, z_s), each shape (12,), from the q centre (4,) [rad] and the three scales
    (q [rad], qd [rad/s], qdd_ref [rad/s^2])."""
    z_c = np.concatenate([np.asarray(z_centre, dtype=float), np.zeros(8)])
    z_s = np.repeat(np.asarray(z_scale, dtype=float), 4)
    return z_c, z_s


def rbf_activations(Z, centres: np.ndarray, z_c: np.ndarray, z_s: np.ndarray,
                    eta: float) -> np.ndarray:
    """Gaussian activations H(Z), shape (l,), each in (0, 1].

    Parameters
    ----------
    Z : (12,) network input [q; qd; qdd_ref] (array or sequence of floats).
    centres : (l, 12) centres mu_j in normalised units.
    z_c, z_s : (12,) centre and scale of the normalisation z_bar = (Z - z_c) / z_s.
    eta : Gaussian width (normalised units).
    """
    z_bar = np.subtract(Z, z_c)
    z_bar /= z_s
    d = z_bar - centres                                              # (l, 12), a fresh array
    d *= d
    # Row sums ||z_bar - mu_j||^2 as one matrix-vector product with ones (ndarray.dot: the
    # cheapest call at this size); x / -(eta^2) rounds exactly like -(x / eta^2).
    ones = _ONES if d.shape[1] == N_INPUTS else np.ones(d.shape[1])
    return np.exp(d.dot(ones) / -(eta * eta))


def weight_derivative(W: np.ndarray, H: np.ndarray, s: np.ndarray, gamma: float,
                      delta: float) -> np.ndarray:
    """dW_hat/dt = Gamma (H s' - delta W_hat), eq. (30) with sigma-modification; shape (l, 4).

    Returns a new array (the caller may scale it in place).

    Parameters
    ----------
    W : (l, 4) current weight estimate W_hat.
    H : (l,) activations at the current input.
    s : (4,) sliding variable [N m s].
    gamma : adaptation gain Gamma (scalar, Gamma = gamma I).
    delta : leakage delta [1/s].
    """
    dW = np.multiply.outer(gamma * H, s)                            # Gamma H s'
    dW -= (gamma * delta) * W
    return dW
