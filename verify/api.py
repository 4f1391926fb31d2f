"""The study as a library: build an arm, certify a controller on it, simulate it (issue 13).

Four steps, each one call:

* :func:`build_plant` -- the reduced flexible-link model from a config (a TOML path, a dict,
  a :class:`~design.params.Study`) or from parameters; ``.linearise(alpha)`` gives the
  python-control ``StateSpace`` of eq. 18;
* :func:`certify` -- any python-control LTI controller (continuous or discrete,
  ``StateSpace`` or ``TransferFunction``, from theta_m [and theta_dot_m] to the torque; see
  :class:`design.lti.LTIController` for the sign convention), or one of the study's own,
  on the study's arm or on your own alpha-family (:class:`design.lti.LinearArm`), over an
  alpha interval, for the certificate kinds of :data:`KINDS` -> :class:`Certificates`;
* :func:`simulate` -- the nonlinear closed loop (:func:`design.simulate.simulate`) with a
  named, callable or sampled reference and any controller with the
  :class:`design.simulate.Policy` call signature; the result has ``to_pandas()`` and
  ``plot()``;
* :func:`robustness_margin` -- in the style of MATLAB's ``robstab``: the largest scaling of
  the alpha interval (and of each uncertain plant parameter) over which a certificate holds.

``design`` never imports ``verify``; this module imports both. Each certificate here is
posed exactly as the certificates stage poses it (:mod:`verify.lmi`, :mod:`verify.exact`,
:mod:`verify.truncation`, :mod:`verify.sampled_certificate`): a certificate holds only when
its exact rational re-check passes. The sampled kinds take the controller's one-sample map
exactly (:mod:`verify.linearise`: a discrete LTI controller's own matrices, an integrator
at z = 1 exactly); a refusal names the failing condition and the alpha where it fails
(:mod:`verify.refusal`).

Examples
--------
>>> import control
>>> from verify import api
>>> arm = api.build_plant({"discretisation": {"n_modes": 0}})  # the rigid link of the paper
>>> pd_ctrl = control.ss([], [], [], [[-1.0, -0.5]])  # tau = -(1.0 theta_m + 0.5 theta_dot_m)
>>> certs = api.certify(pd_ctrl, arm, kinds=("robust_stability",))
>>> certs.holds, certs["robust_stability"].reason
(True, '')
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import control
import numpy as np
import pandas as pd

from design import registry
from design.controllers import closed_loop_linear
from design.lti import LinearArm, LTIController
from design.params import ConfigError, Study, load_config, study_from_dict
from design.plant import FlexibleLink, build_model
from design.simulate import Policy, SimResult
from design.simulate import simulate as _simulate
from verify import lmi, refusal
from verify.exact import check_certificate
from verify.lmi.solver import bisect
from verify.norms import sup_hinf_norm
from verify.sampled_certificate import certify_sampled_loop, certify_sampled_truncation
from verify.truncation import certify as certify_truncation

__all__ = ["KINDS", "DEFAULT_KINDS", "NORM_GRID", "LoopCertificate", "Certificates", "Margin",
           "Margins", "load_study", "build_plant", "as_controller", "certify", "simulate",
           "robustness_margin"]

#: Continuous-time certificates of the linearised loop on the kept modes (:mod:`verify.lmi`).
LMI_KINDS = ("robust_stability", "bounded_real", "qsr_passivity", "circle_sector")
#: Every kind :func:`certify` poses (the ``kind`` column of ``tables/certificates.csv``).
KINDS = (LMI_KINDS + ("sampled_robust_stability", "sampled_truncation_robust_stability")
         + tuple(f"truncation_{k}" for k in LMI_KINDS))
#: What :func:`certify` poses unless told otherwise.
DEFAULT_KINDS = LMI_KINDS + ("sampled_robust_stability",)
#: alpha values of the sup-norm that starts the bounded-real bisection (as the stage).
NORM_GRID = 21
#: Columns of :meth:`Certificates.to_pandas`.
COLUMNS = ["kind", "holds", "margin", "bound", "bound_name", "alpha_lo", "alpha_hi", "controller",
           "model", "claim", "reason"]

_POSING_ERRORS = (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError)


# --------------------------------------------------------------------------- the arm
def load_study(config: str | Path | Mapping | Study | None = None) -> Study:
    """A :class:`~design.params.Study` from a TOML path, a dict of sections, a Study, or None
    (the paper's defaults). Unknown keys and out-of-range values raise
    :class:`~design.params.ConfigError` naming the key."""
    if config is None:
        return Study()
    if isinstance(config, Study):
        return config
    if isinstance(config, (str, Path)):
        return load_config(config)
    if isinstance(config, Mapping):
        return study_from_dict(dict(config))
    raise TypeError(f"config must be a path, a dict, a Study or None, got {type(config).__name__}")


def build_plant(config: str | Path | Mapping | Study | None = None, *, n_modes: int | None = None,
                plant=None, disturbance=None, discretisation=None) -> FlexibleLink:
    """The reduced flexible-link model (:func:`design.plant.build_model`).

    Parameters
    ----------
    config : path, dict, Study or None
        Where the parameters come from (:func:`load_study`).
    n_modes : int, optional
        Flexible modes kept (0: the rigid link); default the config's.
    plant, disturbance, discretisation : PlantParams, DisturbanceParams, DiscretisationParams
        Replace the config's sections.

    Returns
    -------
    FlexibleLink
        ``.linearise(alpha)`` is the python-control ``StateSpace`` of eq. 18 (input tau,
        outputs theta, theta_dot, tip deflection, root moment).

    Examples
    --------
    >>> arm = build_plant(n_modes=2)
    >>> sys = arm.linearise(0.0)
    >>> sys.ninputs, sys.noutputs, sys.nstates
    (1, 4, 6)
    """
    study = load_study(config)
    disc = discretisation or study.discretisation
    if n_modes is not None:
        disc = dataclasses.replace(disc, n_modes=n_modes)
    return build_model(plant or study.plant, disturbance or study.disturbance, disc)


def as_controller(controller: Any, study: Study | None = None, *, name: str | None = None,
                  designs: Mapping | None = None) -> Any:
    """What the study's tools take: a policy with a ``linear`` controller.

    A python-control LTI system becomes an :class:`~design.lti.LTIController` (discretised
    with ``study.simulation``'s sample period, ZOH); a label of :data:`design.registry.REGISTRY`
    (``"corrected/hybrid"``) is built for ``study`` (``designs``: the optimised designs'
    values, ``tables/design.json``, for ``optimised/*``); a controller of the study's own
    (or any object with ``linear`` and the :class:`~design.simulate.Policy` signature) is
    returned as it is.
    """
    study = study or Study()
    if isinstance(controller, (control.StateSpace, control.TransferFunction)):
        return LTIController(controller, study.simulation, name=name or "lti")
    if isinstance(controller, str):
        return registry.build(study, controller, designs)
    if callable(controller) and hasattr(controller, "initial_state") and hasattr(controller, "linear"):
        return controller
    raise TypeError("controller must be a control.StateSpace / TransferFunction, a registry label "
                    f"or a controller of the study, got {type(controller).__name__}")


def _with_interval(model: Any, lo: float, hi: float) -> Any:
    """The same arm with the alpha interval [lo, hi] (its disturbance's alpha range); for a
    single alpha (lo = hi) the arm's own range, widened to contain it."""
    d = model.disturbance
    if lo == hi:
        lo, hi = min(lo, d.alpha_min), max(hi, d.alpha_max)
    if (d.alpha_min, d.alpha_max) == (lo, hi):
        return model
    if isinstance(model, LinearArm):
        return LinearArm(model._family, lo, hi, disturbance=d, name=model.name)
    return dataclasses.replace(model, disturbance=dataclasses.replace(d, alpha_min=lo, alpha_max=hi))


# --------------------------------------------------------------------------- certificates
@dataclass(frozen=True)
class LoopCertificate:
    """One certificate of a closed loop.

    Attributes
    ----------
    kind : str
        One of :data:`KINDS`.
    holds : bool
        The solver said optimal, the float re-check and the exact rational re-check passed
        (sampled kind: every alpha cell exactly certified), and any bound requirement is met.
    margin : float
        Smallest eigenvalue of the matrices that must be positive definite (float re-check);
        for the sampled kind the smallest cell margin. NaN when nothing was solved.
    reason : str
        Why it does not hold ('' when it does).
    claim : str
        What it proves when it holds.
    bound, bound_name : float or None, str
        The optimised number: ``t`` (robust stability), ``gamma`` (bounded real, w -> e),
        ``rho`` (QSR passivity index, w -> theta_dot), ``decay_rate`` (sampled).
    alpha_lo, alpha_hi : float
    controller, model : str
    detail : object
        The underlying result (:class:`verify.exact.CheckedCertificate`,
        :class:`verify.truncation.TruncationCertificate` or
        :class:`verify.sampled_certificate.SampledCertificate`).
    """

    kind: str
    holds: bool
    margin: float
    reason: str
    claim: str
    bound: float | None
    bound_name: str
    alpha_lo: float
    alpha_hi: float
    controller: str
    model: str
    detail: Any = dataclasses.field(default=None, repr=False, compare=False)

    def to_pandas(self) -> pd.DataFrame:
        """One row with :data:`COLUMNS`."""
        return pd.DataFrame([{c: getattr(self, c) for c in COLUMNS}], columns=COLUMNS)


class Certificates(tuple):
    """The certificates of one :func:`certify` call, in the order of its ``kinds``.

    Index by position or by kind (``certs["bounded_real"]``).
    """

    def __getitem__(self, key: Any) -> Any:
        if isinstance(key, str):
            for c in self:
                if c.kind == key:
                    return c
            raise KeyError(f"no certificate of kind {key!r}; have {[c.kind for c in self]}")
        return tuple.__getitem__(self, key)

    @property
    def holds(self) -> bool:
        """Every certificate holds."""
        return all(c.holds for c in self)

    def to_pandas(self) -> pd.DataFrame:
        """One row per certificate, :data:`COLUMNS`."""
        return pd.DataFrame([{c: getattr(x, c) for c in COLUMNS} for x in self], columns=COLUMNS)


def _solvers() -> tuple[str, ...]:
    import cvxpy as cp

    have = set(cp.installed_solvers())
    return tuple(s for s in lmi.SOLVERS if s in have) or lmi.SOLVERS


def _model_name(model: Any) -> str:
    if isinstance(model, LinearArm):
        return f"linear arm {model.name!r}"
    return f"flexible N={model.n_modes} ({model.basis})" if model.n_modes else "rigid"


def _lmi(kind: str, model: Any, ctrl: Any, study: Study, lo: float, hi: float,
         solvers: tuple[str, ...]) -> tuple[Any, str, str]:
    """(CheckedCertificate, claim, requirement failed) of one kept-mode LMI certificate."""
    cfg, d = study.certificates, model.disturbance
    out = "e" if kind in ("robust_stability", "bounded_real") else "theta_dot"
    poly = lmi.polytope_from_function(lambda a: closed_loop_linear(model, ctrl, a), lo, hi,
                                      inputs="w", outputs=out, name=f"{ctrl.name} w->{out}")
    fail = ""
    if kind == "robust_stability":
        cert = lmi.robust_stability(poly, eps=cfg.eps, solvers=solvers)
        claim = "asymptotically stable for every constant alpha in the interval"
    elif kind == "bounded_real":
        norm = sup_hinf_norm(poly.ss, np.linspace(lo, hi, NORM_GRID)).value
        cert = lmi.bounded_real(poly, eps=cfg.eps, solvers=solvers,
                                start=norm * 1.001 if math.isfinite(norm) else None)
        claim = f"||T_we||_inf < gamma = {cert.bound} for every alpha (bounded-real lemma)"
    elif kind == "qsr_passivity":
        cert = lmi.passivity_indices(poly, nu=cfg.qsr_nu, eps=cfg.eps, solvers=solvers)
        claim = (f"dissipative w -> theta_dot for theta_dot w - rho theta_dot^2 + nu w^2, rho = "
                 f"{cert.bound}, nu = {cfg.qsr_nu}")
        fail = "" if (cert.bound is not None and cert.bound > 0) else "rho > 0 not certified"
    else:
        k1, k2 = lmi.exp_term_sector(d.b, cfg.theta_dot_region, lo, hi)
        cert = lmi.sector_certificate(poly, k1, k2, eps=cfg.eps, solvers=solvers)
        claim = (f"circle criterion, regional (|theta_dot| <= {cfg.theta_dot_region} rad/s): the "
                 f"exponential term in sector [{k1:.6g}, {k2:.6g}] for every alpha")
    return check_certificate(cert, require=fail), claim, fail


def _certificate(kind: str, model: Any, ctrl: Any, study: Study, lo: float, hi: float,
                 solvers: tuple[str, ...]) -> LoopCertificate:
    head = dict(kind=kind, alpha_lo=lo, alpha_hi=hi, controller=ctrl.name, model=_model_name(model))

    def refused(why: str) -> LoopCertificate:
        return LoopCertificate(holds=False, margin=math.nan, bound=None, bound_name="", claim="",
                               reason=why, **head)

    try:
        if kind in LMI_KINDS:
            bad = refusal.unstable_alpha(lambda a: closed_loop_linear(model, ctrl, a).A, lo, hi)
            if bad:
                return refused(bad)
            chk, claim, _ = _lmi(kind, model, ctrl, study, lo, hi, solvers)
            reason = chk.reason
            if not chk.holds:
                def alone(a: float) -> tuple[bool, str]:
                    c1, _, _ = _lmi(kind, model, ctrl, study, a, a, solvers)
                    return c1.holds, c1.reason

                reason = refusal.explain(reason, lo=lo, hi=hi, holds_at=alone if hi > lo else None,
                                         A_of=lambda a: closed_loop_linear(model, ctrl, a).A)
            return LoopCertificate(holds=chk.holds, margin=chk.margin, reason=reason, claim=claim,
                                   bound=chk.cert.bound, bound_name=chk.cert.bound_name, detail=chk,
                                   **head)
        if not isinstance(model, FlexibleLink):
            return refused(f"{kind} needs the study's flexible-link model, not a {type(model).__name__}")
        if lo == hi:
            return refused(f"{kind} is posed over an interval: give alpha = (lo, hi) with lo < hi")
        if kind in ("sampled_robust_stability", "sampled_truncation_robust_stability"):
            every = kind == "sampled_truncation_robust_stability"
            sc = (certify_sampled_truncation if every else certify_sampled_loop)(model, ctrl, study.simulation)
            margin = min((c.margin for c in sc.cells), default=math.nan) if sc.holds else math.nan
            what = (f"on the FE link with every mode ({sc.tail.n_kept} kept exactly, "
                    f"{sc.tail.n_modes - sc.tail.n_kept} bounded)" if every and sc.tail else "(kept modes)")
            return LoopCertificate(holds=sc.holds, margin=margin, reason=sc.reason, bound=sc.decay_rate,
                                   bound_name="decay_rate", detail=sc,
                                   claim=(f"the sampled loop at {study.simulation.sample_rate_hz:g} Hz "
                                          f"(ZOH) {what} is stable for every alpha ({sc.n_cells} cells)"),
                                   **head)
        cfg = study.certificates
        (tc,) = certify_truncation(model, ctrl, (kind.removeprefix("truncation_"),), eps=cfg.eps,
                                   qsr_nu=cfg.qsr_nu, theta_dot_region=cfg.theta_dot_region,
                                   solvers=solvers)
        chk = tc.checked
        reason = "" if tc.holds else tc.text.partition(" -- does not hold: ")[2] or tc.text
        return LoopCertificate(holds=tc.holds, margin=chk.margin if chk is not None else math.nan,
                               reason=reason, claim=tc.text, bound=tc.value, bound_name="",
                               detail=tc, **head)
    except _POSING_ERRORS as exc:
        return refused(f"could not be posed: {type(exc).__name__}: {exc}")


def certify(controller: Any, plant: Any = None, *, study: Study | Mapping | str | Path | None = None,
            alpha: tuple[float, float] | None = None, kinds: Sequence[str] = DEFAULT_KINDS,
            name: str | None = None, designs: Mapping | None = None) -> Certificates:
    """Certify a closed loop over an alpha interval.

    Parameters
    ----------
    controller : control.StateSpace, control.TransferFunction, str or controller
        A python-control LTI controller (continuous or discrete; from theta_m, or from
        [theta_m, theta_dot_m], to the torque: :class:`design.lti.LTIController`), a label
        of the study's registry (``"corrected/hybrid"``) or a controller of the study.
    plant : FlexibleLink, LinearArm or None
        The arm: the study's model (default :func:`build_plant` of ``study``) or an
        alpha-family of your own (:class:`design.lti.LinearArm`; LMI kinds only).
    study : Study, dict, path or None
        Simulation (sample rate, derivative filter) and certificate settings (eps, nu of the
        QSR supply, the circle criterion's region); default the paper's.
    alpha : (lo, hi), optional
        The interval; default the plant's (its disturbance's alpha range).
    kinds : sequence of str
        Any of :data:`KINDS`.
    name : str, optional
        The controller's name in the table (LTI controllers).
    designs : mapping, optional
        The optimised designs' values, for ``optimised/*`` labels.

    Returns
    -------
    Certificates
        One :class:`LoopCertificate` per kind, in order; ``.holds``, ``.to_pandas()``. A
        certificate that cannot be posed is one that does not hold, with the reason.

    Raises
    ------
    ValueError
        For an unknown kind or an empty or reversed interval.
    """
    st = load_study(study)
    unknown = [k for k in kinds if k not in KINDS]
    if unknown:
        raise ValueError(f"unknown certificate kind(s) {unknown}; known: {', '.join(KINDS)}")
    model = plant if plant is not None else build_plant(st)
    ctrl = as_controller(controller, st, name=name, designs=designs)
    lo, hi = alpha if alpha is not None else (model.disturbance.alpha_min, model.disturbance.alpha_max)
    lo, hi = float(lo), float(hi)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
        raise ValueError(f"alpha interval must be finite with lo <= hi, got ({lo}, {hi})")
    model = _with_interval(model, lo, hi)
    solvers = _solvers()
    return Certificates(_certificate(k, model, ctrl, st, lo, hi, solvers) for k in kinds)


# --------------------------------------------------------------------------- simulation
def simulate(controller: Any, plant: FlexibleLink | None = None, *,
             study: Study | Mapping | str | Path | None = None,
             reference: str | Callable | np.ndarray = "sine", alphas: float | Iterable[float] = 0.0,
             horizon: float | None = None, noise: bool = False, seeds: Iterable[int] | None = None,
             x0: Any = None, record_every: int = 1, name: str | None = None,
             designs: Mapping | None = None) -> SimResult:
    """The nonlinear closed loop, one run per alpha (:func:`design.simulate.simulate`).

    Parameters
    ----------
    controller : LTI system, label, controller or Policy
        As for :func:`certify`, or any object with the :class:`design.simulate.Policy`
        signature (``n_states``, ``initial_state(nb)``, ``policy(t, theta_m, theta_dot_m,
        ref, z) -> (tau, z_next)``, batched over runs).
    plant : FlexibleLink, optional
        Default :func:`build_plant` of ``study``.
    study : Study, dict, path or None
        Its ``simulation`` section: rate, horizon, noise, derivative filter.
    reference : str, callable or array
        A name of :data:`design.simulate.REFERENCES`; a function of the time grid (an
        array [s]) returning theta_d [rad] (derivatives by central differences) or a
        :class:`~design.simulate.RefSample`; or theta_d sampled on the grid ``k / f_s``.
    alphas : float or sequence
        One run per value [s/rad].
    horizon : float, optional
        Replaces ``simulation.horizon_s`` [s].
    noise, seeds, x0, record_every
        As for :func:`design.simulate.simulate`.

    Returns
    -------
    SimResult
        ``to_pandas()`` (one row per run and sample) and ``plot()``.

    Examples
    --------
    >>> import numpy as np, control
    >>> res = simulate(control.ss([], [], [], [[-1.0, -0.5]]), build_plant(n_modes=0),
    ...                reference=lambda t: 0.1 * np.sin(t), alphas=[0.0, 1.0], horizon=1.0)
    >>> res.theta.shape, bool(res.diverged.any())
    ((2, 1001), False)
    >>> list(res.to_pandas().columns[:4])
    ['run', 'alpha', 'time', 'theta']
    """
    st = load_study(study)
    sim = st.simulation if horizon is None else dataclasses.replace(st.simulation, horizon_s=float(horizon))
    model = plant if plant is not None else build_plant(st)
    if isinstance(controller, (control.StateSpace, control.TransferFunction, str)):
        policy = as_controller(controller, st, name=name, designs=designs)
    elif isinstance(controller, Policy):
        policy = controller
    else:
        raise TypeError("controller must be an LTI system, a registry label or a Policy "
                        f"(n_states, initial_state(nb), __call__), got {type(controller).__name__}")
    a = np.atleast_1d(np.asarray(alphas, dtype=float))
    return _simulate(model, policy, a, reference, sim, noise=noise,
                     seeds=None if seeds is None else np.asarray(list(seeds)), x0=x0,
                     record_every=record_every)


# --------------------------------------------------------------------------- robustness margin
@dataclass(frozen=True)
class Margin:
    """How far a parameter's range can be scaled with the certificate still holding.

    The range at scaling k is ``[nominal - k (nominal - lo), nominal + k (hi - nominal)]``;
    k = 1 is the study's range. As MATLAB's ``robstab`` reports a stability margin, this
    reports bounds on the largest certified scaling: ``lower`` (certified) and ``upper``
    (not certified; inf if certified up to ``max_scale``).

    Attributes
    ----------
    parameter : str
    kind : str
    lower, upper : float
    nominal, lo, hi : float
        The unit range (k = 1).
    method : str
        How a scaled range was certified: for alpha the certificate itself (the whole
        interval: the loop is affine in alpha); for a plant parameter the certificate at
        every point of a grid of the range (a grid, not a proof between its points).
    """

    parameter: str
    kind: str
    lower: float
    upper: float
    nominal: float
    lo: float
    hi: float
    method: str

    def to_pandas(self) -> pd.DataFrame:
        """One row of the fields."""
        return pd.DataFrame([dataclasses.asdict(self)])


class Margins(tuple):
    """The :class:`Margin` of each parameter; ``to_pandas()`` stacks them."""

    def to_pandas(self) -> pd.DataFrame:
        return pd.DataFrame([dataclasses.asdict(m) for m in self])


def _bisect(certified: Callable[[float], bool], max_scale: float, tol: float) -> tuple[float, float]:
    """(lower, upper) of the largest scaling in [0, max_scale] at which ``certified`` holds."""
    if certified(max_scale):
        return max_scale, math.inf
    if not certified(tol):  # (not at 0: a single system is not an interval for every kind)
        return 0.0, tol
    return bisect(certified, tol, max_scale, max_iter=200, stop=lambda g, b: b - g <= tol)


def robustness_margin(controller: Any, plant: FlexibleLink | None = None, *,
                      study: Study | Mapping | str | Path | None = None,
                      parameters: Sequence[str] | None = None, kind: str = "robust_stability",
                      max_scale: float = 4.0, tol: float = 0.02, n_grid: int = 3,
                      name: str | None = None, designs: Mapping | None = None) -> Margins:
    """The largest scaling of each uncertain range over which ``kind`` is certified (``robstab``).

    Parameters
    ----------
    controller, plant, study, name, designs
        As for :func:`certify`.
    parameters : sequence of str, optional
        ``"alpha"`` (the disturbance's interval, about its centre) and fields of
        :class:`~design.params.PlantParams` with a range in ``study.montecarlo.uncertain``;
        default alpha and every such field.
    kind : str
        The certificate (:data:`KINDS`; a plant parameter needs the study's model).
    max_scale : float
        Largest scaling tried.
    tol : float
        Bisection stops when ``upper - lower <= tol``.
    n_grid : int
        Points of a plant parameter's scaled range certified (ends included).

    Returns
    -------
    Margins
        One :class:`Margin` per parameter.

    Examples
    --------
    A PD with kd = 0.3 N m s/rad on the rigid link stays stable while the anti-damping
    c - b alpha stays below kd, i.e. down to alpha = (c - kd) / b = -1.4: the interval
    [-1, 1] scales by 1.4 about its centre.

    >>> import control
    >>> m = robustness_margin(control.ss([], [], [], [[-1.0, -0.3]]), build_plant(n_modes=0),
    ...                       study={"simulation": {"derivative_tau": 0.0}}, parameters=["alpha"],
    ...                       tol=0.01)
    >>> m[0].lower <= 1.4 <= m[0].upper, round(m[0].upper - m[0].lower, 3) <= 0.01
    (True, True)
    """
    st = load_study(study)
    if kind not in KINDS:
        raise ValueError(f"unknown certificate kind {kind!r}; known: {', '.join(KINDS)}")
    model = plant if plant is not None else build_plant(st)
    ctrl = as_controller(controller, st, name=name, designs=designs)
    uncertain = {p.name: p for p in st.montecarlo.uncertain if p.name != "alpha"}
    names = list(parameters) if parameters is not None else ["alpha", *uncertain]
    d = model.disturbance
    out = []
    for p in names:
        if p == "alpha":
            lo, hi, nom = d.alpha_min, d.alpha_max, 0.5 * (d.alpha_min + d.alpha_max)

            def ok(k: float, lo=lo, hi=hi, nom=nom) -> bool:
                return certify(ctrl, model, study=st, alpha=(nom - k * (nom - lo), nom + k * (hi - nom)),
                               kinds=(kind,))[0].holds

            method = "the certificate over the whole scaled interval (affine in alpha)"
        else:
            if p not in uncertain or not isinstance(model, FlexibleLink):
                raise ValueError(f"parameter {p!r} has no range: use 'alpha' or one of "
                                 f"{sorted(uncertain)} (montecarlo.uncertain) on the study's model")
            lo, hi = uncertain[p].support
            nom = float(getattr(model.plant, p))
            lo, hi = min(lo, nom), max(hi, nom)

            def ok(k: float, p=p, lo=lo, hi=hi, nom=nom) -> bool:
                disc = dataclasses.replace(st.discretisation, n_elements=model.n_elements,
                                           n_modes=model.n_modes, basis=model.basis)
                for v in np.linspace(nom - k * (nom - lo), nom + k * (hi - nom), n_grid):
                    try:
                        m_v = build_model(dataclasses.replace(model.plant, **{p: float(v)}), d, disc)
                    except ConfigError:
                        return False  # out of the parameter's physical range
                    if not certify(ctrl, m_v, study=st, kinds=(kind,))[0].holds:
                        return False
                return True

            method = f"the certificate at {n_grid} points of the scaled range (a grid, not a proof between them)"
        lower, upper = _bisect(ok, float(max_scale), float(tol))
        out.append(Margin(p, kind, lower, upper, nom, lo, hi, method))
    return Margins(out)
