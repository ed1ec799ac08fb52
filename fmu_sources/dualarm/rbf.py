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

from array import array

import numpy as np

from .libm import *  # noqa: F403 - the C library's functions (libm.py)

#: Dimension of the network input Z = [q; qd; qdd_ref].
N_INPUTS = 12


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


def buffer(values) -> array:
    """A flat ``array('d')`` of ``values`` (a sequence or an array of any shape, read in C
    order): the storage the kernels below take, indexed fast on both paths (a C buffer when
    compiled, a Python sequence when not)."""
    return array("d", np.asarray(values, dtype=float).ravel().tolist())


# --- the kernels of the controller's step, on flat buffers, in a fixed order -----------------
#
# Each sum runs over its index from the first term on (no pairwise or SIMD order, no fused
# multiply-add), and the exponential is the C library's (math.exp), so that the compiled
# build (rbf.pxd: C loops on the buffers) gives the pure path's doubles bit for bit.


def activations_into(H, z_bar, Z, centres, z_c, z_s, eta: float) -> None:
    """H[j] := h_j(Z) = exp(-||z_bar - mu_j||^2 / eta^2), j = 0..l-1, the squared distance
    summed over i = 0..n-1 in order.

    H : (l,) output;  z_bar : (n,) scratch, left holding (Z - z_c) / z_s;  Z : (n,) network
    input [q; qd; qdd_ref];  centres : (l * n,) mu_j row after row (normalised units);
    z_c, z_s : (n,) normalisation;  eta : Gaussian width (normalised units).
    """
    n = len(z_bar)
    for i in range(n):
        z_bar[i] = (Z[i] - z_c[i]) / z_s[i]
    width = -(eta * eta)            # x / -(eta^2) rounds exactly like -(x / eta^2)
    for j in range(len(H)):
        row = j * n
        total = 0.0
        for i in range(n):
            d = z_bar[i] - centres[row + i]
            total += d * d
        H[j] = exp(total / width)


def network_output(H, W) -> list:
    """f_hat = W_hat' H, eq. (22): four floats, f_hat[k] = sum_j H[j] W[j, k] over j in order.

    H : (l,) activations;  W : (l * 4,) W_hat row after row.
    """
    k0 = H[0] * W[0]
    k1 = H[0] * W[1]
    k2 = H[0] * W[2]
    k3 = H[0] * W[3]
    for j in range(1, len(H)):
        h = H[j]
        row = 4 * j
        k0 += h * W[row]
        k1 += h * W[row + 1]
        k2 += h * W[row + 2]
        k3 += h * W[row + 3]
    return [k0, k1, k2, k3]


def weight_rate(gamma_h: float, s: float, gamma_delta: float, w: float) -> float:
    """One entry of dW_hat/dt = Gamma (H s' - delta W_hat), eq. (30): (Gamma H_j) s_k -
    (Gamma delta) W_jk, given gamma_h = Gamma H_j, gamma_delta = Gamma delta."""
    return gamma_h * s - gamma_delta * w


def adapt_into(W, H, s, gamma: float, delta: float) -> None:
    """W_hat := W_hat + dW_hat/dt with the gain ``gamma`` (the caller passes h Gamma for an
    explicit Euler step over h), entry by entry.

    W : (l * 4,) W_hat row after row, updated in place;  H : (l,) activations;  s : four
    floats, the sliding variable [N m s];  delta : leakage [1/s].
    """
    s0, s1, s2, s3 = s[0], s[1], s[2], s[3]
    gamma_delta = gamma * delta
    for j in range(len(H)):
        gamma_h = gamma * H[j]
        row = 4 * j
        W[row] = weight_rate(gamma_h, s0, gamma_delta, W[row]) + W[row]
        W[row + 1] = weight_rate(gamma_h, s1, gamma_delta, W[row + 1]) + W[row + 1]
        W[row + 2] = weight_rate(gamma_h, s2, gamma_delta, W[row + 2]) + W[row + 2]
        W[row + 3] = weight_rate(gamma_h, s3, gamma_delta, W[row + 3]) + W[row + 3]


# --- the same on numpy arrays, for callers outside the step ------------------------------------


def rbf_activations(Z, centres: np.ndarray, z_c: np.ndarray, z_s: np.ndarray,
                    eta: float) -> np.ndarray:
    """Gaussian activations H(Z), shape (l,), each in (0, 1] (``activations_into``).

    Parameters
    ----------
    Z : (12,) network input [q; qd; qdd_ref] (array or sequence of floats).
    centres : (l, 12) centres mu_j in normalised units.
    z_c, z_s : (12,) centre and scale of the normalisation z_bar = (Z - z_c) / z_s.
    eta : Gaussian width (normalised units).
    """
    centres = np.asarray(centres, dtype=float)
    H, z_bar = buffer(np.zeros(centres.shape[0])), buffer(np.zeros(len(z_c)))
    activations_into(H, z_bar, buffer(Z), buffer(centres), buffer(z_c), buffer(z_s), float(eta))
    return np.array(H)


def weight_derivative(W: np.ndarray, H: np.ndarray, s: np.ndarray, gamma: float,
                      delta: float) -> np.ndarray:
    """dW_hat/dt = Gamma (H s' - delta W_hat), eq. (30) with sigma-modification; shape (l, 4),
    a new array (``weight_rate`` entry by entry).

    Parameters
    ----------
    W : (l, 4) current weight estimate W_hat.
    H : (l,) activations at the current input.
    s : (4,) sliding variable [N m s].
    gamma : adaptation gain Gamma (scalar, Gamma = gamma I).
    delta : leakage delta [1/s].
    """
    W = np.asarray(W, dtype=float)
    H = np.asarray(H, dtype=float)
    s = np.asarray(s, dtype=float)
    gamma_delta = gamma * delta
    return np.array([[weight_rate(gamma * h, sk, gamma_delta, w) for sk, w in zip(s.tolist(), row)]
                     for h, row in zip(H.tolist(), W.tolist())]).reshape(W.shape)
