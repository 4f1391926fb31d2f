"""The rows of ``tables/certificates.csv``: identity, the model each is posed on, its system data.

One definition for the certificates stage, which poses and proves the rows, and
for the gate (:mod:`verify.pipeline.gate`), which re-derives from the study what each row
is about and compares it with the row's proof artefact (:mod:`verify.certify.proofs`).
"""

from __future__ import annotations

import pandas as pd

from design import registry
from design.controllers import Controller, closed_loop_linear
from design.params import Study
from design.plant import FlexibleLink
from design.readings import damping_label
from verify.certify import bounds, lmi, proofs

__all__ = ["PROOF_DIR", "KEPT_OUTPUT", "NORM_GRID", "row_id", "proof_path", "model_label",
           "alpha_range", "row_model", "row_model_label", "kept_polytope", "circle_sector", "sampled_label",
           "every_mode_label",
           "CELL_COLUMNS", "MARGIN_DIGITS", "CELL_DIGITS", "cell_table"]

#: Where the proof artefacts live, relative to the report directory.
PROOF_DIR = "tables/proofs"
#: Output of the w -> y channel of each kept-mode kind (the input is always w).
KEPT_OUTPUT = {"robust_stability": "e", "rigid_robust_stability": "e", "bounded_real": "e",
               "qsr_passivity": "theta_dot", "circle_sector": "theta_dot"}
#: alphas of the hinf_norm grid beside the bounded-real certificate.
NORM_GRID = 201
#: Columns of tables/sampled_cells.csv.
CELL_COLUMNS = ["kind", "controller", "reading", "cell", "alpha_lo", "alpha_hi", "alpha", "radius",
                "spectral_radius", "delta", "margin", "exact_check"]
#: Digits of the printed margins (rounded down) and of the cells' spectral radius and delta (up).
MARGIN_DIGITS = 3
CELL_DIGITS = 10


def row_id(kind: str, reading: str, controller: str) -> str:
    """Stable identifier of a row: ``"<reading>-<controller>-<kind>"`` (a file name)."""
    for part in (kind, reading, controller):
        if not part or "/" in part or part.startswith("."):
            raise ValueError(f"not a row name part: {part!r}")
    return f"{reading}-{controller}-{kind}"


def proof_path(kind: str, reading: str, controller: str) -> str:
    """``tables/proofs/<row id>.json``."""
    return f"{PROOF_DIR}/{row_id(kind, reading, controller)}.json"


def model_label(model: FlexibleLink, tau_f: float, *, omitted: bool = False, sampled: str = "") -> str:
    """The ``model`` column: kept modes, basis, damping assumption, filter (and what else)."""
    if model.n_modes == 0:
        return f"rigid, tau_f={tau_f:g}"
    txt = f"flexible N={model.n_modes} ({model.basis}), {damping_label(model.plant)}, tau_f={tau_f:g}"
    if omitted:
        txt += ", + every omitted mode"
    if sampled:
        txt += f", {sampled}"
    return txt


def sampled_label(study: Study) -> str:
    """The sampled part of a sampled row's model label (``"ZOH 1000 Hz"``)."""
    return f"ZOH {study.simulation.sample_rate_hz:g} Hz"


def alpha_range(study: Study) -> str:
    """``"[alpha_min, alpha_max]"`` as the ``alpha_range`` column prints it."""
    d = study.disturbance
    return f"[{d.alpha_min:g}, {d.alpha_max:g}]"


def row_model(study: Study, kind: str, label: str) -> FlexibleLink:
    """The model a row of ``kind`` about controller ``label`` is posed on."""
    if kind == "rigid_robust_stability":
        return registry.model_for(study, label, n_modes=0)
    return registry.model_for(study, label)


def row_model_label(study: Study, kind: str, label: str, model: FlexibleLink | None = None) -> str:
    """The ``model`` column of the row (``kind``, ``label``)."""
    model = model if model is not None else row_model(study, kind, label)
    tau_f = study.simulation.derivative_tau
    if kind.startswith("truncation_"):
        return model_label(model, tau_f, omitted=True)
    if kind == "sampled_truncation_robust_stability":
        return every_mode_label(study, model, tau_f)
    if kind.startswith("sampled_"):
        return model_label(model, tau_f, sampled=sampled_label(study))
    return model_label(model, tau_f)


def every_mode_label(study: Study, model: FlexibleLink, tau_f: float) -> str:
    """The ``model`` column of the every-mode sampled row: the FE link, its kept and bounded modes."""
    from verify.certify.fe_modes import fe_modes
    from verify.certify.sampled_certificate import kept_modes_for

    n_fe = 2 * model.n_elements
    try:
        K = kept_modes_for(fe_modes(model.plant, model.n_elements), study.simulation.sample_rate_hz,
                           model.n_modes)
        kept = f"modes 1..{K} kept exactly, {n_fe - K} bounded"
    except ArithmeticError:
        kept = "modes not enclosed"
    return (f"FE link {model.n_elements} elements, every mode ({kept}), {damping_label(model.plant)}, "
            f"tau_f={tau_f:g}, {sampled_label(study)}")


def installed_solvers() -> tuple[tuple[str, ...], str]:
    """Installed solvers of :data:`verify.certify.lmi.SOLVERS` in order, and a note on missing ones."""
    import cvxpy as cp

    have = set(cp.installed_solvers())
    if lmi.SOLVERS[0] not in have:
        return lmi.SOLVERS, ""
    missing = [s for s in lmi.SOLVERS[1:] if s not in have]
    return (tuple(s for s in lmi.SOLVERS if s in have),
            "; ".join(f"solver {s}: not installed" for s in missing))


def kept_polytope(model: FlexibleLink, ctrl: Controller, lo: float, hi: float, output: str,
                  name: str = "") -> lmi.Polytope:
    """The linearised closed loop w -> ``output`` over [lo, hi] (:func:`closed_loop_linear`)."""
    return lmi.polytope_from_function(lambda a: closed_loop_linear(model, ctrl, a), lo, hi,
                                      inputs="w", outputs=output, name=name)


def circle_sector(study: Study, digits: int = 6) -> lmi.Sector:
    """The exponential term's sector on |theta_dot| <= ``certificates.theta_dot_region``.

    Posed on :func:`verify.certify.lmi.exp_term_sector`'s rigorous float ends, printed rounded
    outward to ``digits`` (:func:`verify.certify.lmi.printed_sector`).
    """
    d = study.disturbance
    k1, k2 = lmi.exp_term_sector(d.b, study.certificates.theta_dot_region, d.alpha_min, d.alpha_max)
    return lmi.printed_sector(k1, k2, digits)


def _f(s: str):
    return proofs.fraction(proofs.q_value(s))


def cell_table(name: str, reading: str, cells: list[dict], kind: str = "sampled_robust_stability"
               ) -> pd.DataFrame:
    """The rows of ``tables/sampled_cells.csv`` of one certificate, from its artefact's cells.

    Ends, centre and radius as the floats they are; the spectral radius at the centre
    and delta rounded up, the proved margin down (:data:`CELL_DIGITS`, :data:`MARGIN_DIGITS`).
    """
    out = []
    for k, c in enumerate(cells):
        out.append({"kind": kind, "controller": name, "reading": reading, "cell": k,
                    "alpha_lo": float(_f(c["lo"])), "alpha_hi": float(_f(c["hi"])),
                    "alpha": float(_f(c["alpha"])), "radius": float(_f(c["radius"])),
                    "spectral_radius": bounds.up(_f(c["spectral_radius"]), CELL_DIGITS).text,
                    "delta": bounds.up(_f(c["delta"]), CELL_DIGITS).text,
                    "margin": bounds.down(_f(c["margin"]), MARGIN_DIGITS).text,
                    "exact_check": "pass"})
    return pd.DataFrame(out, columns=CELL_COLUMNS)
