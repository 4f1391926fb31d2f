"""Certificates that cover the modes the reduced model leaves out (issue 9).

The reduced model (:func:`design.plant.build_model`, pinned basis) keeps the
rigid mode and the first N flexible modes of the hub-beam system exactly. In
modal coordinates every mode i is driven by the same hub torque u (tau, the
linearised disturbance, any external torque):

    q_i'' + 2 zeta_i omega_i q_i' + omega_i^2 q_i = theta_i u,    theta = sum_i theta_i q_i,

with theta_i the hub rotation of the mass-normalised mode i. So the link's hub
angle is the kept model's plus ``theta_R = sum_{i>N} theta_i q_i``: the omitted
modes act on the loop only through the hub, in parallel with the kept ones.

The residual is output-strictly passive
---------------------------------------
From u to the residual hub rate y = theta_R', mode i stores E_i = (q_i'^2 +
omega_i^2 q_i^2)/2 with E_i' = u y_i - (2 zeta_i omega_i / theta_i^2) y_i^2: it is
output-strictly passive with index 2 zeta_i omega_i / theta_i^2. A parallel
connection of such systems is output-strictly passive with index
``delta = 1 / sum_{i>N} theta_i^2 / (2 zeta_i omega_i)`` (Cauchy-Schwarz).
:func:`residual_bound` evaluates that sum over *every* mode of the FE link, each
enclosed in ball arithmetic (:mod:`verify.certify.fe_modes`: Rump's eigen-enclosure of the
exact rational ``M^-1 K``, the participations from the enclosed eigenvectors), and
rounds it up: a proof with no convergence assumption and no sum rule. The sum rule
``sum_{i>N} theta_i^2 <= 1/I_h - 1/J`` of earlier versions is also a proof, but about
7800 times weaker for the recommended design (it ignores the kept modes' share):
it is reported beside it (``delta_estimate``).

What the link is: the FE model of the kept model's mesh with all its modes (the
kept N modes as the study's float model stores them, the rest through the port).
Not the continuum beam: the FE modes are not proven close to the continuum's, and
no claim about it is made.

The certificate
---------------
:func:`design.controllers.closed_loop_linear` with ``residual_port=True`` gives
the kept loop with the residual's port: input v = theta_R' (added to the hub rate
everywhere it is measured or acts), output y_r = -u. The residual closes it as
v = R(s)(-y_r). If the kept loop is dissipative with respect to the supply

    s(v, y_r) = v y_r + delta v^2      (V' < s, V = z'Pz, strict LMI),

then V + E_R is a Lyapunov function of the whole link (V' + E_R' <= (delta - delta_R)
v^2 - eps |z|^2 <= 0 for delta_R >= delta), for *any* residual with passivity index
at least delta -- the FE link with all its modes under the damping assumption.
Performance certificates (bounded-real, QSR, circle)
add ``lambda (v y_r + delta v^2)`` to their own supply with a multiplier lambda > 0
(:func:`certify`); all are posed over the alpha polytope (A, B, C, D affine in
alpha) and re-checked in exact rational arithmetic.

Without damping (zeta = 0) delta = 0 and nothing can be certified: the
question of Proposition 1 (:func:`growth_by_mode`).

These certificates are *continuous-time idealisations*: the controller is its
continuous linearisation (``ctrl.linear``), not the discrete controller the simulator
runs at f_s. The sampled loop with every mode is certified by
``sampled_truncation_robust_stability`` (:mod:`verify.certify.sampled_certificate`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from fractions import Fraction

import numpy as np
import pandas as pd

from design import interrupts
from design.controllers import RESIDUAL_OUTPUT, Controller, closed_loop_linear, closed_loop_state_matrix
from design.params import DiscretisationParams, PlantParams, Study
from design.plant import (
    FlexibleLink,
    build_model,
    modal_damping,
    pinned_modes,
    resolution_error,
)
from verify.certify import bounds, claims, lmi, proofs
from verify.certify.exact import CheckedCertificate, check_certificate

__all__ = [
    "ResidualBound",
    "residual_bound",
    "KINDS",
    "SPLITS",
    "Piece",
    "PieceProblem",
    "piece_problem",
    "circle_supply",
    "SECTOR_DIGITS",
    "port_polytope",
    "head_fields",
    "TruncationCertificate",
    "certify",
    "elements_for",
    "spectral_abscissa_scan",
    "truncation_table",
    "growth_by_mode",
    "TRUNCATION_COLUMNS",
]

#: Kinds of truncation-robust certificate (see :func:`certify`).
KINDS = ("robust_stability", "bounded_real", "qsr_passivity", "circle_sector")


@dataclass(frozen=True)
class ResidualBound:
    """What is proven of the omitted modes N+1, N+2, ... of the FE link.

    Attributes
    ----------
    n_modes : int
        N, the kept flexible modes.
    omega_next : float
        Lower bound on omega_{N+1} of the FE link [rad/s] (its enclosure's lower end).
    zeta_next : float
        Damping ratio of mode N+1 [-] (the damping assumption).
    participation_sum : float
        Upper bound on the tail's hub participation sum_{i>N} theta_i^2 [1/(kg m^2)]
        (enclosed, printed 6 digits up).
    delta : float
        Proven lower bound on the residual's output-strict passivity index
        ``1 / sum_{i>N} theta_i^2 / (2 zeta_i omega_i)`` [N m s/rad] (printed 6 digits down:
        the value the LMIs are posed with); 0 without damping.
    delta_estimate : float
        The sum-rule bound of earlier versions, ``2 zeta_{N+1} omega_{N+1} / (1/I_h - 1/J)``
        (a proof too, far weaker: for comparison) [N m s/rad].
    tail_estimate : float
        The sum rule's ``1/I_h - 1/J`` [1/(kg m^2)] (what the tail sum was bounded by before).
    damping : str
        The damping assumption, e.g. ``"zeta=0.005 modal"``.
    n_elements : int
        The FE mesh whose modes these are.
    """

    n_modes: int
    omega_next: float
    zeta_next: float
    participation_sum: float
    delta: float
    delta_estimate: float
    tail_estimate: float
    damping: str
    n_elements: int = 24
    delta_proven: float | None = None


#: The residual index is posed at most at this multiple of the kept loop's high-frequency
#: shortage: any index up to the proven one is a valid supply, and a far larger one than the
#: loop needs only makes the LMI ill-conditioned (the circle criterion on the Quanser link
#: went optimal_inaccurate at the proven 7366 N m s/rad, against a shortage of 1e-3).
POSED_DELTA_FACTOR = 100.0


def posed_residual(res: ResidualBound, model: FlexibleLink, ctrl: Controller) -> ResidualBound:
    """``res`` with the index the LMIs are posed at: ``min(proven, 100 x the shortage)``
    (:data:`POSED_DELTA_FACTOR`, :func:`high_frequency_shortage`), printed 6 digits down;
    ``delta_proven`` keeps the proven one."""
    if not res.delta > 0 or not math.isfinite(res.delta):
        return replace(res, delta_proven=res.delta)
    need, _ = high_frequency_shortage(model, ctrl)
    cap = POSED_DELTA_FACTOR * max(need, 0.0)
    if cap > 0 and cap < res.delta:
        return replace(res, delta=bounds.float_below(bounds.down(cap, 6).value), delta_proven=res.delta)
    return replace(res, delta_proven=res.delta)


def _damping_text(plant: PlantParams) -> str:
    if plant.zeta == 0.0:
        return "zeta=0 (undamped)"
    kind = "modal" if plant.damping_model == "modal" else "Kelvin-Voigt"
    return f"zeta={plant.zeta:g} {kind}"


def residual_bound(plant: PlantParams, n_modes: int, n_elements: int = 24) -> ResidualBound:
    """Bound the passivity index of the FE link's modes beyond the first ``n_modes``.

    Every mode of the ``n_elements``-element FE link is enclosed in ball arithmetic
    (:func:`verify.certify.fe_modes.fe_modes`); the residual's inverse index
    ``sum_{i>N} theta_i^2 / (2 zeta_i omega_i)`` (module docstring) is summed over the
    enclosures and rounded up, the index printed (and posed) 6 digits down.

    Parameters
    ----------
    plant : PlantParams
        The link and its damping assumption (``zeta``, ``damping_model``).
    n_modes : int
        N >= 0 (at most the FE link's flexible modes).
    n_elements : int
        The FE mesh (the kept model's).

    Returns
    -------
    ResidualBound

    Raises
    ------
    ValueError
        If N is out of range or the modes cannot be enclosed (the message says which).
    """
    from verify.certify.balls import lower_q, prec, upper_q
    from verify.certify.fe_modes import fe_modes

    N = int(n_modes)
    if N < 0:
        raise ValueError(f"n_modes must be >= 0, found {n_modes!r}")
    try:
        fm = fe_modes(plant, int(n_elements))
    except ArithmeticError as exc:
        raise ValueError(f"cannot bound the residual: the modes of the {n_elements}-element FE link "
                         f"are not enclosed ({exc})") from exc
    if N > fm.n - 1:
        raise ValueError(f"n_modes = {N} is more than the {fm.n - 1} flexible modes of the "
                         f"{n_elements}-element FE link")
    J = plant.J_rigid
    rule = 1.0 / plant.I_h - 1.0 / J
    if N == fm.n - 1:  # no residual at all
        return ResidualBound(N, math.inf, 0.0, 0.0, math.inf, math.inf, rule, _damping_text(plant),
                             int(n_elements))
    with prec():
        w_next = float(lower_q(fm.omega(N + 1)))
        tail = bounds.float_above(bounds.up(upper_q(fm.tail_sum(N)), 6).value)
        z_next = float(fm.zeta(N + 1).mid())
        if plant.zeta > 0:
            inv = upper_q(fm.tail_mobility(N))
            delta = bounds.float_below(bounds.down(1 / inv, 6).value) if inv > 0 else math.inf
        else:
            delta = 0.0
    est = 2.0 * z_next * w_next / rule if z_next > 0 else 0.0
    return ResidualBound(N, w_next, z_next, tail, delta, est, rule, _damping_text(plant),
                         int(n_elements))


# --------------------------------------------------------------------------- certificates
@dataclass(frozen=True)
class Piece:
    """The certificate of one alpha sub-interval.

    Attributes
    ----------
    lo, hi : float
    checked : CheckedCertificate
        The LMI candidate with its float and exact re-checks.
    value : float or None
        gamma, rho or nu* on this sub-interval (the solver's value).
    need : Certificate or None
        Robust stability: the certificate of the shortage nu* (None if not optimal).
    level : float or None
        Circle criterion: the invariant level of this sub-interval's storage (float).
    """

    lo: float
    hi: float
    checked: CheckedCertificate
    value: float | None = None
    need: lmi.Certificate | None = None
    level: float | None = None


@dataclass(frozen=True)
class TruncationCertificate:
    """One truncation-robust certificate and its checks.

    Attributes
    ----------
    kind : str
        One of :data:`KINDS`.
    checked : CheckedCertificate or None
        The LMI candidate with its float and exact re-checks (the sub-interval with the
        smallest margin; None if it could not be posed).
    holds : bool
        Every sub-interval's exact check passed, the residual bound was usable (delta > 0)
        and the printed bounds are proved (:func:`verify.certify.proofs.prove_items`).
    value : float or None
        gamma (bounded-real), rho (QSR) or nu* (robust stability: the passivity shortage
        the kept loop needs from the residual, to be compared with delta): the worst over
        the sub-intervals, as the solver found it (the text prints it rounded outward).
    text : str
        What is claimed, and why it fails when it does.
    residual : ResidualBound
    pieces : tuple of Piece
        One per alpha sub-interval (empty when nothing could be posed).
    fields : dict
        The printed fields the text is rendered from (:func:`verify.certify.claims.render`).
    proofs : dict
        ``"main"`` (and ``"nu_star"``): :class:`verify.certify.proofs.Claimed` of the printed claims.
    """

    kind: str
    checked: CheckedCertificate | None
    holds: bool
    value: float | None
    text: str
    residual: ResidualBound
    pieces: tuple[Piece, ...] = ()
    fields: dict = field(default_factory=dict, compare=False)
    proofs: dict = field(default_factory=dict, compare=False, repr=False)


def port_polytope(model: FlexibleLink, ctrl: Controller, inputs: list[str], outputs: list[str],
                  name: str, lo: float | None = None, hi: float | None = None) -> lmi.Polytope:
    """The kept loop with the residual's port over [lo, hi] (default the model's interval)."""
    d = model.disturbance
    lo = d.alpha_min if lo is None else lo
    hi = d.alpha_max if hi is None else hi
    return lmi.polytope_from_function(
        lambda a: closed_loop_linear(model, ctrl, a, residual_port=True), lo, hi,
        inputs=inputs, outputs=outputs, io_affine=True, name=name)


#: Sub-interval counts tried in turn when one storage for the whole alpha interval fails.
SPLITS = (1, 2, 4, 8)


def _residual_terms(n_out: int, n_in: int, i_yr: int, i_v: int, delta: float) -> np.ndarray:
    """Coefficient of the residual multiplier lambda: v y_r + delta v^2 over [y; u]."""
    n = n_out + n_in
    M = np.zeros((n, n))
    M[i_yr, n_out + i_v] = M[n_out + i_v, i_yr] = 0.5
    M[n_out + i_v, n_out + i_v] = delta
    return M


@dataclass(frozen=True)
class PieceProblem:
    """The supply certificate of one kind on one sub-interval (:func:`verify.certify.lmi.supply_certificate`).

    The certificates stage poses it, the gate re-derives it to compare with a proof:
    the channel (``inputs`` -> ``outputs`` of the port polytope), the supply weights,
    which scalars are fixed and which are decision variables, and the exact values of
    weights whose floats are roundings.
    """

    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    name: str
    Pi0: np.ndarray
    terms: dict
    fixed: dict
    variables: tuple[str, ...] = ()
    positive: tuple[str, ...] = ()
    objective: tuple[str, str] | None = None
    upper: dict = field(default_factory=dict)
    start: float | None = None
    exact: dict = field(default_factory=dict)

    def solve(self, poly: lmi.Polytope, *, eps: float, solvers) -> lmi.Certificate:
        """Pose and solve it on ``poly``."""
        return lmi.supply_certificate(poly, self.Pi0, self.terms, fixed=self.fixed,
                                      variables=self.variables, positive=self.positive,
                                      objective=self.objective, upper=self.upper, eps=eps,
                                      solvers=solvers, start=self.start, exact=self.exact or None)


def piece_problem(kind: str, ctrl_name: str, delta: float, *, qsr_nu: float,
                  sector: lmi.Sector | None, d, need: bool = False) -> PieceProblem:
    """The supply problem of ``kind`` (module docstring); ``need``: robust stability's nu* problem."""
    if kind == "robust_stability":
        Pi0 = np.array([[0.0, 0.5], [0.5, 0.0]])
        Pnu = np.array([[0.0, 0.0], [0.0, 1.0]])
        io = (("v",), (RESIDUAL_OUTPUT,), f"{ctrl_name} v->y_r")
        if need:  # the shortage the kept loop needs (for the report) ...
            return PieceProblem(*io, Pi0, {"nu": Pnu}, {}, ("nu",), objective=("min", "nu"),
                                upper={"nu": 1e6}, start=max(0.1, 2.0 * (d.c - d.b * d.alpha_min)))
        # ... and the proof at the residual's proven index
        return PieceProblem(*io, Pi0, {"nu": Pnu}, {"nu": delta})
    if kind == "bounded_real":
        Pi0 = np.diag([-1.0, 0.0, 0.0, 0.0])
        Pg = np.zeros((4, 4))
        Pg[2, 2] = 1.0
        return PieceProblem(("w", "v"), ("e", RESIDUAL_OUTPUT), f"{ctrl_name} w,v->e,y_r", Pi0,
                            {"g": Pg, "lam": _residual_terms(2, 2, 1, 1, delta)}, {}, ("g", "lam"),
                            ("lam",), ("min", "g"), {"g": 1e12, "lam": 1e8}, 1.0)
    if kind == "qsr_passivity":
        Pi0 = np.zeros((4, 4))
        Pi0[0, 2] = Pi0[2, 0] = 0.5  # theta_dot w
        Pi0[2, 2] = qsr_nu
        Prho = np.zeros((4, 4))
        Prho[0, 0] = -1.0
        return PieceProblem(("w", "v"), ("theta_dot", RESIDUAL_OUTPUT), f"{ctrl_name} w,v->theta_dot,y_r",
                            Pi0, {"rho": Prho, "lam": _residual_terms(2, 2, 1, 1, delta)}, {},
                            ("rho", "lam"), ("lam",), ("max", "rho"), {"rho": 1e6, "lam": 1e8}, 0.1)
    if kind == "circle_sector":
        k1, k2 = sector.k1, sector.k2
        Pi0 = np.zeros((4, 4))
        Pi0[0, 0] = k1 * k2
        Pi0[0, 2] = Pi0[2, 0] = -0.5 * (k1 + k2)
        Pi0[2, 2] = 1.0
        return PieceProblem(("w", "v"), ("theta_dot", RESIDUAL_OUTPUT), f"{ctrl_name} phi,v->theta_dot,y_r",
                            Pi0, {"lam": _residual_terms(2, 2, 1, 1, delta)}, {}, ("lam",), ("lam",),
                            None, {"lam": 1e8}, exact={"Pi0": circle_supply(**sector.posed_exact)})
    raise ValueError(f"unknown truncation certificate kind {kind!r}; known: {', '.join(KINDS)}")


def circle_supply(k1k2: Fraction, k1pk2: Fraction) -> np.ndarray:
    """The circle criterion's supply weight over [theta_dot, y_r; phi, v], exactly (Fractions).

    ``s = k1 k2 y^2 - (k1 + k2) y phi + phi^2 <= 0`` inside the sector (an object array
    of Fractions: the float weight of the LMI rounds k1 k2; the exact check uses this).
    """
    ex = np.zeros((4, 4), dtype=object)
    ex[:, :] = Fraction(0)
    ex[0, 0] = Fraction(k1k2)
    ex[0, 2] = ex[2, 0] = -Fraction(k1pk2) / 2
    ex[2, 2] = Fraction(1)
    return ex


#: Digits the circle criterion's sector is printed with, tried in turn: the proof substitutes
#: the printed (outward-rounded, so wider) sector, and needs more digits when the margin is thin.
SECTOR_DIGITS = (6, 10, 15)


def _g(x: float | None, d: int = 6) -> str:
    return "none" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{d}g}"


def head_fields(model: FlexibleLink, res: ResidualBound) -> dict[str, str]:
    """The fields of :func:`verify.certify.claims.truncation_head` (N, the posed and the proven delta
    printed down, damping)."""
    proven = res.delta if res.delta_proven is None else res.delta_proven
    return {"N": str(model.n_modes), "delta": bounds.down(res.delta).text,
            "delta_proven": bounds.down(proven).text, "damping": res.damping}


def certify(model: FlexibleLink, ctrl: Controller, kinds: tuple[str, ...] = KINDS, *,
            residual: ResidualBound | None = None, eps: float = 1e-6, qsr_nu: float = 1e-3,
            sector: tuple[float, float] | lmi.Sector | None = None, theta_dot_region: float = 1.0,
            solvers=lmi.SOLVERS) -> list[TruncationCertificate]:
    """Truncation-robust certificates of the kept loop plus every omitted mode.

    Parameters
    ----------
    model : FlexibleLink
        The kept model (pinned basis; its plant carries the damping assumption).
    ctrl : Controller
    kinds : tuple of str
        Subset of :data:`KINDS`.
    residual : ResidualBound, optional
        Default :func:`residual_bound` of ``model.plant`` and ``model.n_modes``.
    eps : float
        LMI strictness margin.
    qsr_nu : float
        Input shortage nu of the QSR supply theta_dot w - rho theta_dot^2 + nu w^2.
    sector : (k1, k2) or Sector, optional
        Sector of the exponential term on |theta_dot| <= theta_dot_region (circle
        criterion); default :func:`verify.certify.lmi.exp_term_sector` (rigorous). The LMI is
        posed on it; the text prints it rounded outward, and the exact check proves the
        printed (wider) sector (:data:`SECTOR_DIGITS`).
    theta_dot_region : float
        Half-width of the region of the sector [rad/s].

    Returns
    -------
    list of TruncationCertificate
        In the order of ``kinds``. A certificate that cannot be posed (no damping,
        a basis other than pinned, an unbuildable polytope) is a row with
        ``holds = False`` and the reason, never an exception.
    """
    res = residual if residual is not None else residual_bound(model.plant, model.n_modes,
                                                               model.n_elements)
    res = posed_residual(res, model, ctrl)
    d = model.disturbance
    if sector is None:
        sector = lmi.exp_term_sector(d.b, theta_dot_region, d.alpha_min, d.alpha_max)
    if isinstance(sector, lmi.Sector):
        sector = (sector.k1, sector.k2)
    sector = lmi.printed_sector(*sector)
    out: list[TruncationCertificate] = []
    why_not = ""
    if model.basis != "pinned":
        why_not = ("the reduced model uses the clamped basis; the residual of a clamped-mode "
                   "Ritz model is not the omitted modes (use discretisation.basis = 'pinned')")
    elif not res.delta > 0:
        why_not = (f"no structural damping ({res.damping}): the omitted modes are lossless, their "
                   "passivity index is 0, and every rolled-off controller leaves the anti-damped "
                   "hub with a shortage (see the truncation section)")
    for kind in kinds:
        if kind not in KINDS:
            raise ValueError(f"unknown truncation certificate kind {kind!r}; known: {', '.join(KINDS)}")
        head = claims.truncation_head(kind, head_fields(model, res))
        if why_not:
            out.append(TruncationCertificate(kind, None, False, None, f"{head}{claims.NOT_HOLD}"
                                             f"{why_not}", res))
            continue
        try:
            out.append(_certify_one(model, ctrl, kind, res, head, eps=eps, qsr_nu=qsr_nu,
                                    sector=sector, r=theta_dot_region, solvers=solvers))
        except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError) as exc:
            interrupts.raise_if_signalled()  # a signal a library turned into an error
            out.append(TruncationCertificate(kind, None, False, None,
                                             f"{head}{claims.NOT_HOLD}{type(exc).__name__}: {exc}",
                                             res))
    return out


def high_frequency_shortage(model: FlexibleLink, ctrl: Controller) -> tuple[float, float]:
    """The kept loop's shortage at infinite frequency, ``max_alpha -D_{y_r v}(alpha)``, and its alpha.

    The supply LMI's (2,2) block is ``-(D + delta)`` with D the port's feedthrough
    ``-(c - b alpha + controller's direct rate gain)``: no storage exists unless
    delta exceeds this, whatever the solver says.
    """
    d = model.disturbance
    vals = []
    for a in (d.alpha_min, d.alpha_max):
        cl = closed_loop_linear(model, ctrl, a, residual_port=True)
        D = cl.D[cl.output_labels.index(RESIDUAL_OUTPUT), cl.input_labels.index("v")]
        vals.append((-float(D), a))
    return max(vals)


def _certify_one(model, ctrl, kind, res, head, *, eps, qsr_nu, sector, r, solvers
                 ) -> TruncationCertificate:
    """One kind over the whole interval; failing that, on 2, 4, 8 sub-intervals.

    One storage for the whole interval proves the claim also for a time-varying alpha;
    one per sub-interval (each a polytope of its own) proves it for every constant alpha,
    which is what the paper's uncertain parameter is. The text says which.
    """
    from verify.certify.refusal import unstable_alpha

    d = model.disturbance
    delta = res.delta
    bad = unstable_alpha(lambda a: closed_loop_state_matrix(model, ctrl, a), d.alpha_min, d.alpha_max)
    if bad:  # the kept loop is the port's loop with v = 0: a storage would make it stable
        return TruncationCertificate(kind, None, False, None, f"{head}{claims.NOT_HOLD}{bad}", res)
    need, a_need = high_frequency_shortage(model, ctrl)
    if not delta > need:
        return TruncationCertificate(
            kind, None, False, need,
            f"{head}{claims.NOT_HOLD}the residual's proven index delta = {bounds.down(delta)} N m s/rad "
            f"is not above the kept loop's high-frequency shortage {_g(need)} N m s/rad (c - b alpha "
            f"plus the controller's direct rate gain, at alpha = {a_need:g}): no storage can exist; "
            f"more damping (plant.zeta) or a tighter residual bound is needed", res)
    last = None
    for k in SPLITS:
        edges = np.linspace(d.alpha_min, d.alpha_max, k + 1)
        pieces, bad = [], None
        for i in range(k):
            p = _certify_piece(model, ctrl, kind, res, float(edges[i]), float(edges[i + 1]),
                               eps=eps, qsr_nu=qsr_nu, sector=sector, r=r, solvers=solvers)
            pieces.append(p)
            if not p.checked.holds and bad is None:
                bad = p
        if bad is None:
            return _combine(model, kind, res, head, pieces, qsr_nu=qsr_nu, sector=sector, r=r)
        where = f" (on [{bad.lo:g}, {bad.hi:g}], one of {k} sub-intervals)" if k > 1 else ""
        why = bad.checked.reason or "not certified"
        # smaller sub-intervals cannot help where the condition fails at a single alpha
        alone = _fails_alone(model, ctrl, kind, res, bad, eps=eps, qsr_nu=qsr_nu, sector=sector, r=r,
                             solvers=solvers)
        if alone:
            return TruncationCertificate(kind, bad.checked, False, bad.value,
                                         f"{head}{claims.NOT_HOLD}{why}{where}; {alone}"
                                         + ("" if "no certificate can hold" in alone
                                            else ": no sub-interval can hold"), res, tuple(pieces))
        last = TruncationCertificate(kind, bad.checked, False, bad.value,
                                     f"{head}{claims.NOT_HOLD}{why}{where}; it holds at alpha = "
                                     f"{bad.lo:g} and {bad.hi:g} alone: no storage common to the "
                                     "sub-interval", res, tuple(pieces))
    return last


def _fails_alone(model, ctrl, kind, res, piece: Piece, **kw) -> str:
    """``"it fails at alpha = a alone (why)"`` for the first end of ``piece`` where it does, else ``""``."""
    from verify.certify.refusal import unstable_alpha

    bad = unstable_alpha(lambda a: closed_loop_state_matrix(model, ctrl, a), piece.lo, piece.hi)
    if bad:
        return bad
    for a in (piece.lo, piece.hi):
        p = _certify_piece(model, ctrl, kind, res, a, a, **kw)
        if not p.checked.holds:
            return f"it fails at alpha = {a:.6g} alone ({p.checked.reason or 'not certified'})"
    return ""


def _combine(model, kind, res, head, pieces: list[Piece], *, qsr_nu, sector, r
             ) -> TruncationCertificate:
    """Every sub-interval holds: the printed bounds (outward), their proofs and the text."""
    d = model.disturbance
    k = len(pieces)
    vals = [p.value for p in pieces if p.value is not None]
    worst = min(pieces, key=lambda p: p.checked.margin)
    f = dict(head_fields(model, res))
    f["pieces"] = str(k)
    f["alpha_min"], f["alpha_max"] = f"{d.alpha_min:g}", f"{d.alpha_max:g}"
    items = [proofs.Item(p.checked.cert, p.lo, p.hi) for p in pieces]
    extra: dict[str, proofs.Claimed] = {}
    level = None
    value = None
    if kind == "robust_stability":
        value = max(vals) if vals else None
        f["lo"], f["hi"] = f"{pieces[0].lo:g}", f"{pieces[-1].hi:g}"
        nu_star = bounds.up(value) if len(vals) == k else bounds.up(None)
        if nu_star.value is not None:
            extra["nu_star"] = proofs.prove_items(
                [proofs.Item(p.need, p.lo, p.hi, {"nu": nu_star.value}) for p in pieces])
            if not extra["nu_star"].passed:  # a diagnostic: printed only when proved
                nu_star = bounds.up(None)
                del extra["nu_star"]
        f["nu_star"] = f["worst"] = nu_star.text
    elif kind == "bounded_real":
        value = max(math.sqrt(v) for v in vals) if vals else None
        gamma = bounds.up(value, 8)
        f["gamma"] = f["worst"] = gamma.text
        items = [proofs.Item(p.checked.cert, p.lo, p.hi, {"g": gamma.value ** 2}) for p in pieces]
    elif kind == "qsr_passivity":
        value = min(vals) if vals else None
        rho = bounds.down(value)
        f["rho"] = f["worst"] = rho.text
        f["nu"] = f"{qsr_nu:.6g}"
        f["gain"] = bounds.qsr_l2_gain(rho.value, Fraction(qsr_nu)).text
        items = [proofs.Item(p.checked.cert, p.lo, p.hi, {"rho": rho.value}) for p in pieces]
    elif kind == "circle_sector":
        f["r"] = f"{r:.6g}"
        lv = [p.level for p in pieces]
        if all(v is not None and v > 0 for v in lv):
            lp = bounds.down(min(lv))
            f["level"] = lp.text
            level = {"value": lp, "r": r, "residual_sum": res.participation_sum}
    margin = min(p.checked.margin for p in pieces)
    if kind == "circle_sector":
        for digits in SECTOR_DIGITS:  # the printed sector, as wide as its digits make it
            sec = lmi.printed_sector(sector.k1, sector.k2, digits)
            f["k1"], f["k2"] = sec.k1_printed.text, sec.k2_printed.text
            sub = {"Pi0": circle_supply(**sec.printed_exact)}
            main = proofs.prove_items([proofs.Item(p.checked.cert, p.lo, p.hi, sub) for p in pieces],
                                      margin=margin, level=level)
            if main.passed:
                break
    else:
        main = proofs.prove_items(items, margin=margin, level=level)
    if not main.passed:
        return TruncationCertificate(kind, worst.checked, False, value,
                                     f"{head}{claims.NOT_HOLD}{main.reason}", res, tuple(pieces))
    text = claims.render(f"truncation_{kind}", f)
    return TruncationCertificate(kind, worst.checked, True, value, text, res, tuple(pieces), f,
                                 {"main": main, **extra})


def _certify_piece(model, ctrl, kind, res, lo, hi, *, eps, qsr_nu, sector, r, solvers) -> Piece:
    d = model.disturbance
    prob = piece_problem(kind, ctrl.name, res.delta, qsr_nu=qsr_nu, sector=sector, d=d)
    poly = port_polytope(model, ctrl, list(prob.inputs), list(prob.outputs), prob.name, lo, hi)
    cert = prob.solve(poly, eps=eps, solvers=solvers)
    if kind == "robust_stability":
        need = piece_problem(kind, ctrl.name, res.delta, qsr_nu=qsr_nu, sector=sector, d=d,
                             need=True).solve(poly, eps=eps, solvers=solvers)
        chk = check_certificate(cert)
        return Piece(lo, hi, chk, need.bound if need.solver_ok else None,
                     need if need.solver_ok else None)
    if kind == "bounded_real":
        return Piece(lo, hi, check_certificate(cert), cert.bound)
    if kind == "qsr_passivity":
        rho = cert.bound
        fail = "" if (rho is not None and rho > 0) else f"rho > 0 not certified (best {_g(rho)})"
        return Piece(lo, hi, check_certificate(cert, require=fail), rho)
    chk = check_certificate(cert)
    lvl = None
    if chk.holds:
        # from the rationals the proof checks (verify.certify.proofs.check_levels): a float solve with
        # an ill-conditioned P can overstate c P^-1 c' by more than the printed digits' slack
        from verify.certify.exact import exact_values, rational_matrix

        vals = exact_values(cert)
        Pq = vals["P"].m
        CT = rational_matrix(poly.C) * rational_matrix(poly.T)
        c_first = type(CT)(1, CT.ncols(), [CT[0, j] for j in range(CT.ncols())])
        kept = float((c_first * Pq.solve(c_first.transpose()))[0, 0])
        lam = float(vals["lam"])
        # |theta_dot_R|^2 <= 2 sum_{i>N} theta_i^2 E_R <= 2 S (l / lam), S the proven tail sum
        lvl = r**2 / (math.sqrt(kept) + math.sqrt(2.0 * res.participation_sum / lam)) ** 2
    return Piece(lo, hi, chk, None, None, lvl)


# --------------------------------------------------------------------------- truncation study
def elements_for(plant: PlantParams, n_modes: int, *, tol: float = 1e-6, start: int = 24,
                 basis: str = "pinned") -> int:
    """Fewest elements (doubling from ``start``, then refined) resolving mode ``n_modes`` to ``tol``.

    Uses :func:`design.plant.resolution_error` (Richardson estimate, relative frequency error).
    """
    n = max(int(start), 3 * n_modes, 1)
    while resolution_error(plant, n, n_modes, basis) > tol:
        n = int(math.ceil(n * 1.25))
        if n > 2000:
            raise ValueError(f"mode {n_modes} not resolved to {tol:g} with up to 2000 elements")
    return n


def spectral_abscissa_scan(A_of, lo: float, hi: float, n_grid: int = 201
                           ) -> tuple[float, float, np.ndarray, np.ndarray]:
    """Largest real part of the eigenvalues of ``A_of(alpha)`` over ``[lo, hi]``.

    Grid of ``n_grid`` points, then the maximum refined by a bounded scalar
    search in the grid cell around the best point.

    Returns
    -------
    worst : float
        The largest real part found [1/s].
    alpha_worst : float
    grid : ndarray
    values : ndarray
        Spectral abscissa at each grid point [1/s].
    """
    from scipy.optimize import minimize_scalar

    grid = np.linspace(lo, hi, n_grid)

    def sa(a: float) -> float:
        return float(np.max(np.linalg.eigvals(A_of(float(a))).real))

    vals = np.array([sa(a) for a in grid])
    k = int(np.argmax(vals))
    a0, a1 = grid[max(k - 1, 0)], grid[min(k + 1, n_grid - 1)]
    best, a_best = float(vals[k]), float(grid[k])
    if a1 > a0:
        r = minimize_scalar(lambda a: -sa(a), bounds=(a0, a1), method="bounded",
                            options={"xatol": 1e-10 * max(1.0, hi - lo)})
        if -r.fun > best:
            best, a_best = float(-r.fun), float(r.x)
    return best, a_best, grid, vals


def _runs(grid: np.ndarray, bad: np.ndarray) -> str:
    out, i = [], 0
    while i < len(grid):
        if not bad[i]:
            i += 1
            continue
        j = i
        while j + 1 < len(grid) and bad[j + 1]:
            j += 1
        out.append(f"[{grid[i]:.4g}, {grid[j]:.4g}]" if j > i else f"[{grid[i]:.4g}]")
        i = j + 1
    return "; ".join(out) or "none"


#: Columns of tables/truncation.csv.
TRUNCATION_COLUMNS = ["controller", "reading", "damping", "n_modes", "n_elements", "omega_N_rad_s",
                      "omega_N_rel_error", "max_re_1_s", "alpha_at_max", "unstable_alpha",
                      "sampled_max_growth_1_s", "sampled_unstable_alpha", "certified_zeta_min",
                      "zeta_margin"]
#: Kept modes of the "true" damping margin (:func:`damping_margins`), on a converged mesh.
TRUE_MARGIN_MODES = 16


def _redamped(model: FlexibleLink, plant: PlantParams) -> FlexibleLink:
    """``model`` with the damping of ``plant`` (the modes do not depend on it: no new FE solve)."""
    zeta = modal_damping(plant, model.omega_modes)
    n = model.n_modes
    D = np.zeros((n + 1, n + 1))
    D[1:, 1:] = np.diag(2.0 * zeta * model.omega_modes)
    return replace(model, plant=plant, D=D, zeta_modes=zeta)


def _log_bisect(ok, lo: float, hi: float, steps: int) -> float:
    """The upper end of the bracket [a, b] with ok(b), not ok(a), after ``steps`` geometric halvings."""
    for _ in range(steps):
        m = math.sqrt(lo * hi)
        if ok(m):
            hi = m
        else:
            lo = m
    return hi


def damping_margins(study: Study, ctrl: Controller, plant: PlantParams, n_modes: int, *,
                    steps: int = 12, zeta_lo: float = 1e-8) -> tuple[float, float]:
    """(certified, true) damping margins of a controller: the smallest modal damping ratio zeta.

    * certified: the smallest zeta at which ``truncation_robust_stability`` holds with
      ``n_modes`` kept modes (the study's mesh; the residual of every other FE mode);
    * true: the smallest zeta at which the continuous loop with :data:`TRUE_MARGIN_MODES`
      modes on a converged mesh (:func:`elements_for`) is stable at every alpha of a
      201-point grid refined at its worst (:func:`spectral_abscissa_scan`).

    Both by bisection in log zeta from ``zeta_lo`` up to ``plant.zeta`` (``steps`` halvings:
    a relative resolution of ``(plant.zeta / zeta_lo)^(2^-steps)``), each the upper end of
    its bracket. NaN where it does not hold (is not stable) at ``plant.zeta`` itself, or
    holds down to ``zeta_lo`` (then ``zeta_lo`` is returned).
    """
    d, cfg = study.disturbance, study.certificates
    hi = float(plant.zeta)
    if not hi > zeta_lo:
        return math.nan, math.nan
    base = build_model(plant, d, replace(study.discretisation, n_modes=n_modes, basis="pinned"))

    def certified(z: float) -> bool:
        p = replace(plant, zeta=z)
        (tc,) = certify(_redamped(base, p), ctrl, ("robust_stability",), eps=cfg.eps, qsr_nu=cfg.qsr_nu,
                        residual=residual_bound(p, n_modes, base.n_elements))
        return tc.holds

    N = max(TRUE_MARGIN_MODES, n_modes)
    ne = elements_for(plant, N, start=study.discretisation.n_elements)
    big = build_model(plant, d, DiscretisationParams(n_elements=ne, n_modes=N))

    def stable(z: float) -> bool:
        m = _redamped(big, replace(plant, zeta=z))
        worst, *_ = spectral_abscissa_scan(lambda a: closed_loop_state_matrix(m, ctrl, a), d.alpha_min,
                                           d.alpha_max, 201)
        return worst < 0

    out = []
    for ok in (certified, stable):
        if not ok(hi):
            out.append(math.nan)
        elif ok(zeta_lo):
            out.append(zeta_lo)
        else:
            out.append(_log_bisect(ok, zeta_lo, hi, steps))
    return out[0], out[1]


def truncation_table(study: Study, controllers: dict[str, Controller], plants: dict[str, PlantParams],
                     modes: tuple[int, ...] = tuple(range(4, 13)), *, n_grid: int = 201,
                     sampled: bool = True, progress: bool = False,
                     margins: set[tuple[str, int]] | None = None) -> pd.DataFrame:
    """Worst spectral abscissa over alpha as the number of kept modes grows.

    Parameters
    ----------
    study : Study
    controllers : dict label -> Controller
        Labels ``"<reading>/<kind>"``.
    plants : dict reading -> PlantParams
        The plant (with its damping assumption) of each reading.
    modes : tuple of int
        Kept mode counts N.
    n_grid : int
        alpha grid (endpoints included), refined at the maximum.
    sampled : bool
        Also the sampled-data loop's largest growth rate (``simulation.sample_rate_hz``,
        :func:`verify.certify.sampled.sampled_growth`) on the same grid.
    margins : set of (label, N), optional
        Rows whose certified and true damping margins are computed (:func:`damping_margins`;
        a damped plant only); NaN elsewhere.

    Returns
    -------
    DataFrame
        :data:`TRUNCATION_COLUMNS`. The mesh of each N is refined (:func:`elements_for`)
        so the highest kept mode is converged to 1e-6 relative; ``omega_N_rel_error`` is
        that estimate.
    """
    from verify.certify.sampled import sampled_growth

    d = study.disturbance
    rows = []
    meshes: dict[tuple, tuple[int, float]] = {}
    items = [(lab, c, N) for lab, c in controllers.items() for N in modes]
    it = items
    if progress:
        from tqdm import tqdm
        it = tqdm(items, desc="truncation study", unit="model")
    models: dict[tuple, FlexibleLink] = {}
    for label, ctrl, N in it:
        reading = label.split("/")[0]
        plant = plants[reading]
        key = (plant, N)
        if key not in models:
            ne = elements_for(plant, N, start=study.discretisation.n_elements)
            models[key] = build_model(plant, d, DiscretisationParams(n_elements=ne, n_modes=N))
            meshes[key] = (ne, resolution_error(plant, ne, N))
        model = models[key]
        ne, err = meshes[key]
        worst, a_w, grid, vals = spectral_abscissa_scan(
            lambda a, m=model, c=ctrl: closed_loop_state_matrix(m, c, a), d.alpha_min, d.alpha_max, n_grid)
        row = {"controller": label.split("/", 1)[1], "reading": reading,
               "damping": _damping_text(plant), "n_modes": N, "n_elements": ne,
               "omega_N_rad_s": float(model.omega_modes[-1]), "omega_N_rel_error": err,
               "max_re_1_s": worst, "alpha_at_max": a_w,
               "unstable_alpha": _runs(grid, ~(vals < 0))}
        if sampled:
            g = sampled_growth(model, ctrl, grid, study.simulation)
            row["sampled_max_growth_1_s"] = float(np.max(g))
            row["sampled_unstable_alpha"] = _runs(grid, ~(g < 0))
        else:
            row["sampled_max_growth_1_s"] = math.nan
            row["sampled_unstable_alpha"] = "not computed"
        row["certified_zeta_min"] = row["zeta_margin"] = math.nan
        if margins is not None and (label, N) in margins and plant.zeta > 0:
            row["certified_zeta_min"], row["zeta_margin"] = damping_margins(study, ctrl, plant, N)
        rows.append(row)
    return pd.DataFrame(rows, columns=TRUNCATION_COLUMNS)


# --------------------------------------------------------------------------- proposition 1
def growth_by_mode(study: Study, ctrl: Controller, plant: PlantParams, alpha: float, n_modes: int = 20
                   ) -> pd.DataFrame:
    """Growth rate of each flexible mode of the closed loop, computed and predicted.

    The loop of ``ctrl`` on ``plant`` with ``n_modes`` kept modes (mesh refined)
    at ``alpha``; for each flexible mode i the closed-loop eigenvalue nearest
    j omega_i and the first-order prediction of Proposition 1,

        sigma_i = theta_i^2 / 2 [ (c - b alpha) - Re Z(j omega_i) ] - zeta_i omega_i,

    where Z(s) = K(s)/s is the controller's rate impedance (K from theta_m to -tau,
    derivative filter included) and theta_i the mode's hub participation.

    Returns
    -------
    DataFrame
        ``mode, omega_rad_s, theta_i2, re_Z, growth_computed_1_s, growth_predicted_1_s``.
    """
    d = study.disturbance
    ne = elements_for(plant, n_modes, tol=1e-5, start=study.discretisation.n_elements)
    model = build_model(plant, d, DiscretisationParams(n_elements=ne, n_modes=n_modes))
    A = closed_loop_linear(model, ctrl, alpha).A
    ev = np.linalg.eigvals(A)
    w, V = pinned_modes(plant, ne, n_modes)
    th2 = V[0, 1:] ** 2
    zeta = modal_damping(plant, w[1:])
    kz = _rate_impedance(ctrl)
    rows = []
    for i, (wi, t2, zi) in enumerate(zip(w[1:], th2, zeta, strict=True)):
        j = int(np.argmin(np.abs(ev - 1j * wi)))
        reZ = float(np.real(kz(1j * wi)))
        pred = 0.5 * t2 * ((d.c - d.b * alpha) - reZ) - zi * wi
        rows.append({"mode": i + 1, "omega_rad_s": float(wi), "theta_i2": float(t2), "re_Z": reZ,
                     "growth_computed_1_s": float(ev[j].real), "growth_predicted_1_s": float(pred)})
    return pd.DataFrame(rows)


def _rate_impedance(ctrl: Controller):
    """s -> Z(s) = K(s)/s, K the controller's transfer function from theta_m to -tau."""
    lin = ctrl.linear
    tau_f = ctrl.derivative_tau

    def K(s: complex) -> complex:
        # y = [theta_m, theta_dot_m], theta_dot_m = s/(tau_f s + 1) theta_m
        filt = s / (tau_f * s + 1.0) if tau_f > 0 else s
        y = np.array([1.0, filt])
        if lin.n_states:
            Gk = lin.Dk + lin.Ck @ np.linalg.solve(s * np.eye(lin.n_states) - lin.Ak, lin.Bk)
        else:
            Gk = lin.Dk
        return complex(-(Gk @ y)[0])

    return lambda s: K(s) / s


def corrected_damping_sweep(plant: PlantParams, zetas) -> list[tuple[float, float]]:
    """(zeta, proven delta) for a few damping ratios (the report's sensitivity line)."""
    return [(float(z), residual_bound(replace(plant, zeta=float(z)), 0).delta) for z in zetas]
