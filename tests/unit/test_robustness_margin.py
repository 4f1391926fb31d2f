"""``robustness_margin`` as MATLAB's ``robstab`` (issue 21 item 3).

References: the rigid link's closed-loop characteristic polynomial with the derivative
filter, ``(J s^2 - k s + kp)(tau_f s + 1) + kd s`` with ``k = c - b alpha`` and ``J = I_h +
rho L^3 / 3 + m L^2``, written out here and decided by Routh-Hurwitz on a fine grid of the
scaled box (independent of the LMIs and of the eigenvalue scan); on the stability boundary
of a cubic ``a3 s^3 + a2 s^2 + a1 s + a0`` the roots ``+-j sqrt(a1 / a3)`` give the critical
frequency; zeta's range [0, 0.02] about 0.005 reaches 0 at scaling 0.005 / 0.005 = 1.
"""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from design.params import Study
from verify import api

STUDY = Study()
D, P = STUDY.disturbance, STUDY.plant
TAU_F = 0.05  # a slow derivative filter, so that the inertia matters to stability
KP, KD = 50.0, 0.5
K = control.ss([], [], [], [[-KP, -KD]])
ARM = api.build_plant({"simulation": {"derivative_tau": TAU_F}, "discretisation": {"n_modes": 0}})
M_RANGE = STUDY.montecarlo.param("m").support  # (0.48, 0.72) about m = 0.6


def _coefficients(alpha: float, m: float) -> tuple[float, float, float, float]:
    J = P.I_h + P.rho * P.L**3 / 3 + m * P.L**2
    k = D.c - D.b * alpha
    return J * TAU_F, J - k * TAU_F, KP * TAU_F + KD - k, KP


def _hurwitz(alpha: float, m: float) -> bool:
    a3, a2, a1, a0 = _coefficients(alpha, m)
    return min(a3, a2, a1, a0) > 0 and a2 * a1 > a3 * a0


def _box_stable(s: float, params: tuple[str, ...], n: int = 61) -> bool:
    alphas = np.linspace(-s, s, n) if "alpha" in params else [0.0]
    m0 = P.m
    lo, hi = m0 - s * (m0 - M_RANGE[0]), m0 + s * (M_RANGE[1] - m0)
    ms = np.linspace(lo, hi, n) if "m" in params else [m0]
    return all(_hurwitz(a, m) for a in alphas for m in ms)


def _true_margin(params: tuple[str, ...]) -> float:
    good, bad = 0.0, 4.0
    while bad - good > 1e-5:
        mid = 0.5 * (good + bad)
        good, bad = (mid, bad) if _box_stable(mid, params) else (good, mid)
    return good


def test_joint_margin_agrees_with_routh_hurwitz_and_is_below_each_alone():
    joint = api.robustness_margin(K, ARM, parameters=["alpha", "m"])
    alone = api.robustness_margin(K, ARM, parameters=["alpha"])
    exact_joint, exact_alpha = _true_margin(("alpha", "m")), _true_margin(("alpha",))
    assert exact_joint < exact_alpha - 0.02  # the premise: the inertia matters here
    for m, exact in ((joint, exact_joint), (alone, exact_alpha)):
        assert m.lower <= exact + 1e-4, "certified beyond the true margin"
        assert exact - 1e-4 <= m.upper <= exact + 0.02 / 8 + 1e-4, "the destabilising case is not at the boundary"
        assert m.lower >= exact - 0.02
    assert joint.upper < alone.lower  # jointly, not each alone
    # the destabilising case is one: Routh-Hurwitz fails there, and it lies on the scaled box
    a, mm = joint.destabilising["alpha"], joint.destabilising["m"]
    assert not _hurwitz(a, mm)
    assert a == pytest.approx(-joint.upper, rel=1e-9) and mm == pytest.approx(
        P.m - joint.upper * (P.m - M_RANGE[0]), rel=1e-9)
    a3, _, a1, _ = _coefficients(a, mm)
    assert joint.critical_frequency == pytest.approx(math.sqrt(a1 / a3), rel=0.02)
    df = joint.to_pandas()
    assert list(df.parameter) == ["alpha", "m"] and (df.lower == joint.lower).all()
    np.testing.assert_allclose(df.destabilising, [a, mm])


def test_summary_reads_like_robstab():
    m = api.robustness_margin(K, ARM, parameters=["alpha", "m"])
    text = repr(m)
    assert "scaled jointly" in text and "alpha, m" in text
    assert f"holds for up to {100 * m.lower:.4g}% of the modeled uncertainty" in text
    assert "There is a destabilising case at" in text and "rad/s" in text
    assert "<table" in m._repr_html_()


def test_zeta_margin_is_the_physical_limit_where_damping_reaches_zero():
    arm = api.build_plant(n_modes=1)
    pd = -control.tf([0.6 + 2 * 0.01, 2.0], [0.01, 1])
    m = api.robustness_margin(pd, arm, parameters=["zeta"], n_grid=3)
    lo, hi = STUDY.montecarlo.param("zeta").support
    assert lo == 0.0
    assert m.lower == pytest.approx(P.zeta / (P.zeta - lo), rel=1e-12) == pytest.approx(1.0)
    assert m.searched == m.lower and math.isinf(m.upper) and math.isinf(m.not_certified)
    assert "zeta reaches 0" in m.limited_by and "damping reaches 0" in m.limited_by
    assert "physical limit, not a stability limit" in repr(m)


def test_upper_is_a_destabilising_case_not_where_the_certificate_stops():
    # the circle criterion's sector widens with the alpha interval: it stops holding long before
    # the loop loses stability. `not_certified` is where it stops, `upper` where Routh-Hurwitz
    # says the loop is lost
    m = api.robustness_margin(K, ARM, parameters=["alpha"], kind="circle_sector", max_scale=3.0)
    exact = _true_margin(("alpha",))
    assert m.lower < m.not_certified <= m.lower + 0.02 < exact - 0.5
    assert exact - 1e-4 <= m.upper <= exact + 0.02 / 8 + 1e-4
    assert not _hurwitz(m.destabilising["alpha"], P.m)
    text = repr(m)
    assert f"holds for up to {100 * m.lower:.4g}%" in text and f"destabilising case at {100 * m.upper:.4g}%" in text


def _linear_arm():
    """The rigid link as a user's own alpha-family, J theta'' = tau + (c - b alpha) theta'."""
    from design.lti import LinearArm

    J = P.J_rigid
    return LinearArm(lambda a: control.ss([[0, 1], [0, D.slope(a) / J]], [[0], [1 / J]], [[1, 0], [0, 1]], 0),
                     -1.0, 1.0)


@pytest.mark.parametrize("kwargs, match", [
    ({"parameters": ["L"]}, "has no range"),  # not in montecarlo.uncertain
    ({"parameters": ["alpha", "alpha"]}, "distinct"),
    ({"parameters": []}, "at least one"),
    ({"kind": "nyquist"}, "unknown certificate kind"),
    ({"tol": 0.0}, "tol must be a finite number > 0"),
    ({"tol": 5.0}, "tol must be below max_scale"),
    ({"max_scale": math.inf}, "max_scale must be a finite number"),
    ({"n_grid": 1}, "n_grid must be None"),
    ({"n_scan": -1}, "n_scan must be an integer"),
])
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        api.robustness_margin(K, ARM, **kwargs)


def test_a_users_own_arm_has_only_alpha():
    with pytest.raises(ValueError, match="has no range.*on the study's model"):
        api.robustness_margin(K, _linear_arm(), parameters=["m"])
    m = api.robustness_margin(K, _linear_arm(), study=ARM.study, parameters=["alpha"])
    assert m.lower == pytest.approx(api.robustness_margin(K, ARM, parameters=["alpha"]).lower, abs=1e-9)
    assert m.upper == pytest.approx(_true_margin(("alpha",)), abs=0.02 / 8 + 1e-4)
