"""The Mamdani gain modifier (dualarm.fuzzy) against scikit-fuzzy and hand-computed cells."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from dualarm.fuzzy import RULES, FuzzyGainModifier, input_memberships, output_memberships
from dualarm.params import FnnBsmcParams

P = FnnBsmcParams()
N_GRID = 1001
FM = FuzzyGainModifier(P, n_grid=N_GRID)
SPACING = ((P.c1_max - P.c1_min) / 4, (P.c2_max - P.c2_min) / 4)   # output set spacing
DY = ((P.c1_max - P.c1_min) / (N_GRID - 1), (P.c2_max - P.c2_min) / (N_GRID - 1))


def discretisation_bound(k: int) -> float:
    """Bound on the centroid error of a trapezoidal centroid on a grid of spacing dy.

    The aggregate is piecewise linear; it is integrated exactly except in the grid cells that
    hold a kink (a clip corner or the crossing of two clipped sets, at most 8 per output),
    where the linear interpolation loses at most |slope| dy^2 / 8 = dy^2 / (8 spacing) of
    area each: in total <= dy^2 / spacing. The moment arm is at most the universe width
    (4 spacing) and the aggregate's area is at least 3 spacing / 8 (the strongest rule fires
    with strength >= 1/2, and a half triangle clipped at 1/2 keeps 3/8 of the spacing), so the
    centroid error is <= (32/3) dy^2 / spacing.
    """
    return 32.0 / 3.0 * DY[k] ** 2 / SPACING[k]


# Irregular 9-point grids including the universe edges and ZE, so that memberships take values
# other than 0, 1/2 and 1 and every rule of the table is exercised.
E_POINTS = P.e_range * np.array([-1.0, -0.83, -0.52, -0.21, 0.0, 0.13, 0.47, 0.77, 1.0])
ED_POINTS = P.ed_range * np.array([-1.0, -0.9, -0.61, -0.3, 0.04, 0.26, 0.55, 0.88, 1.0])


# --- the oracle: scikit-fuzzy's Mamdani system with the same sets and rules -------------------
# One compute() costs about 13 ms, 81 cells about 1 s: the part stays well under 10 s.

@pytest.fixture(scope="module")
def skfuzzy_simulation():
    fuzz = pytest.importorskip("skfuzzy")
    ctrl = pytest.importorskip("skfuzzy.control")
    names_in = ("NB", "NS", "ZE", "PS", "PB")
    antecedents = []
    for name, r in (("e", P.e_range), ("ed", P.ed_range)):
        var = ctrl.Antecedent(np.linspace(-r, r, 81), name)
        h = r / 2
        # Shoulders: trapezoids that stay at 1 beyond the universe edge.
        var["NB"] = fuzz.trapmf(var.universe, [-3 * r, -3 * r, -r, -h])
        var["NS"] = fuzz.trimf(var.universe, [-r, -h, 0.0])
        var["ZE"] = fuzz.trimf(var.universe, [-h, 0.0, h])
        var["PS"] = fuzz.trimf(var.universe, [0.0, h, r])
        var["PB"] = fuzz.trapmf(var.universe, [h, r, 3 * r, 3 * r])
        antecedents.append(var)
    consequents = []
    for name, lo, hi in (("c1", P.c1_min, P.c1_max), ("c2", P.c2_min, P.c2_max)):
        var = ctrl.Consequent(np.linspace(lo, hi, N_GRID), name, defuzzify_method="centroid")
        d = (hi - lo) / 4
        for k, label in enumerate(("VS", "S", "M", "B", "VB")):
            peak = lo + k * d
            var[label] = fuzz.trimf(var.universe, [peak - d, peak, peak + d])
        consequents.append(var)
    e, ed = antecedents
    c1, c2 = consequents
    rules = [ctrl.Rule(e[names_in[i]] & ed[names_in[j]], (c1[RULES[i][j][0]], c2[RULES[i][j][1]]))
             for i in range(5) for j in range(5)]
    return ctrl.ControlSystemSimulation(ctrl.ControlSystem(rules))


# scikit-fuzzy 0.5.0 itself calls np.maximum with a positional out argument (deprecated).
@pytest.mark.filterwarnings("ignore::DeprecationWarning")
@pytest.mark.parametrize("ed", ED_POINTS)
@pytest.mark.parametrize("e", E_POINTS)
def test_matches_scikit_fuzzy(skfuzzy_simulation, e, ed):
    sim = skfuzzy_simulation
    sim.input["e"] = e
    sim.input["ed"] = ed
    sim.compute()
    c1, c2 = FM.gains(e, ed)
    # Both sides integrate on grids of the same spacing dy (scikit-fuzzy adds the clip corners
    # to its grid but not the crossings of two clipped sets), so each is within the bound of
    # discretisation_bound; a wrong rule or operator moves the centroid by ~0.1 spacing or more.
    assert c1 == pytest.approx(sim.output["c1"], abs=2 * discretisation_bound(0))
    assert c2 == pytest.approx(sim.output["c2"], abs=2 * discretisation_bound(1))


# --- hand-computed cells and structural properties --------------------------------------------

def test_origin_gives_m_and_vs_centroids():
    # e = de = 0 fires only (ZE, ZE) -> (M, VS) with strength 1. M is a full symmetric triangle:
    # centroid at the universe centre. VS is the half triangle [c2_min, c2_min + spacing] with its
    # peak at c2_min: centroid c2_min + spacing / 3.
    c1, c2 = FM.gains(0.0, 0.0)
    # The grid is symmetric about the centre of M: exact up to rounding.
    assert c1 == pytest.approx(0.5 * (P.c1_min + P.c1_max), abs=1e-12)
    assert c2 == pytest.approx(P.c2_min + SPACING[1] / 3, abs=discretisation_bound(1))


@pytest.mark.parametrize("e, ed", [(-1.0, -1.0), (1.0, 1.0)])
def test_corner_cells_give_vb(e, ed):
    # (NB, NB) and (PB, PB) -> (VB, VB) with strength 1: half triangles with the peak at the top.
    c1, c2 = FM.gains(e * P.e_range, ed * P.ed_range)
    assert c1 == pytest.approx(P.c1_max - SPACING[0] / 3, abs=discretisation_bound(0))
    assert c2 == pytest.approx(P.c2_max - SPACING[1] / 3, abs=discretisation_bound(1))


@pytest.mark.parametrize("e, ed, expected", [
    (-1.0, 1.0, ("M", "S")),      # (NB, PB)
    (-0.5, -0.5, ("B", "B")),     # (NS, NS)
    (0.5, -0.5, ("M", "S")),      # (PS, NS)
    (0.0, 0.5, ("M", "M")),       # (ZE, PS)
    (-0.5, 1.0, ("S", "S")),      # (NS, PB)
])
def test_single_rule_cells(e, ed, expected):
    # At the input peaks exactly one rule fires with strength 1: the centroid is the peak of the
    # consequent (interior sets are full symmetric triangles on a symmetric sub-grid).
    c1, c2 = FM.gains(e * P.e_range, ed * P.ed_range)
    k1, k2 = ("VS", "S", "M", "B", "VB").index(expected[0]), \
        ("VS", "S", "M", "B", "VB").index(expected[1])
    # Rounding of the grid points only: 1e-9 of a unit.
    assert c1 == pytest.approx(P.c1_min + k1 * SPACING[0], abs=1e-9)
    assert c2 == pytest.approx(P.c2_min + k2 * SPACING[1], abs=1e-9)


def test_rule_table_is_point_symmetric():
    # The table is symmetric under (e, de) -> (-e, -de), cell by cell.
    mirrored = [[RULES[4 - i][4 - j] for j in range(5)] for i in range(5)]
    assert [list(row) for row in RULES] == mirrored


@pytest.mark.parametrize("e", E_POINTS)
@pytest.mark.parametrize("ed", ED_POINTS)
def test_gains_point_symmetric_and_inside_universes(e, ed):
    c1, c2 = FM.gains(e, ed)
    m1, m2 = FM.gains(-e, -ed)
    # (x + r) and (r - x) round differently: a few ulps of the memberships.
    assert (c1, c2) == pytest.approx((m1, m2), abs=1e-12)
    assert P.c1_min <= c1 <= P.c1_max
    assert P.c2_min <= c2 <= P.c2_max


@pytest.mark.parametrize("e, ed, clipped", [
    (0.3, -5.0, (0.1, -1.0)), (-7.0, 0.2, (-0.1, 0.2)), (0.05, 3.0, (0.05, 1.0))])
def test_inputs_outside_the_universe_are_clipped(e, ed, clipped):
    assert FM.gains(e, ed) == FM.gains(*clipped)


@pytest.mark.parametrize("x", [-1.0, -0.8, -0.5, -0.1, 0.0, 0.3, 0.75, 1.0, 2.0])
def test_input_sets_form_a_partition_of_unity(x):
    mu = input_memberships(x, 1.0)
    assert mu.sum() == pytest.approx(1.0, abs=1e-15)   # rounding of u - i only
    assert np.all(mu >= 0.0) and np.count_nonzero(mu) <= 2


def test_output_sets_peaks_and_half_width():
    y = np.linspace(P.c1_min, P.c1_max, 17)         # spacing / 4 between points
    mf = output_memberships(y, P.c1_min, P.c1_max)
    assert mf.shape == (5, 17)
    np.testing.assert_array_equal(mf[:, ::4], np.eye(5))   # peaks at the ends and 3 interior
    np.testing.assert_allclose(mf[2, 6], 0.5, atol=1e-12)  # half-way down one spacing out


def test_other_universes_are_respected():
    p = dataclasses.replace(P, c1_min=2.0, c1_max=4.0, c2_min=0.0, c2_max=1.0)
    fm = FuzzyGainModifier(p, n_grid=401)
    c1, c2 = fm.gains(0.0, 0.0)
    assert c1 == pytest.approx(3.0, abs=1e-12)           # centre of M, symmetric grid
    # VS centroid; the (32/3) dy^2 / spacing bound of discretisation_bound with dy = 1/400.
    assert c2 == pytest.approx(0.25 / 3, abs=32.0 / 3.0 * (1.0 / 400) ** 2 / 0.25)


# --- the per-index-range sums against the point-by-point trapezoidal rule ----------------------

def _pointwise_centroids(fm, e, ed):
    """The trapezoidal centroids summed point by point over the grid (math.fsum)."""
    levels = fm.activations(e, ed)
    out = []
    for o, (lo, hi) in enumerate((fm.c1_range, fm.c2_range)):
        y = fm.grids[o]
        w = np.ones(y.size)
        w[0] = w[-1] = 0.5
        agg = np.minimum(output_memberships(y, lo, hi), levels[:, o][:, None]).max(axis=0)
        out.append(math.fsum(w * y * agg) / math.fsum(w * agg))
    return out


@pytest.mark.parametrize("n_grid", [5, 6, 201, 1001])
def test_gains_equal_the_pointwise_trapezoid_sums(n_grid):
    # Same grid values grouped per index range: equal up to rounding (measured <= 1.1e-14 on
    # universes of width 15 and 7). The exact integral would differ by O(dy^2), far above 1e-12.
    fm = FuzzyGainModifier(P, n_grid=n_grid)
    rng = np.random.default_rng(n_grid)
    points = [(e, ed) for e in E_POINTS for ed in ED_POINTS]
    points += [(rng.uniform(-0.12, 0.12), rng.uniform(-1.2, 1.2)) for _ in range(300)]
    for e, ed in points:
        c1, c2 = fm.gains(e, ed)
        r1, r2 = _pointwise_centroids(fm, e, ed)
        assert abs(c1 - r1) <= 1e-12 and abs(c2 - r2) <= 1e-12, (e, ed)
