"""Outward rounding, the rigorous sector, and proof artefacts that re-check without a solver (issue 12).

References are independent of the code under test: Python's ``decimal`` (correctly
rounded exp at 60 digits) for the sector, closed forms for norms and passivity
indices (1/(s+a): ||G||_inf = 1/a), exact integer arithmetic for the rounding.
"""

from __future__ import annotations

import math
import warnings
from decimal import Decimal, localcontext
from fractions import Fraction

import control
import numpy as np
import pytest
from flint import fmpq, fmpq_mat
from hypothesis import given, settings
from hypothesis import strategies as st

from verify.certify import bounds, exact, lmi, proofs

warnings.filterwarnings("ignore", message="Solution may be inaccurate")
CLARABEL = ("CLARABEL",)


# --------------------------------------------------------------------------- outward rounding
@settings(max_examples=300, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False, min_value=-1e300, max_value=1e300),
       st.integers(1, 15))
def test_outward_rounding_is_on_the_safe_side_and_as_tight_as_the_digits(x, digits):
    u, d = bounds.up(x, digits), bounds.down(x, digits)
    fx = Fraction(x)
    assert d.value <= fx <= u.value
    # exact values of the printed texts, and no more digits than asked
    assert bounds.parse(u.text) == u.value and bounds.parse(d.text) == d.value
    for p in (u, d):
        mant = p.text.lstrip("-").split("e")[0].replace(".", "").lstrip("0")
        assert len(mant) <= digits
    # tight: the two are adjacent on the digits' grid (or equal when x is on it)
    if x != 0:
        e = math.floor(math.log10(abs(x)))
        unit = Fraction(10) ** (e - digits + 1)
        assert u.value - d.value <= unit * 10  # one step of the grid (x near a power of ten: 10)
    if u.value == d.value:
        assert fx == u.value


@pytest.mark.parametrize(("x", "digits", "up", "down"), [
    (0.0193892653066996, 8, "0.019389266", "0.019389265"),   # the gamma, printed 0.019389265 before
    (0.1, 3, "0.101", "0.1"),                                  # binary 0.1 is above 1/10
    (1e-6, 3, "1e-06", "9.99e-07"),                            # binary 1e-6 is below 10^-6
    (-2.5e-5, 3, "-2.5e-05", "-2.51e-05"),
    (123456789.0, 3, "1.24e+08", "1.23e+08"),
    (0.0, 6, "0", "0"),
    (1.0, 6, "1", "1"),
])
def test_outward_rounding_examples(x, digits, up, down):
    assert bounds.up(x, digits).text == up
    assert bounds.down(x, digits).text == down


def test_non_finite_and_bad_digits():
    assert bounds.up(math.inf).text == "inf" and bounds.up(None).text == "none"
    assert bounds.down(math.nan).value is None
    with pytest.raises(ValueError, match="digits"):
        bounds.up(1.0, 0)
    with pytest.raises(ValueError, match="decimal number"):
        bounds.parse("1/3")


def test_qsr_gain_is_an_upper_bound_of_the_closed_form():
    rho, nu = Fraction(127617, 10**6), Fraction(2, 100)
    with localcontext() as c:
        c.prec = 60
        R, N = Decimal(rho.numerator) / rho.denominator, Decimal(nu.numerator) / nu.denominator
        ref = (1 + (1 + 4 * R * N).sqrt()) / (2 * R)
    g = bounds.qsr_l2_gain(rho, nu, 6)
    assert g.value >= Fraction(ref) and g.value - Fraction(ref) < Fraction(1, 10**4)
    assert bounds.qsr_l2_gain(Fraction(0), nu).text == "inf"


# --------------------------------------------------------------------------- the sector, rigorously
def _sector_reference(b: float, r: float, a: float) -> Fraction:
    """b (exp(-a r) - 1 + a r) / r at 60 digits (decimal, correctly rounded exp)."""
    with localcontext() as c:
        c.prec = 60
        B, R, A = Decimal(b), Decimal(r), Decimal(a)
        return Fraction(B * ((-A * R).exp() - 1 + A * R) / R)


@pytest.mark.parametrize(("b", "r", "lo", "hi"), [(0.2, 1.0, -1.0, 1.0), (0.2, 0.37, -1.0, 0.5),
                                                  (0.05, 3.0, -0.25, 1.0), (0.2, 1e-7, -1.0, 1.0)])
def test_exp_term_sector_is_rigorous(b, r, lo, hi):
    k1, k2 = lmi.exp_term_sector(b, r, lo, hi)
    q1, q2 = lmi.exp_term_sector_exact(b, r, lo, hi)
    true_hi = max(Fraction(0), *(_sector_reference(b, r, a) for a in (lo, hi)))
    true_lo = min(Fraction(0), *(-_sector_reference(b, -r, a) for a in (lo, hi)))
    assert Fraction(k2) >= q2 >= true_hi and Fraction(k1) <= q1 <= true_lo
    # and tight: a few ulps outside
    assert Fraction(k2) - true_hi <= 4 * Fraction(math.ulp(k2)) + Fraction(1, 10**40)
    if r < 1e-3:
        return  # (a float grid of phi(v)/v is itself cancellation noise there)
    # the sampling check: phi(v)/v over a grid never leaves [k1, k2]
    v = np.linspace(-r, r, 401)
    v = v[v != 0]
    for a in np.linspace(lo, hi, 41):
        ratio = b * (np.exp(-a * v) - 1 + a * v) / v
        assert ratio.max() <= k2 + 1e-15 and ratio.min() >= k1 - 1e-15


def test_the_float_formula_can_round_below_the_true_sector():
    # why the rigorous bound: the plain float evaluation of k2 lands one rounding *below* the
    # true value here (b = 0.2, r = 1, alpha = -1: 0.2 (e - 2) = 0.14365636569180904...)
    b, r, a = 0.2, 1.0, -1.0
    naive = b * (math.exp(-a * r) - 1 + a * r) / r
    assert Fraction(naive) < _sector_reference(b, r, a) <= Fraction(lmi.exp_term_sector(b, r, -1.0, 1.0)[1])


def test_sector_certificate_checks_the_exact_sector_product():
    k1, k2 = lmi.exp_term_sector(0.2, 1.0, -1.0, 1.0)
    poly = lmi.single_system(control.tf([1], [1, 2]))
    c = lmi.sector_certificate(poly, k1, k2, solvers=CLARABEL)
    assert c.exact == {"k1k2": Fraction(k1) * Fraction(k2), "k1pk2": Fraction(k1) + Fraction(k2)}
    vals = exact.exact_values(c)
    assert vals["k1k2"] == fmpq(*Fraction(k1 * 1).as_integer_ratio()) * fmpq(*Fraction(k2).as_integer_ratio())
    assert Fraction(k1 * k2) != Fraction(k1) * Fraction(k2)  # the float product is a rounding
    sec = lmi.printed_sector(k1, k2)
    assert sec.k1_printed.value <= Fraction(k1) and Fraction(k2) <= sec.k2_printed.value
    assert exact.exact_check(c, substitute=sec.printed_exact).passed


# --------------------------------------------------------------------------- encoding
def test_matrix_and_scalar_encoding_round_trip_exactly():
    X = np.array([[0.1, -3.0, 1e-300], [2.5e10, 0.0, -1 / 3]])
    enc = proofs.mat_text(X)
    assert enc["shape"] == [2, 3] and len(enc["rows"]) == 2
    np.testing.assert_array_equal(proofs.floats_value(enc), X)  # bit for bit
    Q = fmpq_mat([[fmpq(1, 3), 2], [fmpq(-5, 7), 0]])
    assert proofs.mat_value(proofs.mat_text(Q)) == Q
    for q in (fmpq(-3, 4), fmpq(0), fmpq(10**30 + 1, 2**70)):
        assert proofs.q_value(proofs.q_text(q)) == q
    assert proofs.q_text(0.5) == "1/2" and proofs.q_text(Fraction(6, 3)) == "2"
    # an exact rational that is not a float is refused as system data
    with pytest.raises(proofs.ProofFormatError, match="not a binary64 float"):
        proofs.floats_value(proofs.mat_text(Q))


@pytest.mark.parametrize(("obj", "match"), [
    ("0.5", "exact rational"), ("1 / 2", "exact rational"), ("1/0", "zero denominator"), (0.5, "exact rational"),
    ({"shape": [1, 2], "den": "1", "rows": ["1"]}, "2 integers"),
    ({"shape": [2, 1], "den": "1", "rows": ["1"]}, "needs 2 rows"),
    ({"shape": [1, 1], "den": "0", "rows": ["1"]}, "positive integer"),
    ({"shape": [1, 1], "den": "1", "rows": ["x"]}, "integers"),
    ({"shape": [1, 1], "rows": ["1"]}, "exactly the keys"),
])
def test_malformed_values_are_clear_errors(obj, match):
    with pytest.raises(proofs.ProofFormatError, match=match):
        proofs.value_value(obj) if isinstance(obj, dict) else proofs.q_value(obj)


def test_canonical_json_has_no_floats_and_one_matrix_row_per_line():
    art = {"format": proofs.FORMAT, "b": {"M": proofs.mat_text(np.eye(3))}, "a": "1/2"}
    text = proofs.dumps(art).decode()
    assert text.index('"a"') < text.index('"b"') and text.endswith("}\n")
    assert '"1 0 0"' in text and text.count("\n") > 6
    assert proofs.loads(text) == art
    with pytest.raises(TypeError, match="no floats"):
        proofs.dumps({"x": 0.5})
    with pytest.raises(proofs.ProofFormatError, match="not JSON"):
        proofs.loads(b"{nope")
    with pytest.raises(proofs.ProofFormatError, match="artefact"):
        proofs.loads(b'{"format": "other"}')


# --------------------------------------------------------------------------- proofs of small systems
@pytest.fixture(scope="module")
def first_order():
    """1/(s + 2): ||G||_inf = 1/2 (closed form); its bounded-real certificate."""
    poly = lmi.single_system(control.tf([1], [1, 2]))
    c = lmi.bounded_real(poly, solvers=CLARABEL)
    assert exact.check_certificate(c).holds
    return poly, c


def test_printed_gamma_is_proved_and_a_lower_one_is_not(first_order):
    poly, c = first_order
    g = bounds.up(c.bound, 8)
    ok = proofs.prove_items([proofs.Item(c, 0.0, 0.0, {"gamma": g.value})],
                            margin=exact.check_certificate(c).margin)
    assert ok.passed and 0 < ok.margin.value <= Fraction(exact.check_certificate(c).margin)
    # the closed form 1/2 is the infimum: below it nothing is provable with this P (or any)
    low = proofs.prove_items([proofs.Item(c, 0.0, 0.0, {"gamma": Fraction(49, 100)})])
    assert not low.passed and "not proved" in low.reason
    assert c.bound >= 0.5 and g.value >= Fraction(1, 2)


def test_artefact_round_trip_and_tampering(first_order):
    poly, c = first_order
    g = bounds.up(c.bound, 8)
    cl = proofs.prove_items([proofs.Item(c, 0.0, 0.0, {"gamma": g.value})], margin=1e-9)
    art = {"format": proofs.FORMAT, "margin": proofs.q_text(cl.margin.value), "proofs": {"main": cl.proof}}
    back = proofs.loads(proofs.dumps(art))
    assert proofs.check_artefact(back).passed
    # a tighter gamma than the system has
    forged = proofs.loads(proofs.dumps(art))
    forged["proofs"]["main"]["pieces"][0]["values"]["gamma"] = "1/4"
    res = proofs.check_artefact(forged)
    assert not res.passed and "pivot" in res.reason
    # P made indefinite
    forged = proofs.loads(proofs.dumps(art))
    forged["proofs"]["main"]["pieces"][0]["values"]["P"]["rows"] = ["-1"] * poly.n
    assert not proofs.check_artefact(forged).passed
    # a margin larger than proved
    forged = proofs.loads(proofs.dumps(art))
    forged["margin"] = "1000"
    assert not proofs.check_artefact(forged).passed
    # garbage where a matrix should be
    forged = proofs.loads(proofs.dumps(art))
    forged["proofs"]["main"]["pieces"][0]["data"]["A_lo"] = {"shape": [1, 1], "den": "1", "rows": ["x"]}
    res = proofs.check_artefact(forged)
    assert not res.passed and "malformed" in res.reason


def test_margin_ladder_proves_what_it_prints():
    # a certificate met with margin exactly at eps (P >= eps I active): the first candidate is
    # eps rounded down, and that is proved exactly
    cands = proofs.lower_candidates(9.995727578e-07, 3)
    assert [p.text for p in cands][:2] == ["9.99e-07", "9.98e-07"] and cands[-1].value == 0
    assert all(a.value > b.value for a, b in zip(cands, cands[1:], strict=False))
    assert proofs.lower_candidates(-1.0, 3) == [proofs.ZERO]


def test_stability_margin_t_is_proved_on_the_negated_lmis():
    poly = lmi.single_system(control.tf([1], [1, 2, 5]))
    c = lmi.quadratic_stability(poly, solvers=CLARABEL)
    t = min(c.bound, proofs.float_neg_margin(c))
    cl = proofs.prove_items([proofs.Item(c, 0.0, 0.0)], neg_margin=t, margin=1e-9)
    assert cl.passed and 0 < cl.neg_margin.value <= Fraction(t)
    # beyond the solver's t the negated LMI is not >= t I
    bad = exact.exact_check(c, neg_margin=Fraction(c.bound) * 2)
    assert not bad.passed


def test_cell_check_is_exact_and_tight():
    # T = diag(0.5, 0.9), P solving T'PT - P = -I: P = diag(1/(1-0.25), 1/(1-0.81))
    T = fmpq_mat([[fmpq(1, 2), 0], [0, fmpq(9, 10)]])
    P = fmpq_mat([[fmpq(4, 3), 0], [0, fmpq(100, 19)]])
    ok, _ = proofs.check_cell(P, T, fmpq(0), fmpq(1))
    assert ok
    # P - T'PT = I exactly: margin 1 - mu fails, a hair below passes
    assert proofs.check_cell(P, T, fmpq(0), fmpq(1), fmpq(999, 1000))[0]
    assert not proofs.check_cell(P, T, fmpq(0), fmpq(1), fmpq(1))[0]
    # a perturbation delta large enough to reach spectral radius 1 cannot be certified
    assert not proofs.check_cell(P, T, fmpq(1, 10), fmpq(1))[0]
    s = proofs.sqrt_upper(fmpq(2))
    assert s * s >= 2 and float(s) - math.sqrt(2) < 1e-11


def test_tail_small_gain_condition_is_exact_and_tight():
    # (1 - a)(1 - d) > b c with a = sqrt(a2): a2 = 1/4 (a = 1/2), d = 1/2: the margin is 1/4
    q = fmpq
    assert proofs.tail_condition(q(1, 4), q(1, 2), q(1, 2) - q(1, 10**9), q(1, 2))[0]
    assert not proofs.tail_condition(q(1, 4), q(1, 2), q(1, 2), q(1, 2))[0]  # b c = 1/4: not below
    assert not proofs.tail_condition(q(1, 4), q(0), q(0), q(1))[0]  # d = 1: the tail does not contract
    assert not proofs.tail_condition(q(1), q(0), q(0), q(0))[0]  # a = 1
    # a cell's tail claim: lam_max I > P exactly, a^2 = 1 - margin / lam_max
    P = fmpq_mat([[q(4, 3), 0], [0, q(100, 19)]])
    tail = {"lam_max": proofs.q_text(q(100, 19) + q(1, 10**6)), "b": "1/1000", "c": "1/1000", "d": "9/10"}
    assert proofs.check_tail(P, q(1, 2), tail)[0]
    assert not proofs.check_tail(P, q(1, 2), {**tail, "lam_max": "5"})[0]  # 5 < lambda_max(P) = 100/19
    assert not proofs.check_tail(P, q(1, 2), {**tail, "b": "1", "c": "1"})[0]


@settings(max_examples=300, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False, min_value=1e-300, max_value=1e300),
       st.integers(1, 15), st.booleans())
def test_printed_text_is_what_percent_g_prints(x, digits, upward):
    # the texts look like every other number of the tables (%.{digits}g of the same decimal)
    p = bounds.up(x, digits) if upward else bounds.down(x, digits)
    assert p.text == f"{float(p.value):.{digits}g}"
