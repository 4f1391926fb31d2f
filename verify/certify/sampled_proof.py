"""The proof artefacts of the sampled-data certificates: written from a covering, re-derived by the gate.

A sampled proof (``"type": "cells"``, :mod:`verify.certify.proofs`) lists the cells of
:func:`verify.certify.sampled_certificate.cover`. Each cell holds, as exact rationals: its ends
``lo, hi`` and centre and radius, the coordinates ``S`` (floats, exactly), the scale of the
curvature bound's coordinates, the Lyapunov matrix ``P``, the rounded map ``T`` (= T_q),
``delta``, ``rho2`` and the proved ``margin``; the every-mode certificate adds per cell the
tail's ``lam_max, b, c, d`` and, once, the tail's facts.

Two checks, neither trusting a float:

* study-free (:func:`verify.certify.proofs.check_cells`): each cell's exact inequality at its
  margin, ``P < lam_max I`` and the small-gain condition, in rationals;
* about the study (:func:`recheck`, the gate): the cells cover the interval; the loop is
  rebuilt from the study (its model, the controller's exact one-sample map), and each
  cell's hypothesis is re-derived in ball arithmetic with the artefact's own coordinates:
  ``max_end ||T_end - T~(end)||_F + L2 (hi - lo)^2 / 8 (+ the tail's share) <= delta`` and the tail's
  constants ``<=`` the artefact's, the tail facts of the rebuilt FE link inside the
  artefact's (exact comparisons of rationals: no tolerance; the stage left the slack
  :data:`verify.certify.sampled_certificate.SLACK` for a rebuild on another machine).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from fractions import Fraction
from typing import Any

import numpy as np
from flint import arb_mat

from verify.certify import balls, bounds, proofs
from verify.certify.sampled_certificate import (
    LoopFamily,
    SampledCertificate,
    TailFacts,
    TailLoopFamily,
    facts_cover,
    tail_constants,
    tail_facts,
)

__all__ = ["KIND", "TAIL_KIND", "proof_of", "fields_of", "tail_text", "facts_of", "family_for", "recheck",
           "ProofMismatch", "CELL_DIGITS", "DIAGNOSTIC_RTOL"]

#: The spectral radius at a cell centre is a float diagnostic (printed, not proved): the gate
#: recomputes it and allows this relative difference (another BLAS kernel's eigenvalues).
DIAGNOSTIC_RTOL = 1e-9

KIND = "sampled_robust_stability"
TAIL_KIND = "sampled_truncation_robust_stability"
#: Digits of the printed spectral radius (up).
CELL_DIGITS = 10


class ProofMismatch(ValueError):
    """A sampled proof that does not prove its row about the study (the message says how)."""


def _need(cond: bool, msg: str) -> None:
    if not cond:
        raise ProofMismatch(msg)


def _q(x: Any) -> Fraction:
    return proofs.fraction(x)


def proof_of(sc: SampledCertificate, plant_coords) -> tuple[dict, bounds.Printed]:
    """The artefact's proof of a holding covering and the row's printed margin (the smallest cell's)."""
    cells = []
    for c in sc.cells:
        Pq, (Tqa, Tqb), dq, r2, mq, norms = c.proof
        cell = {"lo": proofs.q_text(c.lo), "hi": proofs.q_text(c.hi), "alpha": proofs.q_text(c.alpha),
                "radius": proofs.q_text(c.radius), "spectral_radius": proofs.q_text(c.spectral_radius),
                "scale": proofs.q_text(c.scale), "S": proofs.mat_text(c.S), "P": proofs.mat_text(Pq),
                "T_lo": proofs.mat_text(Tqa), "T_hi": proofs.mat_text(Tqb), "delta": proofs.q_text(dq),
                "rho2": proofs.q_text(r2), "margin": proofs.q_text(mq)}
        if norms is not None:
            cell["norm_PT"], cell["norm_P"] = proofs.q_text(norms[0]), proofs.q_text(norms[1])
        if c.tail is not None:
            cell["tail"] = dict(c.tail)
        cells.append(cell)
    proof = {"type": "cells", "plant_coords": proofs.mat_text(plant_coords), "cells": cells}
    if sc.tail is not None:
        proof["tail_facts"] = sc.tail.as_dict()
    low = min(_q(proofs.q_value(c["margin"])) for c in cells)
    return proof, bounds.down(low, 3)


def fields_of(kind: str, sc: SampledCertificate, fs: float, cells: list[dict], model) -> dict[str, str]:
    """The printed fields of a holding row's text (:mod:`verify.certify.claims`), from its proof's cells."""
    sr = max(float(_q(proofs.q_value(c["spectral_radius"]))) for c in cells)
    f = {"fs": f"{fs:g}", "cells": str(len(cells)), "spectral_radius": bounds.up(sr, CELL_DIGITS).text,
         "growth_rate": bounds.up(math.log(sr) * fs, 4).text}
    if kind == TAIL_KIND:
        t = sc.tail
        f.update(tail_text(t, model))
    return f


def tail_text(t: TailFacts, model) -> dict[str, str]:
    """The tail facts as printed (rounded to the safe side)."""
    return {"n_elements": str(model.n_elements), "n_modes": str(t.n_modes), "n_kept": str(t.n_kept),
            "n_tail": str(t.n_modes - t.n_kept), "s_r": bounds.up(_q(t.s_r), 4).text,
            "omega_m": bounds.down(_q(t.omega_m), 4).text, "sigma_m": bounds.down(_q(t.sigma_m), 4).text}


def facts_of(d: Mapping[str, str]) -> TailFacts:
    """The :class:`TailFacts` of an artefact's ``tail_facts``."""
    return TailFacts(int(d["n_kept"]), int(d["n_modes"]), proofs.q_value(d["s_r"]),
                     proofs.q_value(d["omega_m"]), proofs.q_value(d["sigma_m"]),
                     proofs.q_value(d["zeta_max"]))


def _cover(cells: list, d) -> None:
    """The cells are consecutive and cover exactly [alpha_min, alpha_max]."""
    lo = [_q(proofs.q_value(c["lo"])) for c in cells]
    hi = [_q(proofs.q_value(c["hi"])) for c in cells]
    _need(lo[0] == Fraction(d.alpha_min) and hi[-1] == Fraction(d.alpha_max),
          "the cells do not start and end at the study's interval")
    for i, c in enumerate(cells):
        a, rad = _q(proofs.q_value(c["alpha"])), _q(proofs.q_value(c["radius"]))
        _need(lo[i] <= hi[i] and a - rad <= lo[i] and hi[i] <= a + rad,
              f"cell {i}: [alpha - radius, alpha + radius] does not contain [lo, hi]")
        _need(i == 0 or lo[i] == hi[i - 1], f"cell {i} does not start where cell {i - 1} ends")
        _need(_q(proofs.q_value(c["rho2"])) >= 1, f"cell {i}: rho^2 < 1 claims less than stability")


def family_for(kind: str, study, model, ctrl, main: Mapping[str, Any]):
    """The loop a proof is about, rebuilt from the study (with the proof's plant coordinates)."""
    from verify.certify.fe_modes import fe_modes
    from verify.certify.linearise import exact_linearisation

    sim = study.simulation
    if kind == KIND:
        fam = LoopFamily(model, ctrl, sim)
    else:
        given = facts_of(main["tail_facts"])
        modes = fe_modes(model.plant, model.n_elements)
        proven = tail_facts(modes, given.n_kept, slack=False)
        _need(model.n_modes <= given.n_kept <= modes.n - 1,
              f"the proof keeps {given.n_kept} modes: not between the model's {model.n_modes} and all")
        _need(facts_cover(given, proven), "the tail facts are not on the safe side of the study's FE link's "
              "(sum theta_i^2, omega_min, zeta omega min, zeta max)")
        fam = TailLoopFamily(modes, given.n_kept, model.disturbance, exact_linearisation(ctrl), sim,
                             facts=given)
    fam.with_plant_coords(proofs.floats_value(main["plant_coords"]))
    return fam


def recheck(kind: str, study, model, ctrl, main: Mapping[str, Any], *, progress=None) -> None:
    """Re-derive every cell's hypothesis from the study (module docstring).

    Raises
    ------
    ProofMismatch
        Naming the cell and what it does not prove.
    """
    d = model.disturbance
    cells = main["cells"]
    _need(isinstance(cells, list) and len(cells) > 0, "no cells")
    _cover(cells, d)
    _need((kind == TAIL_KIND) == ("tail_facts" in main), "the proof's tail facts do not match its kind")
    fam = family_for(kind, study, model, ctrl, main)
    tail = kind == TAIL_KIND
    for i, c in enumerate(cells):
        S = proofs.floats_value(c["S"])
        alpha = float(_q(proofs.q_value(c["alpha"])))
        r = float(_q(proofs.q_value(c["radius"])))
        _need(S.shape == (fam.N, fam.N), f"cell {i}: coordinates of shape {S.shape}, the loop has "
              f"{fam.N} states")
        Tqa, Tqb = proofs.mat_value(c["T_lo"]), proofs.mat_value(c["T_hi"])
        a, b = (float(_q(proofs.q_value(c[k]))) for k in ("lo", "hi"))
        _need(Fraction(a) == _q(proofs.q_value(c["lo"])) and Fraction(b) == _q(proofs.q_value(c["hi"])),
              f"cell {i}: its ends are not floats")
        Ta, Tb, L2 = fam.cell_ends(a, b, S, r, float(_q(proofs.q_value(c["scale"]))))
        with balls.prec():
            e0 = balls.frob_upper(arb_mat(Tqa) - Ta)
            e1 = balls.frob_upper(arb_mat(Tqb) - Tb)
            need = (e0 if e0 > e1 else e1) + L2 * balls.ball(b - a) ** 2 / 8
            if tail:
                need = need + fam.extra_delta(alpha, S, r)
            ok = balls.upper_q(need.upper()) <= proofs.q_value(c["delta"])
        _need(ok, f"cell {i} (alpha = {alpha:.10g}): delta is below what the study's loop needs there "
              "(its one-sample map, slope and curvature re-derived in ball arithmetic)")
        if tail:
            t = c["tail"]
            b, cc, dd = tail_constants(fam.tail_terms(alpha, S, r), proofs.mat_value(c["P"]))
            _need(proofs.q_value(t["b"]) >= b and proofs.q_value(t["c"]) >= cc
                  and proofs.q_value(t["d"]) >= dd,
                  f"cell {i} (alpha = {alpha:.10g}): the tail's constants b, c, d are below the study's")
        sr = float(np.max(np.abs(np.linalg.eigvals(fam.matrix(alpha)))))
        _need(abs(sr - float(_q(proofs.q_value(c["spectral_radius"])))) <= DIAGNOSTIC_RTOL * sr,
              f"cell {i}: the spectral radius printed is not the study's loop's (a diagnostic)")
        if progress is not None:
            progress(i)
