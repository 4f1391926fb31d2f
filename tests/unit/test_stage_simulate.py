"""Helpers of the ``simulate`` stage against closed forms and hand-made runs (issue 4)."""

from __future__ import annotations

import numpy as np
import pytest

from design.simulate import SimResult
from verify.common.io import canonical_csv
from verify.pipeline.stages.simulate import (
    ALPHAS,
    CLAIMS,
    TRACK_COLS,
    Batch,
    _verdict,
    metrics,
    tracking_table,
)
from verify.study.metrics import substantiation_curve


def test_substantiation_curve_closed_form():
    # theta = sin t, tau = 2 (held): int_0^t sin^2 = t/2 - sin(2t)/4, int tau^2 = 4 t,
    # eq. 26 with M = 1: t/2 - sin(2t)/4 + 4t - sin(t)^2 / 2.
    t = np.linspace(0.0, 20.0, 20001)
    got = substantiation_curve(t, np.sin(t), np.full_like(t, 2.0))
    exact = t / 2 - np.sin(2 * t) / 4 + 4 * t - 0.5 * np.sin(t) ** 2
    np.testing.assert_allclose(got, exact, atol=2e-6)
    # M scales only the storage term
    got3 = substantiation_curve(t, np.sin(t), np.full_like(t, 2.0), M=3.0)
    np.testing.assert_allclose(got3 - got, -np.sin(t) ** 2, atol=1e-12)


def _fake_batch() -> Batch:
    t = np.linspace(0.0, 1.0, 11)
    nb = len(ALPHAS)
    ref = np.ones_like(t)
    theta = np.vstack([np.full_like(t, 0.9), np.full_like(t, 0.8), np.full_like(t, 0.7)])
    tau = np.vstack([np.arange(11.0), np.full(11, 2.0), np.full(11, 3.0)])
    diverged = np.array([False, True, False])
    theta[1, 5:] = np.nan
    tau[1, 5:] = np.nan
    res = SimResult(t=t, theta=theta, theta_ref=ref, theta_m=theta, tau=tau, tip=0 * theta,
                    diverged=diverged, t_diverged=np.array([np.nan, 0.5, np.nan]),
                    x_final=np.zeros((nb, 2)))
    return Batch("paper", "hybrid", "sine", False, np.array(ALPHAS), res)


def test_metrics_by_hand_and_diverged_rows_blank():
    b = _fake_batch()
    m0 = metrics(b, ALPHAS[0])  # e = 0.1 everywhere, tau = 0..10
    assert m0["mean_error"] == pytest.approx(0.1) and m0["std_error"] == pytest.approx(0.0, abs=1e-15)
    assert m0["mse"] == pytest.approx(0.01) and m0["max_abs_error"] == pytest.approx(0.1)
    assert m0["rms_torque"] == pytest.approx(np.sqrt(np.mean(np.arange(11.0) ** 2)))
    assert m0["torque_total_variation"] == pytest.approx(10.0)
    assert not m0["diverged"]
    m1 = metrics(b, ALPHAS[1])
    assert m1["diverged"] and m1["t_diverged"] == 0.5 and m1["n_diverged"] == 1
    for k in ("mean_error", "mean_abs_error", "std_error", "mse", "max_abs_error", "rms_torque",
              "torque_total_variation"):
        assert np.isnan(m1[k])
    df = tracking_table({("paper", "hybrid", "sine", False): b})
    assert list(df.columns) == TRACK_COLS
    line = canonical_csv(df).decode().splitlines()[2]  # the diverged row: blanks, not "nan"
    assert "nan" not in line.lower() and ",,,,,,," in line


def test_failed_batch_gives_status_rows():
    b = Batch("corrected", "hinf", "sine", False, np.array(ALPHAS), None, "error: RuntimeError: x")
    m = metrics(b, 0.0)
    assert m["status"].startswith("error") and np.isnan(m["mse"]) and not m["diverged"]


@pytest.mark.parametrize("flags, verdict", [
    ([True, True, True], "yes"), ([True, False, False], "partly"), ([False, False, False], "no"),
    ([None, None, None], "n/a"), ([True, True, None], "partly"), ([False, None, None], "no")])
def test_verdict_rule(flags, verdict):
    assert _verdict(flags) == verdict


def test_claims_have_unique_ids():
    ids = [c.cid for c in CLAIMS]
    assert len(ids) == len(set(ids)) >= 15
    assert ids == sorted(ids)


@pytest.mark.parametrize("cid", [c.cid for c in CLAIMS])
def test_claim_without_runs_is_na_not_an_error(cid):
    # every claim is decided by its evaluator from runs alone: with no run at all it says n/a
    # (C01 reads only the estimator: a zero estimate misses d by > 0.4 N m, "no"), never
    # falls into the table's error path; tests/unit/test_claim_evaluators.py gives each verdict
    from design.params import Study
    from verify.pipeline.stages.simulate import claims_table

    ctx = {"batches": {}, "stab": {}, "estimators": {r: (lambda td: np.zeros(np.shape(td)))
                                                     for r in ("paper", "corrected", "optimised")},
           "study": Study()}
    row = claims_table(ctx).set_index("claim_id").loc[cid]
    for r in ("paper", "corrected", "optimised"):
        assert not str(row[f"ours_{r}"]).startswith("error"), (r, row[f"ours_{r}"])
        assert row[f"holds_{r}"] == ("no" if cid == "C01" else "n/a"), r
