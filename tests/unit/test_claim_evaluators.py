"""Every claim evaluator of the simulate stage, on constructed runs that give each verdict (issue 13).

The runs are built by hand (no simulation): tracking errors, torques and divergence flags
chosen so that each rule's threshold is clearly met or clearly missed. Each evaluator is
called as :func:`verify.pipeline.stages.simulate.claims_table` calls it, ``evaluate(ctx, reading)``.
"""

from __future__ import annotations

import numpy as np
import pytest

from design.params import Study
from design.simulate import SimResult
from verify.pipeline.stages import simulate as st
from verify.pipeline.stages.simulate import ALPHAS, Batch

STUDY = Study()
R = "corrected"
T = np.round(np.arange(0.0, 20.0 + 1e-9, 0.01), 10)  # 20 s at 100 Hz: the windows of C05-C06
A = list(ALPHAS)
YES, PARTLY, NO, NA = "yes", "partly", "no", "n/a"


def _run(errors, taus=None, diverged=()) -> SimResult:
    """One run per alpha of ALPHAS: theta = -error (reference 0), tau given (default 0)."""
    nb = len(errors)
    e = np.array([np.broadcast_to(np.asarray(x, dtype=float), T.shape) for x in errors])
    tau = np.zeros((nb, T.size)) if taus is None else np.array(
        [np.broadcast_to(np.asarray(x, dtype=float), T.shape) for x in taus])
    div = np.array([i in diverged for i in range(nb)])
    theta = -e
    theta[div] = np.nan
    return SimResult(t=T, theta=theta, theta_ref=np.zeros(T.size), theta_m=theta, tau=tau,
                     tip=np.zeros_like(theta), diverged=div,
                     t_diverged=np.where(div, 1.0, np.nan), x_final=np.zeros((nb, 2)),
                     theta_dot=np.zeros_like(theta), theta_dot_m=np.zeros_like(theta),
                     noise=np.zeros_like(theta), alpha=np.array(A[:nb]))


def _batch(label, ref, noise, errors, taus=None, diverged=()) -> Batch:
    return Batch(R, label, ref, noise, np.array(ALPHAS), _run(errors, taus, diverged))


def _ctx(*batches: Batch, stab=None, estimator=None) -> dict:
    return {"batches": {(b.reading, b.controller, b.reference, b.noise): b for b in batches},
            "stab": stab or {}, "estimators": {R: estimator}, "study": STUDY}


def _alt(mean_abs: float, spread: float) -> np.ndarray:
    """An error alternating mean_abs +- spread: mean |e| = mean_abs, std(e) = spread."""
    return mean_abs + spread * np.where(np.arange(T.size) % 2 == 0, 1.0, -1.0)


def _claim(claim_fn) -> st.Claim:
    """The claim of :data:`CLAIMS` that ``claim_fn`` evaluates (its thresholds are the claim's)."""
    found = [c for c in st.CLAIMS if c.evaluate is claim_fn]
    assert len(found) == 1, f"{claim_fn.__name__} evaluates {len(found)} claims"
    return found[0]


def _verdict(claim_fn, ctx) -> str:
    return claim_fn(ctx, R, _claim(claim_fn))[1]


# --------------------------------------------------------------------------- C01
def test_c01_estimator_error():
    d = STUDY.disturbance
    exact = lambda td: d.torque(np.asarray(td), 0.0)  # noqa: E731 - sup error b (e - 1) = 0.34 < 0.4
    near = lambda td: exact(td) + 0.5 * (np.abs(td) > 0.5)  # noqa: E731 - good only near 0
    assert _verdict(st._c_estimator, _ctx(estimator=exact)) == YES
    assert _verdict(st._c_estimator, _ctx(estimator=near)) == PARTLY
    assert _verdict(st._c_estimator, _ctx(estimator=lambda td: np.full(np.shape(td), 10.0))) == NO
    # without an estimator the evaluator raises and the table reports n/a
    table = st.claims_table(_ctx(estimator=None))
    assert table.set_index("claim_id").loc["C01", f"holds_{R}"] == NA


# --------------------------------------------------------------------------- C02
@pytest.mark.parametrize("errors, diverged, verdict", [
    ([0.5, 0.5, 0.5], (), YES),        # fails to track at every alpha: the claim holds
    ([0.01, 0.01, 0.01], (0,), PARTLY),  # diverges at alpha = -1 only
    ([0.01, 0.01, 0.01], (), NO),
])
def test_c02_hinf_alone(errors, diverged, verdict):
    ctx = _ctx(_batch("hinf", "sine", False, errors, diverged=diverged))
    assert _verdict(st._c_hinf_alone, ctx) == verdict


def test_c02_without_the_controller_is_na():
    assert _verdict(st._c_hinf_alone, _ctx()) == NA


# --------------------------------------------------------------------------- C03, C15
@pytest.mark.parametrize("re_022, re_2, verdict", [(-0.1, 0.2, YES), (0.1, 0.2, PARTLY), (-0.1, -0.2, NO)])
def test_c03_k2_unstable(re_022, re_2, verdict):
    stab = {(R, "hybrid"): {"max_re_rigid": re_022}, (R, "hybrid_K2"): {"max_re_rigid": re_2}}
    assert _verdict(st._c_k2_unstable, _ctx(stab=stab)) == verdict
    assert _verdict(st._c_k2_unstable, _ctx()) == NA


@pytest.mark.parametrize("re, diverged, verdict", [(-0.1, (), YES), (0.1, (), PARTLY),
                                                   (-0.1, (2,), PARTLY), (0.1, (1,), NO)])
def test_c15_robust(re, diverged, verdict):
    stab = {(R, "hybrid"): {"max_re_rigid": re, "max_re_flex": re}}
    ctx = _ctx(_batch("hybrid", "sine", False, [0.0] * 3, diverged=diverged),
               _batch("hybrid", "square", False, [0.0] * 3), stab=stab)
    assert _verdict(st._c_robust, ctx) == verdict
    assert _verdict(st._c_robust, _ctx(stab=stab)) == NA


# --------------------------------------------------------------------------- C04
@pytest.mark.parametrize("e_022, e_2, d_2, verdict", [
    ([0.01] * 3, [0.02] * 3, (), YES),
    ([0.03, 0.01, 0.01], [0.02] * 3, (), PARTLY),
    ([0.03] * 3, [0.02] * 3, (), NO),
    ([0.03] * 3, [0.02] * 3, (0, 1, 2), YES),  # a diverged run is the worst
])
def test_c04_k022_better(e_022, e_2, d_2, verdict):
    ctx = _ctx(_batch("hybrid", "sine", False, e_022), _batch("hybrid_K2", "sine", False, e_2, diverged=d_2))
    assert _verdict(st._c_k022_better, ctx) == verdict


def test_c04_without_the_controllers_is_na():
    assert _verdict(st._c_k022_better, _ctx()) == NA


# --------------------------------------------------------------------------- C05, C06
def test_c05_hybrid_tracks_the_sine_after_5_s():
    late = np.where(T >= 5.0, 0.05, 1.0)  # large transient, small after 5 s
    bad = np.where(T >= 5.0, 0.2, 0.0)
    assert _verdict(st._c_hybrid_sine, _ctx(_batch("hybrid", "sine", False, [late] * 3))) == YES
    assert _verdict(st._c_hybrid_sine, _ctx(_batch("hybrid", "sine", False, [late, bad, late]))) == PARTLY
    assert _verdict(st._c_hybrid_sine, _ctx(_batch("hybrid", "sine", False, [late] * 3,
                                                   diverged=(0, 1, 2)))) == NO
    assert _verdict(st._c_hybrid_sine, _ctx()) == NA


def test_c06_hybrid_tracks_the_square_before_each_edge():
    win = ((T >= 8.0) & (T < 10.0)) | ((T >= 18.0) & (T < 20.0))
    good = np.where(win, 0.04, 0.9)  # off the windows anything goes
    bad = np.where(win, 0.06, 0.0)
    assert _verdict(st._c_hybrid_square, _ctx(_batch("hybrid", "square", False, [good] * 3))) == YES
    assert _verdict(st._c_hybrid_square, _ctx(_batch("hybrid", "square", False, [good, good, bad]))) == PARTLY
    assert _verdict(st._c_hybrid_square, _ctx(_batch("hybrid", "square", False, [bad] * 3))) == NO
    assert _verdict(st._c_hybrid_square, _ctx()) == NA


# --------------------------------------------------------------------------- C07, C08
def test_c07_torque_smooth():
    smooth = np.sin(T)  # max |dtau| / range = 0.01 / 2
    jump = np.sin(T) + (T > 10.0)  # a step of 1 in a range of 3: 33 %
    mk = lambda taus: _ctx(_batch("hybrid", "sine", False, [0.0] * 3, taus=taus))  # noqa: E731
    assert _verdict(st._c_torque_smooth, mk([smooth] * 3)) == YES
    assert _verdict(st._c_torque_smooth, mk([smooth, jump, smooth])) == PARTLY
    assert _verdict(st._c_torque_smooth, mk([jump] * 3)) == NO
    assert _verdict(st._c_torque_smooth, _ctx()) == NA


def test_c08_substantiation_curve_positive():
    # theta = -error; eq. 26 at t = 0 is -theta(0)^2 / 2: negative for a nonzero start
    mk = lambda errs: _ctx(_batch("hybrid", "sine", False, errs))  # noqa: E731
    assert _verdict(st._c_substantiation, mk([0.0] * 3)) == YES
    assert _verdict(st._c_substantiation, mk([0.0, 1.0, 0.0])) == PARTLY
    assert _verdict(st._c_substantiation, mk([1.0] * 3)) == NO
    assert _verdict(st._c_substantiation, _ctx()) == NA


# --------------------------------------------------------------------------- C09
@pytest.mark.parametrize("noisy, verdict", [([0.3] * 3, YES), ([0.3, 0.1, 0.1], PARTLY), ([0.1] * 3, NO)])
def test_c09_smc_vulnerable(noisy, verdict):
    # MSE ratio = (noisy / clean)^2: 9 (>= 2: vulnerable) or 1
    ctx = _ctx(_batch("smc", "sine", True, noisy), _batch("smc", "sine", False, [0.1] * 3))
    assert _verdict(st._c_smc_vulnerable, ctx) == verdict
    assert _verdict(st._c_smc_vulnerable, _ctx()) == NA


# --------------------------------------------------------------------------- C10, C11
@pytest.mark.parametrize("label, mean_ref, std_ref", [("smc", 0.04, 0.03), ("hybrid", 0.02, 0.01)])
def test_c10_c11_error_value(label, mean_ref, std_ref):
    # C10 (SMC) and C11 (hybrid) each get their own closure of _c_error_value
    ev = next(c.evaluate for c in st.CLAIMS if c.params.get("mean_rad") == mean_ref
              and c.params.get("std_rad") == std_ref)
    match, off = _alt(mean_ref, std_ref), _alt(3 * mean_ref, std_ref)
    mk = lambda errs, div=(): _ctx(_batch(label, "sine", True, errs, diverged=div))  # noqa: E731
    assert _verdict(ev, mk([match] * 3)) == YES
    assert _verdict(ev, mk([match, off, off])) == PARTLY
    assert _verdict(ev, mk([off] * 3)) == NO
    assert _verdict(ev, mk([match] * 3, div=(0,))) == PARTLY
    assert _verdict(ev, _ctx()) == NA


# --------------------------------------------------------------------------- C12, C13, C14
@pytest.mark.parametrize("hybrid, verdict", [([0.01] * 3, YES), ([0.01, 0.2, 0.2], PARTLY), ([0.2] * 3, NO)])
def test_c12_hybrid_lower_error(hybrid, verdict):
    ctx = _ctx(_batch("hybrid", "sine", True, [_alt(h, h / 2) for h in hybrid]),
               _batch("smc", "sine", True, [_alt(0.1, 0.05)] * 3))
    assert _verdict(st._c_hybrid_lower_error, ctx) == verdict
    assert _verdict(st._c_hybrid_lower_error, _ctx()) == NA


@pytest.mark.parametrize("hybrid_noisy, verdict", [([0.11] * 3, YES), ([0.11, 0.5, 0.5], PARTLY), ([0.5] * 3, NO)])
def test_c13_less_sensitive(hybrid_noisy, verdict):
    # dMSE = noisy^2 - 0.1^2: 0.0021 (hybrid) vs 0.03 (smc, noisy 0.2), or 0.24
    ctx = _ctx(_batch("hybrid", "sine", True, hybrid_noisy), _batch("hybrid", "sine", False, [0.1] * 3),
               _batch("smc", "sine", True, [0.2] * 3), _batch("smc", "sine", False, [0.1] * 3))
    assert _verdict(st._c_less_sensitive, ctx) == verdict
    assert _verdict(st._c_less_sensitive, _ctx()) == NA


@pytest.mark.parametrize("hybrid_noise, verdict", [([0.01] * 3, YES), ([0.01, 1.0, 1.0], PARTLY), ([1.0] * 3, NO)])
def test_c14_low_pass(hybrid_noise, verdict):
    # rms(tau_noise - tau_clean) = the added level; the SMC's is 0.1
    clean = [np.sin(T)] * 3
    ctx = _ctx(_batch("hybrid", "sine", True, [0.0] * 3, taus=[np.sin(T) + h for h in hybrid_noise]),
               _batch("hybrid", "sine", False, [0.0] * 3, taus=clean),
               _batch("smc", "sine", True, [0.0] * 3, taus=[np.sin(T) + 0.1] * 3),
               _batch("smc", "sine", False, [0.0] * 3, taus=clean))
    assert _verdict(st._c_low_pass, ctx) == verdict
    assert _verdict(st._c_low_pass, _ctx()) == NA


def test_every_claim_has_an_evaluator_tested_here():
    # a new claim must get its test here: the evaluators above, by function
    tested = {st._c_estimator, st._c_hinf_alone, st._c_k2_unstable, st._c_k022_better, st._c_hybrid_sine,
              st._c_hybrid_square, st._c_torque_smooth, st._c_substantiation, st._c_smc_vulnerable,
              st._c_hybrid_lower_error, st._c_less_sensitive, st._c_low_pass, st._c_robust}
    untested = [c.cid for c in st.CLAIMS if c.evaluate not in tested
                and getattr(c.evaluate, "__qualname__", "").split(".")[0] != "_c_error_value"]
    assert not untested
