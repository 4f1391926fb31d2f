"""Fuzzy estimator, weighting and optimised consequents against independent references (issue 3).

References: closed forms (Gaussian crossings, b sinh(1), eq. 21 as printed,
Table 3 at theta_dot = 0), simpful's zero-order Sugeno model, numpy/scipy least
squares and scipy's HiGHS LP written out here, and brute-force grids.
"""

from __future__ import annotations

import ast
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize
from hypothesis import given, settings
from hypothesis import strategies as st

from design import fuzzy as F
from design.fuzzy import (
    FuzzyEstimator,
    NeuroFuzzyWeights,
    design_grid,
    disturbance_grid,
    error_metrics,
    input_sigma,
    intuitive_estimator,
    lower_bounds,
    optimal_estimator,
    paper_weights,
    sup_abs_error,
)
from design.params import ConfigError, DisturbanceParams, FuzzyParams, Study, WeightingParams

PAPER = FuzzyParams()
DIST = DisturbanceParams()
#: A coarse grid (endpoints included) keeps every IPOPT solve well under a second.
SMALL = FuzzyParams(grid_theta_dot=41, grid_alpha=21)
A, B, C = DIST.a, DIST.b, DIST.c


def _naive(est: FuzzyEstimator, x: np.ndarray) -> np.ndarray:
    """Eq. 11 written out directly, no max-shift (fine where memberships do not underflow)."""
    u = np.clip(x, est.x_min, est.x_max)[:, None]
    mu = np.exp(-((u - est.centres) ** 2) / (2 * est.sigmas**2))
    return (mu @ est.consequents) / mu.sum(axis=1)


def _some_estimator() -> FuzzyEstimator:
    rng = np.random.default_rng(3)
    return FuzzyEstimator(
        centres=np.sort(rng.uniform(-1, 1, 5)), sigmas=rng.uniform(0.1, 0.6, 5),
        consequents=rng.uniform(-1, 1, 5), x_min=-1.0, x_max=1.0,
    )


# --------------------------------------------------------------------------- memberships
@pytest.mark.parametrize("reading", ["sigma2", "sigma"])
def test_normalised_memberships_partition_unity(reading):
    est = intuitive_estimator(replace(PAPER, variance_reading=reading))
    x = np.linspace(-3, 3, 2001)
    phi = est.memberships(x, normalised=True)
    assert phi.shape == (2001, 7)
    assert np.all(phi >= 0)
    np.testing.assert_allclose(phi.sum(axis=1), 1.0, atol=1e-14)


@pytest.mark.parametrize("reading, expected", [
    # closed form exp(-(spacing/2)^2 / (2 sigma^2)) with spacing 1/3 rad/s
    ("sigma2", math.exp(-(1 / 6) ** 2 / (2 * 0.02))),      # 0.4994: the 0.5-overlap design
    ("sigma", math.exp(-(1 / 6) ** 2 / (2 * 0.02**2))),    # 8.3e-16: disjoint sets
])
def test_neighbours_cross_at_midpoints(reading, expected):
    est = intuitive_estimator(replace(PAPER, variance_reading=reading))
    mids = 0.5 * (est.centres[1:] + est.centres[:-1])
    mu = est.memberships(mids)
    for k in range(6):
        assert mu[k, k] == pytest.approx(expected, rel=1e-12)
        assert mu[k, k + 1] == pytest.approx(expected, rel=1e-12)
    assert est.memberships(est.centres).diagonal() == pytest.approx(np.ones(7), abs=0)
    assert input_sigma(0.02, reading) == pytest.approx(math.sqrt(0.02) if reading == "sigma2"
                                                       else 0.02)


def test_each_set_dominates_its_nearest_centre_cell():
    est = intuitive_estimator(PAPER)
    x = np.linspace(-1, 1, 1000)  # no point falls exactly on a midpoint
    nearest = np.rint((x + 1) * 3).astype(int)
    assert np.array_equal(est.memberships(x, normalised=True).argmax(axis=1), nearest)


def test_sigma_reading_is_a_nearest_centre_staircase():
    est = intuitive_estimator(replace(PAPER, variance_reading="sigma"))
    x = np.linspace(-1, 1, 4001)
    dist_to_mid = np.abs(((x + 1) * 3) % 1 - 0.5) / 3
    keep = dist_to_mid > 0.05
    # 0.05 rad/s from a midpoint the neighbour's weight ratio is exp(-(1/3)(0.05)/0.02^2) = 8e-19
    expected = est.consequents[np.rint((x + 1) * 3).astype(int)]
    np.testing.assert_allclose(est(x)[keep], expected[keep], atol=1e-12)


# --------------------------------------------------------------------------- simpful
def _simpful_model(est: FuzzyEstimator):
    import simpful  # a test dependency (pyproject [test]); a missing one must fail, not skip
    fs = simpful.FuzzySystem(show_banner=False, verbose=False)
    labels = [f"R{i}" for i in range(est.n_rules)]
    sets = [simpful.GaussianFuzzySet(mu=float(c), sigma=float(s), term=t)
            for c, s, t in zip(est.centres, est.sigmas, labels, strict=True)]
    fs.add_linguistic_variable("td", simpful.LinguisticVariable(
        sets, universe_of_discourse=[est.x_min, est.x_max]))
    for i, y in enumerate(est.consequents):
        fs.set_crisp_output_value(f"y{i}", float(y))
    fs.add_rules([f"IF (td IS {t}) THEN (d IS y{i})" for i, t in enumerate(labels)])
    return fs


@pytest.mark.parametrize("est", [
    intuitive_estimator(PAPER),
    intuitive_estimator(replace(PAPER, variance_reading="sigma")),
    intuitive_estimator(replace(PAPER, rules=(0, 2, 1, 0, 2, 1, 2))),
    _some_estimator(),
], ids=["sigma2", "sigma", "other_rules", "unequal_widths"])
def test_matches_simpful_sugeno(est):
    fs = _simpful_model(est)
    x = np.linspace(est.x_min, est.x_max, 201)
    ref = []
    for v in x:
        fs.set_variable("td", float(v))
        ref.append(fs.Sugeno_inference(["d"], ignore_warnings=True)["d"])
    np.testing.assert_allclose(est(x), ref, rtol=0, atol=1e-9)


# --------------------------------------------------------------------------- numpy == casadi
def test_casadi_path_matches_numpy_path():
    x = np.concatenate([np.linspace(-3, 3, 601), [-1e9, 1e9]])
    opt = optimal_estimator(SMALL, DIST, "mse", True).estimator
    for est in (intuitive_estimator(PAPER), intuitive_estimator(replace(PAPER,
                variance_reading="sigma")), _some_estimator(), opt):
        f = est.casadi_function()
        assert f is est.casadi_function()  # built once
        sym = np.array(f.map(x.size)(x[None, :])).ravel()
        np.testing.assert_allclose(sym, est(x), rtol=0, atol=1e-12)


@pytest.mark.parametrize("normalise", [False, True])
def test_weights_casadi_matches_numpy(normalise):
    w = paper_weights(WeightingParams(normalise=normalise), PAPER)
    x = np.linspace(-2, 2, 101)
    dh = np.linspace(-0.5, 1.0, 101)
    ks, ki = w(x, dh)
    f = w.casadi_function().map(x.size)
    sks, ski = (np.array(v).ravel() for v in f(x[None, :], dh[None, :]))
    np.testing.assert_allclose(sks, ks, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ski, ki, rtol=0, atol=1e-12)


def test_numpy_path_keeps_shape():
    est = intuitive_estimator(PAPER)
    assert est(0.3).shape == ()
    assert est(np.zeros((4, 3))).shape == (4, 3)
    ks, ki = paper_weights(WeightingParams(), PAPER)(np.zeros(201), np.full(201, 0.4))
    assert ks.shape == ki.shape == (201,)


# --------------------------------------------------------------------------- outside the universe
@pytest.mark.parametrize("reading", ["sigma2", "sigma"])
def test_far_outside_is_finite_and_clamped(reading):
    est = intuitive_estimator(replace(PAPER, variance_reading=reading))
    far = np.array([-np.inf, -1e300, -50.0, 50.0, 1e300, np.inf])
    out = est(far)
    assert np.all(np.isfinite(out))
    np.testing.assert_array_equal(out, [est(-1.0)] * 3 + [est(1.0)] * 3)


def test_narrow_sets_no_zero_over_zero():
    # sigma = 1e-3 rad/s: at a midpoint both memberships are exp(-13889) = 0 in floating point
    est = FuzzyEstimator([-1.0, 0.0, 1.0], [1e-3] * 3, [0.1, 0.4, 0.9], -1.0, 1.0)
    x = np.array([-0.5, 0.5, 0.25])
    with np.errstate(invalid="ignore"):
        assert np.all(np.isnan(_naive(est, x)))  # the naive formula is 0/0 here
    np.testing.assert_allclose(est(x), [0.25, 0.65, 0.4], atol=1e-15)


def test_nan_input_gives_nan_not_a_number():
    est = intuitive_estimator(PAPER)
    out = est(np.array([0.0, np.nan]))
    assert np.isfinite(out[0]) and np.isnan(out[1])


# --------------------------------------------------------------------------- bad inputs
GOOD = dict(centres=[-1.0, 0.0, 1.0], sigmas=[0.2, 0.2, 0.2], consequents=[0.3, 0.5, 0.7],
            x_min=-1.0, x_max=1.0)


@pytest.mark.parametrize("change, match", [
    (dict(centres=[], sigmas=[], consequents=[]), "at least one rule"),
    (dict(sigmas=[0.2, 0.2]), r"sigmas must have shape \(3,\)"),
    (dict(consequents=[0.3, 0.5, 0.7, 0.9]), r"consequents must have shape \(3,\)"),
    (dict(sigmas=[0.2, 0.0, 0.2]), "sigmas must be > 0"),
    (dict(sigmas=[0.2, -0.1, 0.2]), "sigmas must be > 0"),
    (dict(centres=[-1.0, np.nan, 1.0]), "centres must be finite"),
    (dict(consequents=[0.3, np.nan, 0.7]), "consequents must be finite"),
    (dict(sigmas=[0.2, np.inf, 0.2]), "sigmas must be finite"),
    (dict(centres=[[-1.0, 0.0, 1.0]]), "1-D"),
    (dict(x_min=1.0, x_max=1.0), "x_min < x_max"),
    (dict(x_max=np.nan), "x_min < x_max"),
])
def test_estimator_rejects_bad_input(change, match):
    with pytest.raises(ValueError, match=match):
        FuzzyEstimator(**{**GOOD, **change})


@pytest.mark.parametrize("kwargs, match", [
    (dict(rules=()), r"one entry per input set \(n_sets = 7\), got 0"),
    (dict(rules=(2, 1, 0)), r"one entry per input set \(n_sets = 7\), got 3"),
    (dict(rules=(2, 2, 1, 1, 1, 0, 3)), r"fuzzy.rules\[6\] must be an integer in \[0, 2\]"),
    (dict(variance=0.0), "fuzzy.variance must be in"),
    (dict(variance=float("nan")), "fuzzy.variance must be finite"),
    (dict(variance_reading="var"), "fuzzy.variance_reading must be one of"),
    (dict(sigma_bounds=(0.5, 0.1)), r"fuzzy.sigma_bounds\[1\] must be in"),
    (dict(sigma_bounds=(0.1,)), "must be"),
    (dict(grid_alpha=1), "fuzzy.grid_alpha must be an integer"),
])
def test_fuzzy_params_reject_bad_input(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        FuzzyParams(**kwargs)


@pytest.mark.parametrize("kwargs, match", [
    (dict(rules_s=""), "rules_s must be a string"),
    (dict(rules_i="SSSBSS"), "got 7 and 6"),
    (dict(rules_s="BBBXBBB"), "rules_s must be a string"),
])
def test_weighting_params_reject_bad_input(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        WeightingParams(**kwargs)


def test_weights_and_optimiser_reject_bad_input():
    with pytest.raises(ValueError, match="omega_i must have shape"):
        NeuroFuzzyWeights([-1.0, 1.0], [0.3, 0.3], [0.0, 20.0], [20.0], -1.0, 1.0)
    with pytest.raises(ValueError, match="sigmas must be > 0"):
        NeuroFuzzyWeights([-1.0, 1.0], [0.3, 0.0], [0.0, 20.0], [20.0, 0.0], -1.0, 1.0)
    with pytest.raises(ValueError, match="objective must be one of"):
        optimal_estimator(SMALL, DIST, "l1")


# --------------------------------------------------------------------------- lower bounds
def test_worst_case_lower_bound_closed_form():
    # min_a / max_a of exp(-a x) over a in [-1, 1] are exp(-|x|), exp(|x|): half-range b sinh|x|
    td, al = design_grid(SMALL, -1.0, 1.0)
    assert lower_bounds(disturbance_grid(DIST, td, al))[1] == pytest.approx(B * math.sinh(1),
                                                                            rel=1e-14)
    # over a in [0, 1] the half-range is b |exp(-x) - 1| / 2, largest at x = -1
    td, al = design_grid(SMALL, 0.0, 1.0)
    assert lower_bounds(disturbance_grid(DIST, td, al))[1] == pytest.approx(B * (math.e - 1) / 2,
                                                                            rel=1e-14)


def test_rms_lower_bound_against_continuum_variance():
    # alpha ~ U[-1, 1]: var(b exp(-alpha x)) = b^2 (sinh(2x)/(2x) - (sinh(x)/x)^2)
    td = np.linspace(-1, 1, 201)
    al = np.linspace(-1, 1, 20001)
    x = np.where(td == 0, 1e-300, td)
    var = B**2 * (np.sinh(2 * x) / (2 * x) - (np.sinh(x) / x) ** 2)
    var[td == 0] = 0.0
    expected = math.sqrt(var.mean())
    assert lower_bounds(disturbance_grid(DIST, td, al))[0] == pytest.approx(expected, rel=1e-3)


@settings(max_examples=30, deadline=None)
@given(y=st.lists(st.floats(0.0, 1.0), min_size=7, max_size=7),
       s=st.lists(st.floats(0.05, 1.0), min_size=7, max_size=7))
def test_no_estimator_beats_the_lower_bound(y, s):
    est = FuzzyEstimator(np.linspace(-1, 1, 7), s, y, -1.0, 1.0)
    td, al = design_grid(SMALL, -1.0, 1.0)
    d = disturbance_grid(DIST, td, al)
    lb_rms, lb_max = lower_bounds(d)
    rms, mx = error_metrics(est, d, td)
    assert rms >= lb_rms * (1 - 1e-12)
    assert mx >= lb_max * (1 - 1e-12)


# --------------------------------------------------------------------------- eq. 17 sup
@pytest.mark.parametrize("alpha, c0", [((-1.0, 1.0), 0.5), ((-1.0, 1.0), 0.2), ((0.0, 1.0), 0.45)])
def test_sup_error_of_constant_estimator_closed_form(alpha, c0):
    est = FuzzyEstimator([0.0], [0.3], [c0], -1.0, 1.0)
    if alpha == (-1.0, 1.0):
        d_max, d_min = A + B * math.e + C, A + B / math.e - C   # (1, -1) and (-1, 1)
    else:
        d_max, d_min = A + B * math.e - C, A + B / math.e + C   # (-1, 1) and (1, 1)
    assert sup_abs_error(est, DIST, *alpha) == pytest.approx(max(d_max - c0, c0 - d_min),
                                                             rel=1e-12)


def test_sup_error_against_brute_force():
    est = _some_estimator()
    td = np.linspace(-1, 1, 4001)
    al = np.linspace(-1, 1, 401)
    brute = np.abs(disturbance_grid(DIST, td, al) - est(td)[:, None]).max()
    sup = sup_abs_error(est, DIST, -1.0, 1.0, n=301)
    assert brute <= sup + 1e-12
    assert sup - brute < 1e-6


# --------------------------------------------------------------------------- optimisation
def _grid(fz: FuzzyParams):
    td, al = design_grid(fz, DIST.alpha_min, DIST.alpha_max)
    return td, disturbance_grid(DIST, td, al)


def test_mse_optimum_matches_least_squares():
    res = optimal_estimator(SMALL, DIST, "mse")
    assert res.success and res.status == "Solve_Succeeded"
    td, d = _grid(SMALL)
    est = res.estimator
    mu = np.exp(-((td[:, None] - est.centres) ** 2) / (2 * est.sigmas**2))
    phi = mu / mu.sum(axis=1, keepdims=True)
    A_ = np.vstack([phi] * d.shape[1])
    b_ = d.T.ravel()
    y_ls = scipy.linalg.lstsq(A_, b_)[0]
    np.testing.assert_allclose(est.consequents, y_ls, atol=1e-7)
    assert res.objective == pytest.approx(np.mean((A_ @ y_ls - b_) ** 2), rel=1e-9)
    assert res.cross_check == pytest.approx(res.objective, rel=1e-9)


def test_minimax_optimum_matches_linear_program_and_bound():
    res = optimal_estimator(SMALL, DIST, "minimax")
    assert res.success and res.tie_break_status == "Solve_Succeeded"
    td, d = _grid(SMALL)
    est = res.estimator
    mu = np.exp(-((td[:, None] - est.centres) ** 2) / (2 * est.sigmas**2))
    phi = mu / mu.sum(axis=1, keepdims=True)
    rows, rhs = [], []
    for j in range(d.shape[1]):          # |d_ij - phi_i y| <= t for every grid point
        rows += [np.c_[phi, -np.ones(len(td))], np.c_[-phi, -np.ones(len(td))]]
        rhs += [d[:, j], -d[:, j]]
    lp = scipy.optimize.linprog(np.r_[np.zeros(7), 1.0], A_ub=np.vstack(rows),
                                b_ub=np.concatenate(rhs), bounds=[(None, None)] * 7 + [(0, None)],
                                method="highs-ds")
    assert lp.status == 0
    assert res.objective == pytest.approx(lp.fun, abs=2e-9)
    # ... and both sit on the theta_dot-only lower bound b sinh(1)
    assert lp.fun == pytest.approx(B * math.sinh(1), abs=1e-9)


@pytest.mark.parametrize("objective", ["mse", "minimax"])
def test_optimum_never_worse_than_intuitive_and_never_below_bound(objective):
    td, d = _grid(SMALL)
    lb_rms, lb_max = lower_bounds(d)
    i_rms, i_max = error_metrics(intuitive_estimator(SMALL), d, td)
    fixed = optimal_estimator(SMALL, DIST, objective, False)
    free = optimal_estimator(SMALL, DIST, objective, True)
    for res in (fixed, free):
        rms, mx = error_metrics(res.estimator, d, td)
        if objective == "mse":
            assert lb_rms * (1 - 1e-9) <= rms < i_rms
        else:
            assert lb_max * (1 - 1e-9) <= mx < i_max
        # consequents re-solved at IPOPT's widths by LS/LP are no better than IPOPT's
        assert res.objective == pytest.approx(res.cross_check, rel=1e-6)
    assert free.objective <= fixed.objective * (1 + 1e-9)


def test_solver_failure_is_a_status_not_an_exception(monkeypatch):
    monkeypatch.setitem(F._IPOPT_OPTS, "ipopt.max_iter", 1)
    fz = replace(SMALL, grid_alpha=17)   # not in the cache
    res = optimal_estimator(fz, DIST, "mse", True)
    assert not res.success
    assert res.status == "Maximum_Iterations_Exceeded"
    assert np.isfinite(res.objective) and np.isfinite(res.cross_check)
    optimal_estimator.cache_clear()      # do not leak the failed result


def test_optimisation_is_deterministic():
    fz = replace(SMALL, grid_alpha=19)
    a = optimal_estimator(fz, DIST, "minimax", False)
    optimal_estimator.cache_clear()
    b = optimal_estimator(fz, DIST, "minimax", False)
    assert a is not b
    np.testing.assert_array_equal(a.estimator.consequents, b.estimator.consequents)


# --------------------------------------------------------------------------- weighting
def test_eq21_is_tanh_of_half_argument():
    z = np.linspace(-30, 30, 601)
    printed = (1 - np.exp(-z)) / (1 + np.exp(-z))   # eq. 21 as printed
    w = NeuroFuzzyWeights([0.0], [1.0], [1.0], [2.0], -1.0, 1.0)
    ks, ki = w(np.zeros_like(z), z)                 # omega_sf = 1, omega_if = 2
    np.testing.assert_allclose(ks, printed, atol=1e-15)
    np.testing.assert_allclose(ki, (1 - np.exp(-2 * z)) / (1 + np.exp(-2 * z)), atol=1e-15)
    big = w(np.zeros(2), np.array([-1e6, 1e6]))
    assert np.all(np.isfinite(big[0])) and np.all(np.isfinite(big[1]))


def test_table3_weights_closed_form_at_zero():
    w = paper_weights(WeightingParams(), PAPER)
    g = math.exp(-(1 / 3) ** 2 / (2 * 0.02))          # neighbour membership at theta_dot = 0
    phi_z = 1 / (1 + 2 * g + 2 * g**4 + 2 * g**9)    # squared distances 1, 4, 9 x (1/3)^2
    om_s, om_i = w.omegas(np.array([0.0, 1.0, 5.0]))
    assert om_s[0] == pytest.approx(20 * (1 - phi_z), rel=1e-12)
    assert om_i[0] == pytest.approx(20 * phi_z, rel=1e-12)
    # opposite rules: omega_sf + omega_if = omega_min + omega_max everywhere
    np.testing.assert_allclose(om_s + om_i, 20.0, rtol=1e-14)
    ks, ki = w(0.0, 0.4)
    assert float(ks) == pytest.approx(math.tanh(20 * (1 - phi_z) * 0.4 / 2), rel=1e-12)
    assert float(ki) == pytest.approx(math.tanh(20 * phi_z * 0.4 / 2), rel=1e-12)


def test_normalised_weights_sum_to_one_and_have_a_limit_at_zero():
    w = paper_weights(WeightingParams(normalise=True), PAPER)
    x = np.linspace(-2, 2, 401)
    ks, ki = w(x, 0.4)
    np.testing.assert_allclose(ks + ki, 1.0, atol=1e-15)
    ks0, ki0 = w(x, 0.0)                               # f_s + f_i = 0: use the limit
    om_s, om_i = w.omegas(x)
    np.testing.assert_allclose(ks0, om_s / (om_s + om_i), atol=1e-15)
    raw = paper_weights(WeightingParams(), PAPER)
    assert np.all(raw(x, 0.0)[0] == 0)


def test_eq22_literal_gives_equal_weights():
    w = paper_weights(WeightingParams(rules_i="BBBSBBB"), PAPER)  # omega_sf = omega_if
    ks, ki = w(np.linspace(-1, 1, 11), 0.5)
    np.testing.assert_array_equal(ks, ki)


# --------------------------------------------------------------------------- stage and layering
def test_stage_table_shape(tmp_path):
    from verify.pipeline.stages.fuzzy import COLUMNS, build_variants, estimator_table

    variants = build_variants(SMALL, DIST)
    tab = estimator_table(variants, SMALL, DIST)
    assert list(tab.columns) == COLUMNS
    assert len(tab) == 12 and set(tab.alpha_range) == {"-1..1", "0..1"}
    # closed forms of the theta_dot-only lower bound (half the spread of d over alpha):
    # alpha in [-1, 1]: max_td b sinh|td| = b sinh 1; alpha in [0, 1]: b (e - 1) / 2 at td = -1
    b = DIST.b
    lb = tab.groupby("alpha_range").lower_bound_max.first()
    assert lb["-1..1"] == pytest.approx(b * np.sinh(1.0), rel=1e-9)
    assert lb["0..1"] == pytest.approx(b * (np.e - 1) / 2, rel=1e-9)
    assert Study(fuzzy=SMALL)  # the small grid is a valid study section


def test_stage_survives_a_crashing_optimiser(monkeypatch):
    import verify.pipeline.stages.fuzzy as stage

    def boom(*args, **kwargs):
        raise RuntimeError("solver exploded")

    monkeypatch.setattr(stage, "optimal_estimator", boom)
    tab = stage.estimator_table(stage.build_variants(SMALL, DIST), SMALL, DIST)
    bad = tab[tab.variant == "mse_optimal"]
    assert bad.solver_status.str.contains("solver exploded").all()
    assert bad.rms_error.isna().all()


def test_design_fuzzy_does_not_import_verify():
    tree = ast.parse(Path(F.__file__).read_text())
    names = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    names += [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    assert not [m for m in names if m.split(".")[0] == "verify"]


# --------------------------------------------------------------------------- fast paths
# The fast paths (a 1-D batch in the rules-first layout; FusedFuzzy's one membership
# evaluation for d_hat and both weights) are the one eq. 11 evaluated in another namespace.
# They are checked against the generic rules-last evaluation (a 2-D input) and against the
# naive formula, on random rule tables and inputs: to rounding, not to the bit.
@st.composite
def _rule_tables(draw, *, equal_widths: bool | None = None):
    n = draw(st.integers(1, 12))
    c = np.sort(np.array(draw(st.lists(st.floats(-2, 2), min_size=n, max_size=n, unique=True))))
    same = draw(st.booleans()) if equal_widths is None else equal_widths
    s = np.full(n, draw(st.floats(0.05, 1.0))) if same else np.array(
        draw(st.lists(st.floats(0.05, 1.0), min_size=n, max_size=n)))
    y = np.array(draw(st.lists(st.floats(-1, 1), min_size=n, max_size=n)))
    lo = float(c[0]) - draw(st.floats(0.0, 0.5))
    hi = max(float(c[-1]) + draw(st.floats(0.0, 0.5)), lo + 0.1)
    return c, s, y, lo, hi


def _inputs(seed: int, nb: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(-3, 3, nb) * 10.0 ** rng.integers(-4, 1, nb)


@settings(max_examples=80, deadline=None)
@given(_rule_tables(), st.integers(0, 2**31), st.integers(1, 300))
def test_batch_fast_path_is_the_generic_formula(table, seed, nb):
    c, s, y, lo, hi = table
    est = FuzzyEstimator(c, s, y, lo, hi)
    x = _inputs(seed, nb)
    fast = est(x)                       # 1-D: the rules-first layout
    generic = est(x[:, None])[:, 0]     # 2-D: the generic rules-last layout
    np.testing.assert_allclose(fast, generic, rtol=1e-13, atol=1e-15)
    # and the naive formula wherever no membership underflows
    u = np.clip(x, lo, hi)
    ok = np.min((u[:, None] - c) ** 2 / (2 * s**2), axis=1) < 300
    np.testing.assert_allclose(fast[ok], _naive(est, x[ok]), rtol=1e-11, atol=1e-14)


@settings(max_examples=80, deadline=None)
@given(_rule_tables(), st.integers(0, 2**31), st.integers(1, 300), st.booleans())
def test_fused_fuzzy_is_the_estimator_and_the_weights(table, seed, nb, normalise):
    from design.fuzzy import FusedFuzzy

    c, s, y, lo, hi = table
    rng = np.random.default_rng(seed)
    est = FuzzyEstimator(c, s, y, lo, hi)
    wts = NeuroFuzzyWeights(c, s, rng.uniform(0, 20, c.size), rng.uniform(0, 20, c.size), lo, hi,
                            normalise=normalise)
    fused = FusedFuzzy.build(est, wts)
    assert fused is not None
    x = _inputs(seed + 1, nb)
    dh, ks, ki = fused(x)
    want_dh = est(x[:, None])[:, 0]
    want_ks, want_ki = wts(x[:, None], want_dh[:, None])
    np.testing.assert_allclose(dh, want_dh, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(ks, want_ks[:, 0], rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(ki, want_ki[:, 0], rtol=1e-11, atol=1e-13)


def test_fused_fuzzy_uses_the_shift_when_memberships_can_underflow():
    # sets 0.5 apart with sigma = 0.005: between centres every membership is ~exp(-1250) = 0,
    # so the unshifted centre average would be 0/0; the fused path must shift then
    from design.fuzzy import FusedFuzzy

    c = np.array([-0.5, 0.0, 0.5])
    est = FuzzyEstimator(c, np.full(3, 0.005), [0.1, 0.2, 0.3], -0.5, 0.5)
    wts = NeuroFuzzyWeights(c, np.full(3, 0.005), [1.0, 2.0, 3.0], [3.0, 2.0, 1.0], -0.5, 0.5,
                            normalise=True)
    fused = FusedFuzzy.build(est, wts)
    assert not fused.shift_free
    x = np.array([-0.26, 0.24, 0.3])  # nearest centres: -0.5, 0.0, 0.5
    dh, ks, ki = fused(x)
    np.testing.assert_allclose(dh, [0.1, 0.2, 0.3], rtol=1e-12)
    assert np.all(np.isfinite(ks)) and np.allclose(ks + ki, 1.0)
