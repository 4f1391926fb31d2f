"""Stage ``certificates``: stability, gain and dissipativity certificates that are proofs.

What each row proves, by ``kind`` (:data:`verify.study.required.KINDS`):

* ``robust_stability`` / ``bounded_real`` / ``qsr_passivity`` / ``circle_sector``:
  LMIs on the continuous-time linearised loop (:func:`design.controllers.closed_loop_linear`:
  plant eq. 18 with the kept modes, the derivative filter, the controller's
  linearisation) over the whole interval alpha in [alpha_min, alpha_max] through its
  two vertices; ``rigid_robust_stability`` the same on the rigid link.
* ``truncation_*``: the same four for the FE link *with every omitted mode*
  (:mod:`verify.certify.truncation`): the kept loop closed through the residual's passivity
  port with the proven residual index (every FE mode enclosed). Continuous-time
  idealisations: the controller is its continuous linearisation.
* ``sampled_robust_stability``: the one-sample map of the loop the simulator runs
  (ZOH at ``simulation.sample_rate_hz``, the discrete derivative filter, the
  controller's exact one-sample map, :mod:`verify.certify.linearise`), covered in alpha cells
  with bounds proven in ball arithmetic (:mod:`verify.certify.sampled_certificate`).
* ``sampled_truncation_robust_stability``: the same sampled controller on the FE link
  with *every* mode: the modes up to twice the Nyquist frequency kept exactly, the rest
  bounded per cell by a small gain with proven constants (for :func:`full_set`).
* ``paper_eq26`` / ``paper_eq30``: the paper's own arguments, refuted.

Every LMI is solved by Clarabel (no second opinion: :mod:`verify.certify.lmi.solver` says
why) and re-checked in floats and in exact rational arithmetic (:mod:`verify.certify.exact`);
a row *holds* only if the exact check passes -- with every bound its text prints
substituted, rounded outward (:mod:`verify.certify.bounds`), so what is printed is what was
proved. Each reading's controllers are certified on that reading's plant: the paper
reading's undamped link (as printed), the corrected reading's link with the damping
assumption ``plant.zeta`` -- the ``model`` column names it. ``required`` marks
:func:`verify.study.required.required_set`. ``margin`` of a row that holds is a proved
lower bound (3 digits, rounded down) on the smallest eigenvalue of the matrices that
must be positive definite (every one of them minus ``margin`` I is exactly positive
definite); for sampled rows the smallest proved margin over the cells; empty for a
row that does not hold.

Outputs
-------
tables/certificates.csv
    :data:`verify.study.required.COLUMNS`: only what is reproducible -- what was proved,
    rounded outward, and why a row does not hold.
tables/proofs/<row id>.json
    Every holding row's proof (:mod:`verify.certify.proofs`): what the gate re-checks
    without a solver.
tables/sampled.csv
    ``controller, reading, alpha, growth_rate_1_s, continuous_abscissa_1_s``: the
    sampled loop's growth rate max ln|lambda(T)| f_s and the continuous-time
    spectral abscissa on a 201-point alpha grid (a diagnostic beside the proof).
tables/sampled_cells.csv
    The cells of every holding sampled-data certificate, by kind (ends, centre, radius;
    the spectral radius at the centre and delta rounded up to 10 digits, the proved
    margin; from the proof artefact).
tables/gain_bound.csv
    :mod:`verify.certify.gain_bound`.
tables/eq26.csv, figures/eq26.png
    The paper's eq. 26 curve along simulated runs, with its counter-example.
logs/certificates.log
    Solver diagnostics that depend on the BLAS kernel and the solver build (every
    solver's status and objective to full precision, float margins, the reasons
    with their numbers): not canonical, not in the stage's stamp.
"""

from __future__ import annotations

import contextvars
import math
import time
import warnings
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from design import interrupts, registry  # noqa: E402
from design.controllers import Controller, closed_loop_state_matrix  # noqa: E402
from design.params import Study  # noqa: E402
from design.plant import FlexibleLink  # noqa: E402
from design.simulate import simulate  # noqa: E402
from verify.certify import bounds, claims, lmi, proofs, refusal, rows, sampled_proof  # noqa: E402
from verify.certify.exact import CheckedCertificate, check_certificate  # noqa: E402
from verify.certify.gain_bound import gain_bound_table  # noqa: E402
from verify.certify.norms import sup_hinf_norm  # noqa: E402
from verify.certify.sampled import sampled_growth  # noqa: E402
from verify.certify.sampled_certificate import certify_sampled_loop, certify_sampled_truncation  # noqa: E402
from verify.certify.truncation import SECTOR_DIGITS  # noqa: E402
from verify.certify.truncation import certify as certify_truncation  # noqa: E402
from verify.pipeline.runner import StageContext  # noqa: E402
from verify.report.figstyle import FIGURE_WIDTH_IN, legible  # noqa: E402
from verify.study.metrics import substantiation_curve  # noqa: E402
from verify.study.required import COLUMNS, required_set  # noqa: E402

__all__ = ["COLUMNS", "CONTROLLERS", "FULL_SET", "SAMPLED_COLUMNS", "CELL_COLUMNS", "certificate_rows",
           "sampled_rows", "eq26_runs", "run", "LOG"]

#: Controllers of the paper's readings whose kept-mode and truncation certificates are posed
#: (robust stability for all); every tuned design of tables/design.json joins them (:func:`controllers`).
CONTROLLERS = ("paper/hybrid", "paper/hybrid_K2", "paper/smc", "paper/hinf",
               "corrected/hybrid", "corrected/smc", "corrected/hinf")
#: The full set (bounded-real, QSR, circle) is posed for these and for the recommended design.
FULL_SET = ("paper/hybrid", "corrected/hybrid")
#: The recommended design of the run in progress (tables/design.json), for the rows' required flag.
_RECOMMENDED: contextvars.ContextVar[str] = contextvars.ContextVar("recommended", default=registry.RECOMMENDED)


def controllers(designs: dict | None) -> tuple[str, ...]:
    """Every controller certified: :data:`CONTROLLERS`, the tuned designs and the recommended one,
    registry order."""
    # the recommended design always: without its design values its rows say so (and fail the gate)
    tuned = set((designs or {}).get("designs", {})) | {registry.recommended(designs)}
    return CONTROLLERS + tuple(k for k in registry.REGISTRY if k in tuned)


def full_set(designs: dict | None) -> tuple[str, ...]:
    """The controllers that get every certificate kind: :data:`FULL_SET` and the recommended design."""
    return FULL_SET + (registry.recommended(designs),)
EQ26_ALPHAS = (-1.0, 0.0, 1.0)
NORM_GRID = rows.NORM_GRID
#: Grid of the sampled-data diagnostic table.
SAMPLED_N_ALPHA = 201
#: Columns of tables/sampled.csv.
SAMPLED_COLUMNS = ["controller", "reading", "alpha", "growth_rate_1_s", "continuous_abscissa_1_s"]
CELL_COLUMNS = rows.CELL_COLUMNS
#: The stage's diagnostics log (relative to the report directory; not in the stamp).
LOG = "logs/certificates.log"
MARGIN_DIGITS = rows.MARGIN_DIGITS
CELL_DIGITS = rows.CELL_DIGITS

#: Short title of each kept-mode kind (the text of a row that does not hold).
TITLES = {"robust_stability": "robust stability for every alpha in the interval",
          "rigid_robust_stability": "robust stability for every alpha in the interval (rigid link)",
          "bounded_real": "bounded-real lemma w -> e",
          "qsr_passivity": "QSR dissipativity w -> theta_dot",
          "circle_sector": "circle criterion (regional)"}


@dataclass
class _Outcome:
    """What a certificate job found: a holding row's fields and proofs, or why not."""

    chk: CheckedCertificate | None
    reason: str = ""
    fields: dict = field(default_factory=dict)
    claimed: dict = field(default_factory=dict)
    log: list = field(default_factory=list)


def _is_required(kind: str, label: str) -> str:
    return "yes" if (kind, label) in required_set(_RECOMMENDED.get()) else "no"


def _opinions(c: lmi.Certificate) -> str:
    """Every solver's status and objective, to full precision (for the log)."""
    parts = [f"{s}: {st}" + (f" ({c.bound_name}={obj!r})" if obj is not None else "")
             for s, st, obj in c.opinions]
    return "; ".join(parts) or c.status


def _log_cert(name: str, chk: CheckedCertificate) -> list[str]:
    c = chk.cert
    return [f"  {name}: kind {c.kind}; {_opinions(c)}; recorded {c.solver} {c.status}, bound "
            f"{c.bound_name}={c.bound!r}; float margin {chk.margin!r}"
            + (f" ({chk.float_reason})" if chk.float_reason else "")
            + f"; exact {'pass' if chk.exact.passed else 'fail: ' + chk.exact.reason}"]


def _artefact(kind: str, label: str, mlabel: str, arange: str, fields: dict, margin: bounds.Printed,
              claimed: dict) -> bytes:
    reading, name = label.split("/", 1)
    return proofs.dumps({
        "format": proofs.FORMAT,
        "row": {"kind": kind, "reading": reading, "controller": name, "model": mlabel,
                "alpha_range": arange},
        "text": fields,
        "margin": proofs.q_text(margin.value),
        "proofs": {k: v if isinstance(v, dict) else v.proof for k, v in claimed.items()},
    })


def _holding_row(kind: str, label: str, mlabel: str, arange: str, text: str, margin: bounds.Printed,
                 n: int, *, solver: str, status: str, what: str = "matrices") -> dict:
    reading, name = label.split("/", 1)
    return {"kind": kind, "certificate": text, "model": mlabel, "controller": name,
            "reading": reading, "alpha_range": arange, "solver": solver, "solver_status": status,
            "margin": margin.text, "float_check": "pass", "exact_check": f"pass ({n} {what})",
            "holds": "yes", "required": _is_required(kind, label)}


def _failing_row(kind: str, title: str, label: str, mlabel: str, arange: str, reason: str,
                 chk: CheckedCertificate | None = None, *, solver: str = "n/a",
                 status: str | None = None) -> dict:
    """A row that does not hold; never an exception. Only reproducible words, no solver numbers."""
    reading, name = label.split("/", 1)
    if chk is not None:
        fc = "pass" if chk.float_passed else f"fail: {chk.float_reason}"
        ex = f"pass ({chk.exact.n_matrices} matrices)" if chk.exact.passed else f"fail: {chk.exact.reason}"
        status = chk.cert.status if status is None else status
        solver = chk.cert.solver
    else:
        fc = ex = "not run"
        status = status or f"not solved ({reason})"
    return {"kind": kind, "certificate": f"{title}{claims.NOT_HOLD}{reason}", "model": mlabel,
            "controller": name, "reading": reading, "alpha_range": arange, "solver": solver,
            "solver_status": status, "margin": "", "float_check": fc, "exact_check": ex,
            "holds": "no", "required": _is_required(kind, label)}


def _error_row(kind: str, title: str, model_label: str, label: str, exc: BaseException | str,
               alpha_range: str) -> dict:
    """A row for a certificate that could not even be posed (never an exception)."""
    msg = exc if isinstance(exc, str) else f"{type(exc).__name__}: {exc}"
    return _failing_row(kind, title, label, model_label, alpha_range, msg)


def _sup_norm(poly: lmi.Polytope, n: int = NORM_GRID) -> float:
    return sup_hinf_norm(poly.ss, np.linspace(poly.alpha_lo, poly.alpha_hi, n)).value


def _solvers() -> tuple[tuple[str, ...], str]:
    """Installed solvers of :data:`verify.certify.lmi.SOLVERS` in order, and a note on missing ones."""
    return rows.installed_solvers()


def model_label(model: FlexibleLink, tau_f: float, *, omitted: bool = False, sampled: str = "") -> str:
    """The ``model`` column (:func:`verify.certify.rows.model_label`)."""
    return rows.model_label(model, tau_f, omitted=omitted, sampled=sampled)


def _why(chk: CheckedCertificate, extra_fail: str = "") -> str:
    c = chk.cert
    return (extra_fail or c.reason or (f"solver status {c.status!r}" if not c.solver_ok else "")
            or (f"float check: {chk.float_reason}" if not chk.float_passed else "")
            or f"exact check: {chk.exact.reason}")


@dataclass
class _KeptJobs:
    """The jobs of one controller's kept-mode (or rigid) rows over [lo, hi] [s/rad]: one method
    per certificate kind, each -> _Outcome (:func:`_kept_jobs`)."""

    study: Study
    model: FlexibleLink
    ctrl_label: str
    ctrl: Controller
    solvers: Any
    lo: float
    hi: float

    @property
    def cfg(self):
        return self.study.certificates

    def poly(self, output: str) -> lmi.Polytope:
        return rows.kept_polytope(self.model, self.ctrl, self.lo, self.hi, output,
                                  name=f"{self.ctrl_label} w->{output}")

    @staticmethod
    def finish(chk, main: proofs.Claimed, fields: dict, log: list, **more) -> _Outcome:
        if not main.passed:
            return _Outcome(chk, main.reason, log=log + [f"  proof: {main.reason}"])
        log.append(f"  proved margin {main.margin.text}"
                   + (f", t {main.neg_margin.text}" if main.neg_margin is not None else ""))
        return _Outcome(chk, "", fields, {"main": main, **more}, log)

    def stability(self) -> _Outcome:
        rs = lmi.robust_stability(self.poly("e"), eps=self.cfg.eps, solvers=self.solvers)
        chk = check_certificate(rs)
        log = _log_cert("robust stability", chk)
        if not chk.holds:
            return _Outcome(chk, _why(chk), log=log)
        t = min(rs.bound, proofs.float_neg_margin(rs))
        main = proofs.prove_items([proofs.Item(rs, self.lo, self.hi)], margin=chk.margin, neg_margin=t,
                                  margin_digits=MARGIN_DIGITS)
        fields = {"which": claims.WHICH[rs.kind], "t": main.neg_margin.text if main.passed else ""}
        return self.finish(chk, main, fields, log)

    def bounded(self) -> _Outcome:
        pe = self.poly("e")
        norm = _sup_norm(pe)
        br = lmi.bounded_real(pe, eps=self.cfg.eps, solvers=self.solvers,
                              start=norm * 1.001 if math.isfinite(norm) else None)
        chk = check_certificate(br)
        log = _log_cert("bounded real", chk) + [f"  sup hinf_norm over {NORM_GRID} alphas {norm!r}"]
        if not chk.holds:
            return _Outcome(chk, _why(chk), log=log)
        gamma = bounds.up(br.bound, 8)
        main = proofs.prove_items([proofs.Item(br, self.lo, self.hi, {"gamma": gamma.value})],
                                  margin=chk.margin, margin_digits=MARGIN_DIGITS)
        # the grid's sup is a float estimate from below of the norm: printed rounded down
        fields = {"gamma": gamma.text, "n_grid": str(NORM_GRID), "norm": bounds.down(norm, 8).text}
        return self.finish(chk, main, fields, log)

    def passivity(self) -> _Outcome:
        qs = lmi.passivity_indices(self.poly("theta_dot"), nu=self.cfg.qsr_nu, eps=self.cfg.eps, solvers=self.solvers)
        rho = qs.bound
        fail = "" if (rho is not None and rho > 0) else \
            f"rho > 0 not certified (best certified rho = {bounds.down(rho).text})"
        chk = check_certificate(qs)
        log = _log_cert("QSR", chk)
        if fail or not chk.holds:
            return _Outcome(chk, _why(chk, fail), log=log)
        rp = bounds.down(rho)
        main = proofs.prove_items([proofs.Item(qs, self.lo, self.hi, {"rho": rp.value})], margin=chk.margin,
                                  margin_digits=MARGIN_DIGITS)
        fields = {"rho": rp.text, "nu": f"{self.cfg.qsr_nu:.6g}",
                  "gain": bounds.qsr_l2_gain(rp.value, Fraction(self.cfg.qsr_nu)).text}
        return self.finish(chk, main, fields, log)

    def sector(self) -> _Outcome:
        pv = self.poly("theta_dot")
        r = self.cfg.theta_dot_region
        sec = rows.circle_sector(self.study)
        sc = lmi.sector_certificate(pv, sec.k1, sec.k2, eps=self.cfg.eps, solvers=self.solvers)
        chk = check_certificate(sc)
        log = _log_cert("sector", chk) + [f"  posed sector [{sec.k1!r}, {sec.k2!r}]"]
        if not chk.holds:
            return _Outcome(chk, _why(chk), log=log)
        P = np.asarray(sc.variables["P"])
        lvl = bounds.down(lmi.invariant_level(P, pv.C @ pv.T, r))
        for digits in SECTOR_DIGITS:  # the proof substitutes the printed (wider) sector
            sec = lmi.printed_sector(sec.k1, sec.k2, digits)
            main = proofs.prove_items([proofs.Item(sc, self.lo, self.hi, sec.printed_exact)], margin=chk.margin,
                                      margin_digits=MARGIN_DIGITS,
                                      level={"value": lvl, "r": r, "residual_sum": None})
            if main.passed:
                break
        ms = lmi.max_symmetric_sector(pv, eps=self.cfg.eps, solvers=self.solvers)
        mchk = check_certificate(ms)
        log += _log_cert("largest symmetric sector", mchk)
        kappa, more = "nan", {}
        if mchk.holds and ms.bound is not None and ms.bound > 0:
            kp = bounds.down(math.sqrt(ms.bound))
            sub = ({"q": kp.value ** 2} if ms.kind == "sector_q"
                   else {"k1k2": -kp.value ** 2, "k1pk2": Fraction(0)})
            kc = proofs.prove_items([proofs.Item(ms, self.lo, self.hi, sub)])
            if kc.passed:  # printed only when proved
                kappa, more = kp.text, {"kappa": kc}
            else:
                log.append(f"  kappa not proved: {kc.reason}")
        fields = {"r": f"{r:.6g}", "k1": sec.k1_printed.text, "k2": sec.k2_printed.text,
                  "level": lvl.text, "kappa": kappa}
        return self.finish(chk, main, fields, log, **more)


def _kept_jobs(study: Study, model: FlexibleLink, ctrl_label: str, ctrl: Controller, solvers,
               lo: float | None = None, hi: float | None = None):
    """The jobs of one controller's kept-mode (or rigid) rows: kind -> callable -> _Outcome
    (over [lo, hi], default the study's interval)."""
    d = study.disturbance
    jobs = _KeptJobs(study, model, ctrl_label, ctrl, solvers, d.alpha_min if lo is None else lo,
                     d.alpha_max if hi is None else hi)
    return {"robust_stability": jobs.stability, "bounded_real": jobs.bounded, "qsr_passivity": jobs.passivity,
            "circle_sector": jobs.sector}


def _kept_mode_rows(study: Study, model: FlexibleLink, mlabel: str, ctrl_label: str,
                    ctrl: Controller, full: bool, rigid: bool = False, *, out: dict | None = None,
                    log: list | None = None) -> list[dict]:
    """Rows of one controller on one model; artefacts go to ``out`` and diagnostics to ``log``."""
    out = {} if out is None else out
    log = [] if log is None else log
    rng = rows.alpha_range(study)
    solvers, note = _solvers()
    jobs = _kept_jobs(study, model, ctrl_label, ctrl, solvers)
    kinds = ["robust_stability"] + (["bounded_real", "qsr_passivity", "circle_sector"] if full else [])
    result = []
    for k in kinds:
        kind = "rigid_robust_stability" if rigid else k
        reading, name = ctrl_label.split("/", 1)
        log.append(f"[{rows.row_id(kind, reading, name)}]" + (f" ({note})" if note else ""))
        try:
            oc = jobs[k]()
        except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError) as exc:
            interrupts.raise_if_signalled()  # a signal a library turned into an error
            log.append(f"  not posed: {type(exc).__name__}: {exc}")
            result.append(_error_row(kind, TITLES[kind], mlabel, ctrl_label, exc, rng))
            continue
        log += oc.log
        if oc.reason:
            d = study.disturbance

            def alone(a: float, k=k) -> tuple[bool, str]:
                o = _kept_jobs(study, model, ctrl_label, ctrl, solvers, a, a)[k]()
                return not o.reason, o.reason

            why = refusal.explain(oc.reason, lo=d.alpha_min, hi=d.alpha_max, holds_at=alone,
                                  A_of=lambda a: closed_loop_state_matrix(model, ctrl, a))
            log.append(f"  refused: {why}")
            result.append(_failing_row(kind, TITLES[kind], ctrl_label, mlabel, rng, why, oc.chk))
            continue
        main = oc.claimed["main"]
        text = claims.render(kind, oc.fields)
        result.append(_holding_row(kind, ctrl_label, mlabel, rng, text, main.margin, main.n_matrices,
                                   solver=oc.chk.cert.solver, status=oc.chk.cert.status))
        out[rows.proof_path(kind, reading, name)] = _artefact(kind, ctrl_label, mlabel, rng, oc.fields,
                                                              main.margin, oc.claimed)
    return result


def _truncation_rows(study: Study, model: FlexibleLink, label: str, ctrl: Controller,
                     full: bool, *, out: dict, log: list) -> list[dict]:
    cfg = study.certificates
    kinds = ("robust_stability", "bounded_real", "qsr_passivity", "circle_sector") if full \
        else ("robust_stability",)
    solvers, note = _solvers()
    mlabel = rows.model_label(model, ctrl.derivative_tau, omitted=True)
    rng = rows.alpha_range(study)
    reading, name = label.split("/", 1)
    result = []
    for tc in certify_truncation(model, ctrl, kinds, eps=cfg.eps, qsr_nu=cfg.qsr_nu,
                                 sector=rows.circle_sector(study),
                                 theta_dot_region=cfg.theta_dot_region, solvers=solvers):
        kind = f"truncation_{tc.kind}"
        log.append(f"[{rows.row_id(kind, reading, name)}]" + (f" ({note})" if note else ""))
        for i, p in enumerate(tc.pieces):
            log += _log_cert(f"piece {i + 1} [{p.lo:g}, {p.hi:g}]", p.checked)
        title, _, why = tc.text.partition(claims.NOT_HOLD)
        if not tc.holds:
            log.append(f"  does not hold: {why}")
            if tc.checked is None:
                result.append(_error_row(kind, title, mlabel, label, why, rng))
            else:
                result.append(_failing_row(kind, title, label, mlabel, rng, why, tc.checked))
            continue
        main = tc.proofs["main"]
        log.append(f"  proved margin {main.margin.text}")
        result.append(_holding_row(kind, label, mlabel, rng, tc.text, main.margin, main.n_matrices,
                                   solver=tc.checked.cert.solver, status=tc.checked.cert.status))
        out[rows.proof_path(kind, reading, name)] = _artefact(kind, label, mlabel, rng, tc.fields,
                                                              main.margin, tc.proofs)
    return result


def certificate_rows(study: Study, designs: dict | None = None, *, progress: bool = False,
                     out: dict | None = None, log: list | None = None) -> list[dict]:
    """Every LMI row: kept modes, rigid link, and kept + omitted modes.

    ``designs``: the optimised designs' values (``tables/design.json``). Proof
    artefacts of the holding rows are added to ``out`` (path -> bytes), diagnostics
    to ``log`` (lines).
    """
    out = {} if out is None else out
    log = [] if log is None else log
    result = []
    tau_f = study.simulation.derivative_tau
    rng = rows.alpha_range(study)
    token = _RECOMMENDED.set(registry.recommended(designs))
    full_labels = full_set(designs)
    for label in controllers(designs):
        full = label in full_labels
        flex = registry.model_for(study, label)
        rigid = registry.model_for(study, label, n_modes=0)
        t0 = time.perf_counter()
        try:
            ctrl = registry.build(study, label, designs)
        except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError) as exc:
            interrupts.raise_if_signalled()  # a signal a library turned into an error
            kinds = (["robust_stability", "bounded_real", "qsr_passivity", "circle_sector"] if full
                     else ["robust_stability"])
            for k in kinds:
                result.append(_error_row(k, f"{k}: the controller could not be built",
                                         rows.model_label(flex, tau_f), label, exc, rng))
                result.append(_error_row(f"truncation_{k}", f"truncation_{k}: the controller could not "
                                         "be built", rows.model_label(flex, tau_f, omitted=True), label,
                                         exc, rng))
            continue
        result += _kept_mode_rows(study, flex, rows.model_label(flex, tau_f), label, ctrl, full,
                                  out=out, log=log)
        if full:
            result += _kept_mode_rows(study, rigid, rows.model_label(rigid, tau_f), label, ctrl, False,
                                      rigid=True, out=out, log=log)
        result += _truncation_rows(study, flex, label, ctrl, full, out=out, log=log)
        if progress:
            print(f"  certificates {label}: {time.perf_counter() - t0:.1f} s", flush=True)
    _RECOMMENDED.reset(token)
    return result


def _sampled_row(kind: str, study: Study, label: str, model: FlexibleLink, ctrl, *, out: dict,
                 log: list, cells: list) -> dict:
    """One sampled-data row (either kind): the covering, its proof artefact and cells, or why not."""
    sim = study.simulation
    reading, name = label.split("/", 1)
    rng = rows.alpha_range(study)
    mlabel = rows.row_model_label(study, kind, label, model)
    title = SAMPLED_TITLES[kind].format(fs=f"{sim.sample_rate_hz:g}")
    log.append(f"[{rows.row_id(kind, reading, name)}]")
    t0 = time.perf_counter()
    try:
        sc = (certify_sampled_loop(model, ctrl, sim) if kind == "sampled_robust_stability"
              else certify_sampled_truncation(model, ctrl, sim))
    except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError) as exc:
        interrupts.raise_if_signalled()  # a signal a library turned into an error
        log.append(f"  not posed: {type(exc).__name__}: {exc}")
        return _error_row(kind, title, mlabel, label, exc, rng)
    log.append(f"  {sc.n_cells} cells in {time.perf_counter() - t0:.1f} s; controller map: {sc.source}; "
               f"plant: {sc.plant}")
    solver = "discrete Lyapunov (scipy) per cell, ball arithmetic (arb)"
    if sc.holds:
        Sx = getattr(sc, "plant_coords", None)
        proof, margin = sampled_proof.proof_of(sc, Sx)
        for k, c in enumerate(sc.cells):
            log.append(f"  cell {k} [{c.lo!r}, {c.hi!r}]: spectral radius {c.spectral_radius!r}, delta "
                       f"{c.delta!r}, proved margin {c.margin!r}")
        fields = sampled_proof.fields_of(kind, sc, sim.sample_rate_hz, proof["cells"], model)
        out[rows.proof_path(kind, reading, name)] = _artefact(kind, label, mlabel, rng, fields, margin,
                                                              {"main": proof})
        cells.append(rows.cell_table(name, reading, proof["cells"], kind))
        return _holding_row(kind, label, mlabel, rng, claims.render(kind, fields), margin, sc.n_cells,
                            solver=solver, status="n/a", what="cells")
    why = sc.reason
    n_ok = sum(c.exact == "pass" for c in sc.cells)
    log.append(f"  does not hold: {why} ({n_ok} of {sc.n_cells} cells passed)")
    row = _failing_row(kind, title, label, mlabel, rng, why, solver=solver, status="n/a")
    row["float_check"] = "fail"
    row["exact_check"] = (f"fail ({n_ok} of {sc.n_cells} cells passed before: {why})" if sc.cells
                          else f"fail: {why}")
    return row


#: The title of a sampled row that does not hold.
SAMPLED_TITLES = {
    "sampled_robust_stability": ("sampled-data robust stability at {fs} Hz (ZOH, discrete derivative "
                                 "filter, the controller's exact one-sample map, kept modes) for every "
                                 "alpha in the interval"),
    "sampled_truncation_robust_stability": ("sampled-data robust stability at {fs} Hz on the FE link with "
                                            "every mode (ZOH, discrete derivative filter, the controller's "
                                            "exact one-sample map) for every alpha in the interval"),
}


def sampled_rows(study: Study, designs: dict | None = None, *, progress: bool = False,
                 out: dict | None = None, log: list | None = None
                 ) -> tuple[list[dict], pd.DataFrame, pd.DataFrame]:
    """Sampled-data certificate rows, the diagnostic grid table and the cells table.

    ``sampled_robust_stability`` for every controller of :data:`CONTROLLERS`,
    ``sampled_truncation_robust_stability`` (every mode of the FE link) for :func:`full_set`.
    """
    out = {} if out is None else out
    log = [] if log is None else log
    d, sim = study.disturbance, study.simulation
    grid = np.linspace(d.alpha_min, d.alpha_max, SAMPLED_N_ALPHA)
    rng = rows.alpha_range(study)
    result, tables, cells = [], [], []
    token = _RECOMMENDED.set(registry.recommended(designs))
    every_mode = full_set(designs)
    for label in controllers(designs):
        reading, name = label.split("/", 1)
        model = registry.model_for(study, label)
        growth = ct = np.full(grid.size, np.nan)
        t0 = time.perf_counter()
        kinds = ["sampled_robust_stability"] + (["sampled_truncation_robust_stability"]
                                                if label in every_mode else [])
        try:
            # a tracking design's loop is its LTI feedback: its feedforward (midrange, or with the
            # estimate alpha_hat, projected onto the interval) is an exogenous, bounded torque
            ctrl = registry.build_loop(study, label, designs)
            growth = np.round(sampled_growth(model, ctrl, grid, sim), 10)
            ct = np.round([float(np.max(np.linalg.eigvals(closed_loop_state_matrix(model, ctrl, a)).real))
                           for a in grid], 10)
        except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError) as exc:
            interrupts.raise_if_signalled()  # a signal a library turned into an error
            for kind in kinds:
                log.append(f"[{rows.row_id(kind, reading, name)}]")
                log.append(f"  not posed: {type(exc).__name__}: {exc}")
                result.append(_error_row(kind, SAMPLED_TITLES[kind].format(fs=f"{sim.sample_rate_hz:g}"),
                                         rows.row_model_label(study, kind, label, model), label, exc, rng))
        else:
            for kind in kinds:
                result.append(_sampled_row(kind, study, label, model, ctrl, out=out, log=log, cells=cells))
        tables.append(pd.DataFrame({"controller": name, "reading": reading, "alpha": grid,
                                    "growth_rate_1_s": growth, "continuous_abscissa_1_s": ct}))
        if progress:
            print(f"  sampled-data {label}: {time.perf_counter() - t0:.1f} s", flush=True)
    cell_df = (pd.concat(cells, ignore_index=True) if cells else pd.DataFrame(columns=CELL_COLUMNS))
    _RECOMMENDED.reset(token)
    return (result, pd.concat(tables, ignore_index=True)[SAMPLED_COLUMNS], cell_df[CELL_COLUMNS])


def eq26_runs(study: Study) -> tuple[pd.DataFrame, dict]:
    """The paper's eq. 26 (M = 1) along simulated runs of the paper hybrid controller."""
    flex = registry.model_for(study, "paper/hybrid")
    ctrl = registry.build(study, "paper/hybrid")
    rows, curves = [], {}
    for ref in ("sine", "square"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            res = simulate(flex, ctrl, np.asarray(EQ26_ALPHAS), ref, study.simulation)
        for i, a in enumerate(EQ26_ALPHAS):
            ok = np.isfinite(res.theta[i]) & np.isfinite(res.tau[i])
            t, th, tau = res.t[ok], res.theta[i][ok], res.tau[i][ok]
            td = res.theta_dot[i][ok] if res.theta_dot is not None else np.full(t.shape, np.nan)
            cur = substantiation_curve(t, th, tau, M=1.0)
            div = bool(res.diverged[i])
            positive = bool(np.all(cur[1:] > 0))
            rows.append({
                "reading": "paper", "controller": "hybrid", "K": ctrl.params.K_hinf,
                "reference": ref, "alpha": a, "diverged": div,
                "t_diverged": float(res.t_diverged[i]) if div else math.nan,
                "t_end": float(t[-1]), "eq26_min": float(np.min(cur[1:])),
                "eq26_end": float(cur[-1]), "max_abs_theta": float(np.max(np.abs(th))),
                "max_abs_theta_dot": float(np.max(np.abs(td))),
                "eq26_positive": positive, "counter_example": div and positive,
            })
            curves[(ref, a)] = (t, cur, th, td)
    return pd.DataFrame(rows), curves


@legible
def _eq26_figure(df: pd.DataFrame, curves: dict):
    """Left: eq. 26 along every run; right: the counter-example, each quantity on its own axis."""
    fig = plt.figure(figsize=(FIGURE_WIDTH_IN, 6.4))
    grid = fig.add_gridspec(2, 2)
    left = fig.add_subplot(grid[:, 0])
    for (ref, a), (t, cur, _, _) in curves.items():
        left.plot(t, cur, label=f"{ref}, α = {a:g}")
    left.set_xlabel("t [s]")
    left.set_ylabel("eq. 26 value [mixed units: rad² s + N² m² s − rad²]")
    left.set_yscale("symlog", linthresh=1e-3)
    left.set_title("paper hybrid: eq. 26 along the runs\n(symmetric log, linear within ±1e-3)")
    left.legend()
    ce = df[df["counter_example"]]
    top, bottom = fig.add_subplot(grid[0, 1]), fig.add_subplot(grid[1, 1])
    if len(ce):
        r = ce.iloc[0]
        t, cur, th, td = curves[(r["reference"], r["alpha"])]
        top.semilogy(t, np.abs(th), color="tab:blue", label="|θ| [rad]")
        rate = top.twinx()
        rate.semilogy(t, np.abs(td), color="tab:orange", label="|θ̇| [rad/s]")
        top.set_ylabel("|θ| [rad]", color="tab:blue")
        rate.set_ylabel("|θ̇| [rad/s]", color="tab:orange")
        rate.grid(False)
        bottom.plot(t, cur, color="k", label="eq. 26 value")
        bottom.set_yscale("symlog", linthresh=1e-3)
        bottom.set_ylabel("eq. 26 value [mixed units]")
        bottom.set_xlabel("t [s]")
        for ax in (top, bottom):
            ax.axvline(r["t_diverged"], color="tab:red", ls="--", lw=1.0)
        bottom.text(r["t_diverged"], 0.5, " diverges", color="tab:red", transform=bottom.get_xaxis_transform())
        top.set_title(f"counter-example: paper hybrid, {r['reference']}, α = {r['alpha']:g}:\n"
                      f"the run diverges at {r['t_diverged']:.3g} s, the curve stays ≥ {r['eq26_min']:.3g}")
    else:
        top.text(0.5, 0.5, "no diverging run with a positive curve", ha="center", transform=top.transAxes)
        bottom.set_visible(False)
    fig.tight_layout()
    return fig


def _paper_rows(study: Study, eq26: pd.DataFrame) -> list[dict]:
    rng = rows.alpha_range(study)
    ce = eq26[eq26["counter_example"]]
    if len(ce):
        r = ce.iloc[0]
        why = (f"supply ||theta||^2 + ||tau||^2 >= 0 whatever the system does; the paper hybrid "
               f"run ({r['reference']}, alpha = {r['alpha']:g}) diverges at t = {r['t_diverged']:.4g} s "
               f"while the curve stays >= {r['eq26_min']:.4g}")
        margin = f"{float(r['eq26_min']):.10g}"
    else:
        why = "supply ||theta||^2 + ||tau||^2 >= 0 whatever the system does (no counter-example run found)"
        margin = ""
    na = "n/a: not an LMI"
    return [
        {"kind": "paper_eq26",
         "certificate": f"paper eq. 23-26 dissipativity with supply eq. 24, M = 1{claims.NOT_HOLD}{why}",
         "model": rows.model_label(registry.model_for(study, "paper/hybrid"), study.simulation.derivative_tau),
         "controller": "hybrid",
         "reading": "paper", "alpha_range": rng, "solver": "n/a", "solver_status": "n/a",
         "margin": margin, "float_check": na, "exact_check": na, "holds": "no", "required": "no"},
        {"kind": "paper_eq30", "certificate": "paper eq. 19/30 gain bound ||K|| <= 0.22 -- does not hold: the plant "
                        "s/(s^2 + 0.2 alpha - 0.02) is never asymptotically stable, its H-inf norm "
                        "is infinite and eq. 30 gives K <= 0 (see gain_bound.csv)",
         "model": "eq. 30 plant", "controller": "hinf", "reading": "paper", "alpha_range": rng,
         "solver": "n/a", "solver_status": "n/a", "margin": "0.22", "float_check": na,
         "exact_check": na, "holds": "no", "required": "no"},
    ]


def run(ctx: StageContext) -> dict:
    """Stage entry point."""
    study = ctx.study
    t0 = time.perf_counter()
    designs = ctx.json("tables/design.json")
    artefacts: dict = {}
    log: list[str] = ["# certificates stage: solver diagnostics (not canonical: they depend on the BLAS",
                      "# kernel and the solver build; the tables and tables/proofs/ hold what was proved)"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # cvxpy "solution may be inaccurate"
        certs = certificate_rows(study, designs, progress=ctx.progress, out=artefacts, log=log)
    srows, sampled, cells = sampled_rows(study, designs, progress=ctx.progress, out=artefacts, log=log)
    certs += srows
    eq26, curves = eq26_runs(study)
    certs += _paper_rows(study, eq26)
    table = pd.DataFrame(certs, columns=COLUMNS).astype({"margin": str})
    gb = gain_bound_table(study, grid=np.linspace(study.disturbance.alpha_min,
                                                  study.disturbance.alpha_max, NORM_GRID))
    if ctx.progress:
        print(f"  certificates stage: {time.perf_counter() - t0:.1f} s", flush=True)
    return {
        "tables/certificates.csv": table,
        "tables/gain_bound.csv": gb,
        "tables/eq26.csv": eq26,
        "tables/sampled.csv": sampled,
        "tables/sampled_cells.csv": cells,
        "figures/eq26.png": _eq26_figure(eq26, curves),
        **artefacts,
        LOG: "\n".join(log) + "\n",
    }
