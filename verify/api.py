"""The study as a library: build an arm, certify a controller on it, simulate it (issues 13, 21).

Four steps, each one call, in the idiom of python-control and MATLAB's Robust Control Toolbox:

* :func:`build_plant` -- the reduced flexible-link model from a config (a TOML path, a dict,
  a :class:`~design.params.Study`) or from parameters: an :class:`Arm`, which remembers its
  study (so ``certify(K, arm)`` uses the arm's sample rate, filter and certificate settings);
  ``arm.linearize(alpha)`` is the python-control ``StateSpace`` of eq. 18;
* :func:`certify` -- any python-control LTI controller (continuous or discrete,
  ``StateSpace`` or ``TransferFunction``), or one of the study's own, on the study's arm or on
  your own alpha-family (:class:`design.lti.LinearArm`), over an alpha interval, for the
  certificate kinds of :data:`KINDS` -> :class:`Certificates`;
* :func:`simulate` -- the nonlinear closed loop (:func:`design.simulate.simulate`) with a
  named, callable or sampled reference and any controller with the
  :class:`design.simulate.Policy` call signature -> :class:`design.simulate.SimResult`
  (python-control's ``TimeResponseData`` names: ``time``, ``outputs``, ``inputs``;
  ``to_pandas()``, ``plot()``, ``step_info()``);
* :func:`robustness_margin` -- as MATLAB's ``robstab``: how far all the chosen uncertain
  ranges can be scaled *jointly* with the certificate still holding, and the destabilising
  values and frequency when a destabilising case is found -> :class:`Margin`.

Sign convention
---------------
The controller acts on the *measurement minus the reference*::

    tau = K [theta_m - theta_d, theta_dot_m - theta_d_dot]

(:class:`design.lti.LTIController`). python-control's habit, ``u = K (r - y)``, is the
negative: a K designed that way is passed as ``-K``. A stabilising PD is
``K = -[kp, kd]``. When a loop is unstable with K and stable with -K, :func:`certify` says so
in every failing certificate's reason and :func:`simulate` in a
:class:`SignConventionWarning` (and ``SimResult.notes``). The inputs of K are taken by name
when they are named (``theta_m``, ``theta_dot_m``; python-control's default ``u[0]``,
``u[1]`` are taken in that order).

Discrete controllers
--------------------
A discrete K must have ``dt`` equal to the simulator's sample period ``1 /
simulation.sample_rate_hz`` (``dt=True``, "unspecified", is refused). In python-control
0.10.2 ``control.tf("z", dt=Ts)`` raises TypeError; what works::

    Ts = 1 / study.simulation.sample_rate_hz
    z = control.tf([1, 0], [1], dt=Ts)                       # the shift operator z
    K = -(kp + ki * Ts * z / (z - 1) + kd * (z - 1) / (Ts * z))   # a discrete PID
    K = control.c2d(K_continuous, Ts, "tustin")              # or discretise your own
    K = control.ss(Ad, Bd, Cd, Dd, dt=Ts)                    # or give the matrices

The continuous-time certificate kinds use K's continuous-time ZOH equivalent; a discrete K
with a pole at z = 0 or on the negative real axis (a pure backward difference) has none, and
only ``sampled_robust_stability`` and :func:`simulate` apply to it.

``design`` never imports ``verify``; this module imports both. Each certificate here is
posed exactly as the certificates stage poses it (:mod:`verify.certify.lmi`, :mod:`verify.certify.exact`,
:mod:`verify.certify.truncation`, :mod:`verify.certify.sampled_certificate`): a certificate holds only when
its exact rational re-check passes. The sampled kinds take the controller's one-sample map
exactly (:mod:`verify.certify.linearise`: a discrete LTI controller's own matrices, an integrator
at z = 1 exactly); a refusal names the failing condition and the alpha where it fails
(:mod:`verify.certify.refusal`).

Examples
--------
>>> import control
>>> from verify import api
>>> arm = api.build_plant({"discretisation": {"n_modes": 0}})  # the rigid link of the paper
>>> pd_ctrl = control.ss([], [], [], [[-1.0, -0.5]])  # tau = -(1.0 theta_m + 0.5 theta_dot_m)
>>> certs = api.certify(pd_ctrl, arm, kinds=("robust_stability",))
>>> certs.holds, certs["robust_stability"].reason
(True, '')
>>> print(api.certify(-pd_ctrl, arm, kinds=("robust_stability",))[0].reason)  # doctest: +ELLIPSIS
likely a sign mistake: the loop is unstable with K ... stable with -K ...
"""

from __future__ import annotations

import dataclasses
import html
import math
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import control
import numpy as np
import pandas as pd

from design import registry
from design.controllers import closed_loop_linear, closed_loop_state_matrix
from design.lti import LinearArm, LTIController
from design.params import ConfigError, Study, load_config, study_from_dict
from design.plant import FlexibleLink, build_model
from design.simulate import Policy, SimResult
from design.simulate import simulate as _simulate
from verify.certify import lmi, refusal
from verify.certify.exact import check_certificate
from verify.certify.margin import (
    Margin,
    MarginSearch,
    UncertainRange,
    bisect_margin,
    check_arguments,
    loop_stability,
    search_limit,
    uncertain_ranges,
    with_interval,
)
from verify.certify.norms import peak_gain, sup_hinf_norm
from verify.certify.sampled_certificate import certify_sampled_loop, certify_sampled_truncation
from verify.certify.truncation import certify as certify_truncation
from verify.common.progress import AUTO_DELAY_S, bar
from verify.common.progress import mode as progress_mode

__all__ = ["KINDS", "DEFAULT_KINDS", "NORM_GRID", "SIGN_CONVENTION", "Arm", "LoopCertificate",
           "Certificates", "UncertainRange", "Margin", "SignConventionWarning", "load_study",
           "build_plant", "as_controller", "certify", "simulate", "robustness_margin", "sign_hint"]

#: Continuous-time certificates of the linearised loop on the kept modes (:mod:`verify.certify.lmi`).
LMI_KINDS = ("robust_stability", "bounded_real", "qsr_passivity", "circle_sector")
#: Every kind :func:`certify` poses (the ``kind`` column of ``tables/certificates.csv``).
KINDS = (LMI_KINDS + ("sampled_robust_stability", "sampled_truncation_robust_stability")
         + tuple(f"truncation_{k}" for k in LMI_KINDS))
#: What :func:`certify` poses unless told otherwise.
DEFAULT_KINDS = LMI_KINDS + ("sampled_robust_stability",)
#: alpha values of the sup-norm that starts the bounded-real bisection (as the stage) and
#: gives its lower bound.
NORM_GRID = 21
#: alpha values at which :func:`sign_hint` compares the loops with K and with -K.
SIGN_GRID = 21
#: Columns of :meth:`Certificates.to_pandas`.
COLUMNS = ["kind", "holds", "margin", "bound", "bound_name", "lower", "critical_frequency",
           "alpha_lo", "alpha_hi", "controller", "model", "claim", "reason"]
#: The convention in one sentence (module docstring).
SIGN_CONVENTION = ("this API takes tau = K [theta_m - theta_d, theta_dot_m - theta_d_dot] (measurement "
                   "minus reference), the negative of python-control's u = K (r - y): pass -K")
#: Seconds per simulated sample and run, the estimate behind ``simulate(progress=None)`` [s].
_SECONDS_PER_STEP_AND_RUN = 5e-6

_POSING_ERRORS = (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError)


class SignConventionWarning(UserWarning):
    """A simulated loop diverged that would be stable with the controller's sign flipped."""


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


@dataclass(frozen=True)
class Arm(FlexibleLink):
    """The study's flexible-link model together with the :class:`~design.params.Study` it was
    built from (what :func:`build_plant` returns).

    Everything of :class:`design.plant.FlexibleLink` (``linearize(alpha)``, ``omega_modes``,
    ...), plus :attr:`study`: :func:`certify`, :func:`simulate` and :func:`robustness_margin`
    take the sample rate, the derivative filter and the certificate settings (eps, nu of the
    QSR supply, the circle criterion's region) from it unless given ``study=``. Its
    ``plant``, ``disturbance`` and ``discretisation`` sections are the arm's own.
    """

    study: Study | None = dataclasses.field(default=None, compare=False)

    def __repr__(self) -> str:
        kind = f"{self.n_modes} flexible mode(s), {self.basis} basis" if self.n_modes else "rigid"
        name = self.study.name if self.study is not None else "?"
        d, p = self.disturbance, self.plant
        sim = self.study.simulation if self.study is not None else None
        at = f", simulated at {sim.sample_rate_hz:g} Hz" if sim is not None else ""
        return (f"<Arm of study {name!r}: {kind}, L = {p.L:g} m, J = {p.J_rigid:.4g} kg m^2, "
                f"alpha in [{d.alpha_min:g}, {d.alpha_max:g}] s/rad{at}>")


def build_plant(config: str | Path | Mapping | Study | None = None, *, n_modes: int | None = None,
                plant=None, disturbance=None, discretisation=None) -> Arm:
    """The reduced flexible-link model (:func:`design.plant.build_model`) with its study.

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
    Arm
        A :class:`~design.plant.FlexibleLink` that remembers its study (``arm.study``, with
        the sections above replaced); ``.linearize(alpha)`` is the python-control
        ``StateSpace`` of eq. 18 (input tau, outputs theta, theta_dot, tip deflection, root
        moment).

    Examples
    --------
    >>> arm = build_plant(n_modes=2)
    >>> sys = arm.linearize(0.0)
    >>> sys.ninputs, sys.noutputs, sys.nstates
    (1, 4, 6)
    >>> arm.study.discretisation.n_modes
    2
    """
    study = load_study(config)
    disc = discretisation or study.discretisation
    if n_modes is not None:
        disc = dataclasses.replace(disc, n_modes=n_modes)
    link = build_model(plant or study.plant, disturbance or study.disturbance, disc)
    return _as_arm(link, _study_of(study, link, disc))


def _study_of(study: Study, link: FlexibleLink, disc) -> Study:
    """``study`` with the arm's plant, disturbance and discretisation; a sweep range the new
    alpha interval no longer contains is clipped to it (the sweep is not the arm's concern)."""
    d, sw = link.disturbance, study.sweep
    sweep = sw
    if sw.alpha_min < d.alpha_min or sw.alpha_max > d.alpha_max:
        sweep = dataclasses.replace(sw, alpha_min=max(sw.alpha_min, d.alpha_min),
                                    alpha_max=min(sw.alpha_max, d.alpha_max))
    try:
        return dataclasses.replace(study, plant=link.plant, disturbance=d, discretisation=disc, sweep=sweep)
    except ConfigError:  # an arm the study's own limits refuse (more modes than a study keeps)
        return study


def _as_arm(link: FlexibleLink, study: Study) -> Arm:
    fields = {f.name: getattr(link, f.name) for f in dataclasses.fields(FlexibleLink)}
    return Arm(**fields, study=study)


def _arm_and_study(plant: Any, study: Any) -> tuple[Any, Study]:
    """(model, study): an explicit ``study`` wins, else the arm's own, else the paper's."""
    if study is not None:
        st = load_study(study)
    elif getattr(plant, "study", None) is not None:
        st = plant.study
    else:
        st = Study()
    model = plant if plant is not None else build_plant(st)
    return model, st


def as_controller(controller: Any, study: Study | None = None, *, name: str | None = None,
                  designs: Mapping | None = None) -> Any:
    """What the study's tools take: a policy with a ``linear`` controller.

    A python-control LTI system becomes an :class:`~design.lti.LTIController` (discretised
    with ``study.simulation``'s sample period, ZOH; its inputs checked by name); a label of
    :data:`design.registry.REGISTRY` (``"corrected/hybrid"``) is built for ``study``
    (``designs``: the optimised designs' values, ``tables/design.json``, for
    ``optimised/*``); a controller of the study's own (or any object with ``linear`` and the
    :class:`~design.simulate.Policy` signature) is returned as it is.
    """
    study = study or Study()
    if isinstance(controller, (control.StateSpace, control.TransferFunction)):
        return LTIController(controller, study.simulation, name=name or "lti")
    if isinstance(controller, str):
        return registry.build(study, controller, designs)
    if callable(controller) and hasattr(controller, "initial_state") and "linear" in dir(controller):
        return controller
    raise TypeError("controller must be a control.StateSpace / TransferFunction, a registry label "
                    f"or a controller of the study, got {type(controller).__name__}")


def _model_name(model: Any) -> str:
    if isinstance(model, LinearArm):
        return f"linear arm {model.name!r}"
    return f"flexible N={model.n_modes} ({model.basis})" if model.n_modes else "rigid"


# --------------------------------------------------------------------------- stability and sign
def sign_hint(K: Any, model: Any, study: Study | None = None, alphas: Iterable[float] | None = None, *,
              name: str = "lti") -> str:
    """'' unless the loop is unstable with ``K`` and stable with ``-K``; then the sentence that
    names the likely mistake (:data:`SIGN_CONVENTION`).

    Parameters
    ----------
    K : control.StateSpace or control.TransferFunction
    model : FlexibleLink or LinearArm
    study : Study, optional
        Its ``simulation`` section (sample rate, derivative filter).
    alphas : iterable of float, optional
        Where the loops are compared; default :data:`SIGN_GRID` points of the model's interval.
    """
    st = study or getattr(model, "study", None) or Study()
    d = model.disturbance
    a = list(alphas) if alphas is not None else list(np.linspace(d.alpha_min, d.alpha_max, SIGN_GRID))
    try:
        bad = loop_stability(model, LTIController(K, st.simulation, name=name), a, st.simulation)
        if bad[0] < 0:
            return ""
        good = loop_stability(model, LTIController(-K, st.simulation, name=name), a, st.simulation)
    except _POSING_ERRORS:
        return ""
    if good[0] >= 0:
        return ""
    eig = f"eigenvalue {bad[2]:.4g}" if bad[3] == "s" else f"eigenvalue z = {bad[2]:.4g}, |z| = {abs(bad[2]):.6g}"
    return (f"likely a sign mistake: the loop is unstable with K ({eig} at alpha = {bad[1]:g}) and stable "
            f"with -K at each of {len(a)} alphas in [{min(a):g}, {max(a):g}]; {SIGN_CONVENTION}")


# --------------------------------------------------------------------------- certificates
_BOUND_MEANING = {
    "t": ("the Lyapunov LMI's margin: -(A'P + PA) >= t I with eps I <= P <= I at both alpha vertices "
          "(common P); then V = x'Px decays at least like exp(-t time), t in 1/s"),
    "t_pdlf": ("the margin of the parameter-dependent Lyapunov LMI (S-procedure), P(alpha) affine; "
               "no decay-rate meaning"),
    "gamma": "an upper bound on sup_alpha ||T_we||_inf (w: torque disturbance [N m], e = theta_d - theta [rad])",
    "rho": "the certified output-feedback passivity index w -> theta_dot [N m s/rad]",
    "nu_star": "the passivity shortage [rad/s per N m] the kept loop needs from the omitted modes",
}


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
        for the sampled kind the smallest cell margin. NaN when nothing was solved. The LMIs
        are posed with every such matrix >= ``eps`` I and the bounds (gamma, rho) optimised,
        so a holding certificate of those kinds shows a margin of about ``eps``: that is by
        construction, not a near miss (:attr:`margin_text`).
    reason : str
        Why it does not hold ('' when it does); a likely sign mistake first (:func:`sign_hint`).
    claim : str
        What it proves when it holds.
    bound, bound_name : float or None, str
        The optimised number (:attr:`bound_meaning`): ``t`` (robust stability: the Lyapunov
        LMI's margin), ``gamma`` (bounded real, w -> e: an upper bound), ``rho`` (QSR
        passivity index, w -> theta_dot), ``nu_star`` (truncation robust stability). The
        sampled kind has none (it proves |z| < 1 for every alpha).
    alpha_lo, alpha_hi : float
    controller, model : str
    detail : object
        The underlying result (:class:`verify.certify.exact.CheckedCertificate`,
        :class:`verify.certify.truncation.TruncationCertificate` or
        :class:`verify.certify.sampled_certificate.SampledCertificate`).
    eps : float
        The LMIs' strictness margin (``certificates.eps``).
    lower : float or None
        ``bounded_real``: a lower bound on sup_alpha ||T_we||_inf, the peak gain of the worst of
        :data:`NORM_GRID` alphas (attained there, as ``wcgain``'s LowerBound); ``bound`` is
        the upper bound. None for the other kinds.
    critical_frequency, critical_alpha : float or None
        ``bounded_real``: where the lower bound is attained [rad/s, s/rad].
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
    eps: float = math.nan
    lower: float | None = None
    critical_frequency: float | None = None
    critical_alpha: float | None = None

    @property
    def upper(self) -> float | None:
        """``bounded_real``: the certified upper bound gamma (= :attr:`bound`); else None."""
        return self.bound if self.bound_name == "gamma" else None

    @property
    def bound_meaning(self) -> str:
        """What :attr:`bound` is, in words ('' if there is none)."""
        name = self.bound_name
        if name == "t" and getattr(getattr(self.detail, "cert", None), "kind", "") == "pdlf_stability":
            name = "t_pdlf"
        return _BOUND_MEANING.get(name, "")

    @property
    def margin_text(self) -> str:
        """How to read :attr:`margin`."""
        m, eps = self.margin, self.eps
        if not math.isfinite(m):
            return "no solution was checked"
        if self.kind == "sampled_robust_stability":
            return (f"smallest cell margin {m:.3g}: lambda_min(P - rho^2 T'PT) - mu in the worst alpha cell "
                    "(float; each cell's exact check proves it > 0)")
        if not (math.isfinite(eps) and eps > 0):
            return f"margin {m:.3g}: the smallest eigenvalue of the matrices that must be positive definite"
        r = m / eps
        if 0 < r < 10:
            return (f"margin {m:.2g} = {r:.2g} eps: posed with margin eps and the bound optimised to the "
                    "edge, a holding certificate sits at about eps by construction -- not a near miss; "
                    "the proof is the exact rational re-check")
        return (f"margin {m:.3g} = {r:.3g} eps: the smallest eigenvalue of the matrices that must be "
                "positive definite")

    def to_pandas(self) -> pd.DataFrame:
        """One row with :data:`COLUMNS`."""
        return pd.DataFrame([{c: getattr(self, c) for c in COLUMNS}], columns=COLUMNS)

    def _bound_text(self) -> str:
        if self.bound is None or not self.bound_name:
            return ""
        text = f"{self.bound_name} = {self.bound:.6g}"
        if self.lower is not None:
            text += (f" (lower bound {self.lower:.6g} at alpha = {self.critical_alpha:g}, "
                     f"{self.critical_frequency:.4g} rad/s)")
        return text

    def summary(self) -> str:
        """A few lines: verdict, claim or reason, bound, margin."""
        verdict = "holds" if self.holds else "does NOT hold"
        lines = [f"{self.kind} {verdict} for {self.controller!r} on {self.model}, alpha in "
                 f"[{self.alpha_lo:g}, {self.alpha_hi:g}] s/rad"]
        lines.append(("  proves: " + self.claim) if self.holds else ("  why: " + self.reason))
        if self._bound_text():
            lines.append(f"  {self._bound_text()}: {self.bound_meaning}")
        if self.holds:
            lines.append("  " + self.margin_text)
        return "\n".join(lines)

    def __repr__(self) -> str:
        return self.summary()

    def _repr_html_(self) -> str:
        return Certificates([self])._repr_html_()


class Certificates(tuple):
    """The certificates of one :func:`certify` call, in the order of its ``kinds``.

    Index by position or by kind (``certs["bounded_real"]``); ``print(certs)`` gives one line
    per certificate, a notebook a table. :attr:`sign_hint` is the likely sign mistake, if any.
    """

    def __new__(cls, items: Iterable[LoopCertificate] = (), sign_hint: str = "") -> Certificates:
        obj = super().__new__(cls, items)
        obj.sign_hint = sign_hint
        return obj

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

    def _head(self) -> str:
        if not self:
            return "no certificates"
        c = self[0]
        n = sum(x.holds for x in self)
        return (f"Certificates of {c.controller!r} on {c.model}, alpha in [{c.alpha_lo:g}, {c.alpha_hi:g}] "
                f"s/rad: {n} of {len(self)} hold")

    def __repr__(self) -> str:
        width = max((len(c.kind) for c in self), default=0)
        lines = [self._head()]
        for c in self:
            why = c.reason.removeprefix(f"{self.sign_hint}. Details: ") if self.sign_hint else c.reason
            what = c._bound_text() if c.holds else _shorten(why, 110)
            lines.append(f"  {c.kind:<{width}}  {'holds' if c.holds else 'FAILS'}  {what}".rstrip())
        if self.sign_hint:
            lines.append("  " + self.sign_hint)
        return "\n".join(lines)

    def _repr_html_(self) -> str:
        esc = html.escape
        rows = "".join(
            f"<tr><td><code>{esc(c.kind)}</code></td><td>{'holds' if c.holds else '<b>fails</b>'}</td>"
            f"<td>{esc(c._bound_text())}</td><td>{esc(c.margin_text if c.holds else '')}</td>"
            f"<td>{esc(c.claim if c.holds else c.reason)}</td></tr>" for c in self)
        hint = f"<p><b>{esc(self.sign_hint)}</b></p>" if self.sign_hint else ""
        return (f"<p>{esc(self._head())}</p>{hint}<table><thead><tr><th>kind</th><th>verdict</th>"
                f"<th>bound</th><th>margin</th><th>claim or reason</th></tr></thead><tbody>{rows}"
                "</tbody></table>")


def _shorten(text: str, n: int) -> str:
    return text if len(text) <= n else text[: n - 3].rstrip() + "..."


def _solvers() -> tuple[str, ...]:
    import cvxpy as cp

    have = set(cp.installed_solvers())
    return tuple(s for s in lmi.SOLVERS if s in have) or lmi.SOLVERS


def _lmi(kind: str, model: Any, ctrl: Any, study: Study, lo: float, hi: float,
         solvers: tuple[str, ...]) -> tuple[Any, str, dict]:
    """(CheckedCertificate, claim, extra fields) of one kept-mode LMI certificate."""
    cfg, d = study.certificates, model.disturbance
    out = "e" if kind in ("robust_stability", "bounded_real") else "theta_dot"
    poly = lmi.polytope_from_function(lambda a: closed_loop_linear(model, ctrl, a), lo, hi,
                                      inputs="w", outputs=out, name=f"{ctrl.name} w->{out}")
    fail, extra = "", {}
    if kind == "robust_stability":
        cert = lmi.robust_stability(poly, eps=cfg.eps, solvers=solvers)
        claim = "asymptotically stable for every constant alpha in the interval"
    elif kind == "bounded_real":
        sup = sup_hinf_norm(poly.ss, np.linspace(lo, hi, NORM_GRID))
        cert = lmi.bounded_real(poly, eps=cfg.eps, solvers=solvers,
                                start=sup.value * 1.001 if math.isfinite(sup.value) else None)
        if math.isfinite(sup.value):
            s = poly.ss(sup.alpha)
            g, w = peak_gain(s.A, s.B, s.C, s.D)
            extra = {"lower": float(g), "critical_frequency": float(w), "critical_alpha": float(sup.alpha)}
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
    return check_certificate(cert, require=fail), claim, extra


_TRUNCATION_BOUND = {"robust_stability": "nu_star", "bounded_real": "gamma", "qsr_passivity": "rho",
                     "circle_sector": ""}


def _certificate(kind: str, model: Any, ctrl: Any, study: Study, lo: float, hi: float,
                 solvers: tuple[str, ...], name: str | None = None) -> LoopCertificate:
    head = dict(kind=kind, alpha_lo=lo, alpha_hi=hi, controller=name or ctrl.name, model=_model_name(model),
                eps=float(study.certificates.eps))

    def refused(why: str) -> LoopCertificate:
        return LoopCertificate(holds=False, margin=math.nan, bound=None, bound_name="", claim="",
                               reason=why, **head)

    try:
        if kind in LMI_KINDS:
            bad = refusal.unstable_alpha(lambda a: closed_loop_state_matrix(model, ctrl, a), lo, hi)
            if bad:
                return refused(bad)
            chk, claim, extra = _lmi(kind, model, ctrl, study, lo, hi, solvers)
            reason = chk.reason
            if not chk.holds:
                def alone(a: float) -> tuple[bool, str]:
                    c1, _, _ = _lmi(kind, model, ctrl, study, a, a, solvers)
                    return c1.holds, c1.reason

                reason = refusal.explain(reason, lo=lo, hi=hi, holds_at=alone if hi > lo else None,
                                         A_of=lambda a: closed_loop_state_matrix(model, ctrl, a))
            return LoopCertificate(holds=chk.holds, margin=chk.margin, reason=reason, claim=claim,
                                   bound=chk.cert.bound, bound_name=chk.cert.bound_name, detail=chk,
                                   **head, **extra)
        if not isinstance(model, FlexibleLink):
            return refused(f"{kind} needs the study's flexible-link model, not a {type(model).__name__}")
        if lo == hi:
            return refused(f"{kind} is posed over an interval: give alpha = (lo, hi) with lo < hi")
        if kind in ("sampled_robust_stability", "sampled_truncation_robust_stability"):
            every = kind == "sampled_truncation_robust_stability"
            sc = (certify_sampled_truncation if every else certify_sampled_loop)(model, ctrl, study.simulation)
            margin = min((c.margin for c in sc.cells), default=math.nan) if sc.holds else math.nan
            rho = (f"; largest spectral radius at the cell centres {sc.max_spectral_radius:.6g} (float)"
                   if math.isfinite(sc.max_spectral_radius) else "")
            what = (f"on the FE link with every mode ({sc.tail.n_kept} kept exactly, "
                    f"{sc.tail.n_modes - sc.tail.n_kept} bounded)" if every and sc.tail else "(kept modes)")
            # a decay rate of 0 proves |z| < 1 only: no bound to print (not "0.0 decay_rate")
            rate = sc.decay_rate if sc.decay_rate > 0 else None
            return LoopCertificate(holds=sc.holds, margin=margin, reason=sc.reason, bound=rate,
                                   bound_name="decay_rate" if rate is not None else "", detail=sc,
                                   claim=(f"the sampled loop at {study.simulation.sample_rate_hz:g} Hz "
                                          f"(ZOH) {what} has every eigenvalue inside the unit circle for "
                                          f"every alpha ({sc.n_cells} cells){rho}"), **head)
        cfg = study.certificates
        sub = kind.removeprefix("truncation_")
        (tc,) = certify_truncation(model, ctrl, (sub,), eps=cfg.eps, qsr_nu=cfg.qsr_nu,
                                   theta_dot_region=cfg.theta_dot_region, solvers=solvers)
        chk = tc.checked
        reason = "" if tc.holds else tc.text.partition(" -- does not hold: ")[2] or tc.text
        return LoopCertificate(holds=tc.holds, margin=chk.margin if chk is not None else math.nan,
                               reason=reason, claim=tc.text, bound=tc.value,
                               bound_name=_TRUNCATION_BOUND[sub] if tc.value is not None else "",
                               detail=tc, **head)
    except _POSING_ERRORS as exc:
        return refused(f"could not be posed: {type(exc).__name__}: {exc}")


def certify(controller: Any, plant: Any = None, *, study: Study | Mapping | str | Path | None = None,
            alpha: tuple[float, float] | None = None, kinds: Sequence[str] = DEFAULT_KINDS,
            name: str | None = None, designs: Mapping | None = None,
            progress: bool | None = None) -> Certificates:
    """Certify a closed loop over an alpha interval.

    Sign convention: ``tau = K [theta_m - theta_d, theta_dot_m - theta_d_dot]``, the negative
    of python-control's ``u = K (r - y)`` (module docstring); when the loop is unstable with K
    and stable with -K, every failing certificate's reason starts with that.

    Parameters
    ----------
    controller : control.StateSpace, control.TransferFunction, str or controller
        A python-control LTI controller (continuous, or discrete with ``dt`` the sample
        period; one input theta_m - theta_d [rad], or two, [theta_m - theta_d, theta_dot_m -
        theta_d_dot], taken by name when named: :class:`design.lti.LTIController`), a label
        of the study's registry (``"corrected/hybrid"``) or a controller of the study. A tracking
        design (``baseline/*``, ``adaptive/*``) is certified on its LTI feedback, as the study's
        certificates stage does (:func:`design.registry.loop_of`): its reference feedforward is an
        exogenous torque.
    plant : Arm, FlexibleLink, LinearArm or None
        The arm: the study's model (default :func:`build_plant` of ``study``) or an
        alpha-family of your own (:class:`design.lti.LinearArm`; LMI kinds only).
    study : Study, dict, path or None
        Simulation (sample rate, derivative filter) and certificate settings (eps, nu of the
        QSR supply, the circle criterion's region); default the arm's own study
        (:attr:`Arm.study`), else the paper's. Given, it wins over the arm's.
    alpha : (lo, hi), optional
        The interval [s/rad]; default the plant's (its disturbance's alpha range).
    kinds : sequence of str
        Any of :data:`KINDS`.
    name : str, optional
        The controller's name in the table (LTI controllers).
    designs : mapping, optional
        The optimised designs' values, for ``optimised/*`` labels.
    progress : bool or None
        A progress bar over the kinds: None shows one in a terminal or notebook when the call
        lasts over 5 s (:func:`verify.common.progress.bar`).

    Returns
    -------
    Certificates
        One :class:`LoopCertificate` per kind, in order; ``.holds``, ``.to_pandas()``,
        ``print()``. A certificate that cannot be posed is one that does not hold, with the
        reason.

    Raises
    ------
    ValueError
        For an unknown kind, an empty or reversed interval, or a controller whose inputs
        are misnamed or whose ``dt`` is not the sample period.
    """
    model, st = _arm_and_study(plant, study)
    unknown = [k for k in kinds if k not in KINDS]
    if unknown:
        raise ValueError(f"unknown certificate kind(s) {unknown}; known: {', '.join(KINDS)}")
    ctrl = as_controller(controller, st, name=name, designs=designs)
    # a tracking design (baseline/*, adaptive/*) closes the loop through its LTI feedback alone,
    # as the stage certifies it; only the feedback has the exact one-sample map the sampled kinds need
    loop = registry.loop_of(ctrl)
    lo, hi = alpha if alpha is not None else (model.disturbance.alpha_min, model.disturbance.alpha_max)
    lo, hi = float(lo), float(hi)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
        raise ValueError(f"alpha interval must be finite with lo <= hi, got ({lo}, {hi})")
    model = with_interval(model, lo, hi)
    solvers = _solvers()
    out = []
    with bar(len(kinds), "certify", progress=progress, unit="kind") as pbar:
        for k in kinds:
            pbar.set_postfix_str(k)
            out.append(_certificate(k, model, loop, st, lo, hi, solvers, name=ctrl.name))
            pbar.update()
    hint = ""
    if isinstance(controller, (control.StateSpace, control.TransferFunction)) and not all(c.holds for c in out):
        hint = sign_hint(controller, model, st, np.linspace(lo, hi, SIGN_GRID), name=ctrl.name)
        if hint:
            out = [c if c.holds else dataclasses.replace(c, reason=f"{hint}. Details: {c.reason}")
                   for c in out]
    return Certificates(out, sign_hint=hint)


# --------------------------------------------------------------------------- simulation
def simulate(controller: Any, plant: FlexibleLink | None = None, *,
             study: Study | Mapping | str | Path | None = None,
             reference: str | Callable | np.ndarray = "sine", alphas: float | Iterable[float] = 0.0,
             horizon: float | None = None, noise: bool = False, seeds: Iterable[int] | None = None,
             x0: Any = None, record_every: int = 1, name: str | None = None,
             designs: Mapping | None = None, progress: bool | None = None) -> SimResult:
    """The nonlinear closed loop, one run per alpha (:func:`design.simulate.simulate`).

    Sign convention: ``tau = K [theta_m - theta_d, theta_dot_m - theta_d_dot]`` (module
    docstring). When a run diverges and the linearised loop is unstable with K but stable
    with -K, a :class:`SignConventionWarning` says so (also in ``SimResult.notes``).

    Parameters
    ----------
    controller : LTI system, label, controller or Policy
        As for :func:`certify`, or any object with the :class:`design.simulate.Policy`
        signature (``n_states``, ``initial_state(nb)``, ``policy(t, theta_m, theta_dot_m,
        ref, z) -> (tau, z_next)``, batched over runs).
    plant : Arm or FlexibleLink, optional
        Default :func:`build_plant` of ``study``.
    study : Study, dict, path or None
        Its ``simulation`` section: rate, horizon, noise, derivative filter; default the
        arm's own study, else the paper's. Given, it wins over the arm's.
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
    progress : bool or None
        A progress bar over the samples; None: shown (in a terminal) when the batch is
        estimated to take over 5 s.

    Returns
    -------
    SimResult
        ``time``, ``outputs``, ``inputs`` (python-control's names), ``to_pandas()`` (one row
        per run and sample), ``plot()``, ``step_info()``; ``error`` is theta_d - theta.

    Examples
    --------
    >>> import numpy as np, control
    >>> res = simulate(control.ss([], [], [], [[-1.0, -0.5]]), build_plant(n_modes=0),
    ...                reference=lambda t: 0.1 * np.sin(t), alphas=[0.0, 1.0], horizon=1.0)
    >>> res.theta.shape, bool(res.diverged.any())
    ((2, 1001), False)
    >>> list(res.to_pandas().columns[:4])
    ['run', 'alpha', 'time', 'theta']
    >>> res.outputs.shape, res.output_labels[:3]  # (outputs, runs, times), as TimeResponseData
    ((5, 2, 1001), ('e', 'tau', 'theta'))
    """
    model, st = _arm_and_study(plant, study)
    sim = st.simulation if horizon is None else dataclasses.replace(st.simulation, horizon_s=float(horizon))
    if isinstance(controller, (control.StateSpace, control.TransferFunction, str)):
        policy = as_controller(controller, st, name=name, designs=designs)
    elif isinstance(controller, Policy):
        policy = controller
    else:
        raise TypeError("controller must be an LTI system, a registry label or a Policy "
                        f"(n_states, initial_state(nb), __call__), got {type(controller).__name__}")
    a = np.atleast_1d(np.asarray(alphas, dtype=float))
    if progress is None:
        estimate = a.size * sim.horizon_s * sim.sample_rate_hz * _SECONDS_PER_STEP_AND_RUN
        progress = progress_mode() != "off" and estimate > AUTO_DELAY_S
    res = _simulate(model, policy, a, reference, sim, noise=noise,
                    seeds=None if seeds is None else np.asarray(list(seeds)), x0=x0,
                    record_every=record_every, progress=bool(progress))
    if res.diverged.any() and isinstance(controller, (control.StateSpace, control.TransferFunction)):
        d = model.disturbance
        runs = [float(x) for x in a if d.alpha_min <= x <= d.alpha_max] or [float(x) for x in a]
        hint = sign_hint(controller, model, st, runs, name=policy.name)
        if hint:
            warnings.warn(f"run(s) diverged: {hint}", SignConventionWarning, stacklevel=2)
            res = dataclasses.replace(res, notes=(*res.notes, hint))
    return res


# --------------------------------------------------------------------------- robustness margin
def robustness_margin(controller: Any, plant: FlexibleLink | None = None, *,
                      study: Study | Mapping | str | Path | None = None,
                      parameters: Sequence[str] | None = None, kind: str = "robust_stability",
                      max_scale: float = 4.0, tol: float = 0.02, n_grid: int | None = None,
                      n_scan: int = 64, name: str | None = None, designs: Mapping | None = None,
                      progress: bool | None = None) -> Margin:
    """How far all the chosen uncertain ranges can be scaled *jointly* with ``kind`` certified
    (MATLAB's ``robstab``), and the destabilising case when one is found.

    Every range is scaled by one k about its nominal value (k = 1: the study's ranges); at each k the
    certificate is posed over the whole scaled alpha interval (a proof) at a grid of the scaled plant
    box, and the loop's eigenvalues are scanned for a destabilising case (:mod:`verify.certify.margin`).
    A range reaching its physical bound stops the search (zeta at k = 1).

    Parameters
    ----------
    controller, plant, study, name, designs
        As for :func:`certify` (an explicit ``study`` wins over the arm's own).
    parameters : sequence of str, optional
        ``"alpha"`` (the disturbance's interval, about its centre) and fields of
        :class:`~design.params.PlantParams` with a range in ``study.montecarlo.uncertain``
        (a normal distribution: mean +- 3 std); default alpha and every such field. All are
        scaled together; pass one name for that parameter alone.
    kind : str
        The certificate (:data:`KINDS`; a plant parameter needs the study's model).
    max_scale, tol : float
        Largest scaling tried; the bisection stops when ``not_certified - lower <= tol``.
    n_grid, n_scan : int
        Levels per plant parameter of the certificate grid (full factorial; default None: 5 for
        one plant parameter, 3 for two, else the box's corners and centre); quasi-random points
        of the eigenvalue scan at each scaling (Sobol, seeded), besides the corners.
    progress : bool or None
        A progress bar over the bisection (None: in a terminal, when it lasts over 5 s).

    Returns
    -------
    Margin
        ``lower``, ``upper``, ``not_certified``, ``destabilising``, ``critical_frequency``;
        ``print()`` gives robstab's summary sentences, ``to_pandas()`` one row per parameter.

    Raises
    ------
    ValueError
        For an unknown kind, a parameter without a range, a bad argument, a grid over 512 points.

    Examples
    --------
    A PD with kd = 0.3 N m s/rad on the rigid link stays stable while the anti-damping c - b alpha
    stays below kd, i.e. down to alpha = (c - kd) / b = -1.4: the interval [-1, 1] scales by 1.4
    about its centre, where the poles reach the imaginary axis at sqrt(kp / J) = 0.926 rad/s.

    >>> import control
    >>> m = robustness_margin(control.ss([], [], [], [[-1.0, -0.3]]), build_plant(n_modes=0),
    ...                       study={"simulation": {"derivative_tau": 0.0}}, parameters=["alpha"],
    ...                       tol=0.01)
    >>> m.lower <= 1.4 <= m.upper <= m.lower + 0.01, round(m.critical_frequency, 3)
    (True, 0.926)
    >>> print(m)  # doctest: +ELLIPSIS
    robust_stability of 'lti' on rigid; uncertain, scaled jointly about their nominal values: alpha.
    The certificate holds for up to 139...% of the modeled uncertainty (scaling 1.39...).
    There is a destabilising case at 140...% of the modeled uncertainty: alpha = -1.4...; a pole
    reaches the imaginary axis at 0.9258 rad/s.
    Method: ...
    """
    model, st = _arm_and_study(plant, study)
    if kind not in KINDS:
        raise ValueError(f"unknown certificate kind {kind!r}; known: {', '.join(KINDS)}")
    check_arguments(max_scale, tol, n_grid, n_scan)
    ctrl = as_controller(controller, st, name=name, designs=designs)
    ranges = uncertain_ranges(model, st, parameters)

    def certify_at(m: Any, lo: float, hi: float) -> bool:
        return certify(ctrl, m, study=st, alpha=(lo, hi), kinds=(kind,), progress=False)[0].holds

    search = MarginSearch(model, ctrl, st, kind, ranges, n_grid, n_scan, certify_at)
    cap, limited_by = search_limit(getattr(model, "plant", None), search.plant_ranges, float(max_scale))
    lower, not_cert = bisect_margin(search, cap, float(tol), progress=progress)
    upper, point, freq = search.refine(float(tol) / 8)
    return Margin(kind, tuple(r.name for r in ranges), lower, upper, not_cert, ranges, point, freq,
                  limited_by, cap, search.method(), ctrl.name, _model_name(model))
