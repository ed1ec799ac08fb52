"""The Gaussian RBF network and its adaptation law (dualarm.rbf) against hand computations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualarm.params import FnnBsmcParams
from dualarm.rbf import (N_INPUTS, input_normalisation, rbf_activations, rbf_centres,
                         weight_derivative)

P = FnnBsmcParams()
Z_C, Z_S = input_normalisation(P.z_centre, P.z_scale)
CENTRES = rbf_centres(P.n_neurons)


@pytest.mark.parametrize("l, expected_levels", [
    (1, [0.0]), (2, [-1.0, 1.0]), (3, [-1.0, 0.0, 1.0]), (5, [-1.0, -0.5, 0.0, 0.5, 1.0])])
def test_centres_on_the_diagonal(l, expected_levels):
    mu = rbf_centres(l)
    assert mu.shape == (l, N_INPUTS)
    # -1 + 2 (j - 1) / (l - 1) is exact in binary for these l.
    np.testing.assert_array_equal(mu, np.array(expected_levels)[:, None] * np.ones(N_INPUTS))


def test_default_centres():
    assert CENTRES.shape == (25, 12)
    np.testing.assert_allclose(CENTRES[:, 0], [-1 + 2 * j / 24 for j in range(25)],
                               rtol=0, atol=1e-15)   # rounding of j / 24 only


def test_normalisation_layout():
    np.testing.assert_array_equal(Z_C, list(P.z_centre) + [0.0] * 8)
    np.testing.assert_array_equal(Z_S, [P.z_scale[0]] * 4 + [P.z_scale[1]] * 4
                                  + [P.z_scale[2]] * 4)


def _hand_activation(Z, j, l, z_centre, z_scale, eta):
    """h_j written out with scalar arithmetic, independently of the module."""
    level = 0.0 if l == 1 else -1.0 + 2.0 * j / (l - 1)
    total = 0.0
    for i in range(12):
        centre = z_centre[i] if i < 4 else 0.0
        scale = z_scale[i // 4]
        total += ((Z[i] - centre) / scale - level) ** 2
    return math.exp(-total / eta ** 2)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_activations_match_hand_computation(seed):
    rng = np.random.default_rng(seed)
    Z = np.concatenate([np.array(P.z_centre) + rng.normal(0, 0.5, 4), rng.normal(0, 1.0, 4),
                        rng.normal(0, 5.0, 4)])
    H = rbf_activations(Z, CENTRES, Z_C, Z_S, P.eta)
    expected = [_hand_activation(Z, j, 25, P.z_centre, P.z_scale, P.eta) for j in range(25)]
    # Same operations in another order: a few ulps relative.
    np.testing.assert_allclose(H, expected, rtol=1e-13, atol=0)


def test_activation_at_one_point_by_hand():
    # z_bar = 0.5 * 1 (all 12 components): neuron j (level m_j) has ||z_bar - mu_j||^2 =
    # 12 (0.5 - m_j)^2. For l = 5, eta = 3: levels -1, -0.5, 0, 0.5, 1 give
    # exp(-12 * [2.25, 1, 0.25, 0, 0.25] / 9).
    Z = Z_C + 0.5 * Z_S
    H = rbf_activations(Z, rbf_centres(5), Z_C, Z_S, 3.0)
    expected = np.exp(-12.0 * np.array([2.25, 1.0, 0.25, 0.0, 0.25]) / 9.0)
    np.testing.assert_allclose(H, expected, rtol=1e-14, atol=0)   # rounding only
    assert H[3] == 1.0          # at a centre: the residual is ~1 ulp, squared: exp(-1e-32)


# Up to 10 box half-widths out; far beyond, the Gaussians underflow to 0.0 in float64.
@pytest.mark.parametrize("scale", [0.0, 1.0, 10.0])
def test_activations_in_unit_interval(scale):
    rng = np.random.default_rng(7)
    Z = Z_C + scale * rng.normal(size=12) * Z_S
    H = rbf_activations(Z, CENTRES, Z_C, Z_S, P.eta)
    assert H.shape == (25,)
    assert np.all(H <= 1.0) and np.all(H > 0.0)      # eq. (24)


def test_weight_derivative_by_hand():
    W = np.array([[0.1, -0.2, 0.3, 0.0], [1.0, 2.0, -1.0, 0.5]])
    H = np.array([0.5, 0.25])
    s = np.array([1.0, -2.0, 0.0, 4.0])
    gamma, delta = 100.0, 0.01
    dW = weight_derivative(W, H, s, gamma, delta)
    # entry (j, i) = gamma (H_j s_i - delta W_ji), written out:
    expected = np.array([
        [100 * (0.5 * 1 - 0.001), 100 * (0.5 * -2 + 0.002), 100 * (0 - 0.003), 100 * 2.0],
        [100 * (0.25 - 0.01), 100 * (-0.5 - 0.02), 100 * (0 + 0.01), 100 * (1.0 - 0.005)]])
    np.testing.assert_allclose(dW, expected, rtol=1e-14, atol=1e-14)   # rounding only


def test_adaptation_without_leakage_is_outer_product():
    H = np.array([0.2, 0.7, 1.0])
    s = np.array([0.5, -1.0, 2.0, 0.0])
    np.testing.assert_array_equal(weight_derivative(np.ones((3, 4)), H, s, 2.0, 0.0),
                                  2.0 * np.outer(H, s))
