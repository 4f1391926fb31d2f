"""Worst case of the linearised loop over the Monte Carlo uncertainty box, beyond sampling (issue 11).

The quantity is the spectral abscissa (largest real part of the poles, 1/s)
of the continuous-time closed loop linearised about the origin,
:func:`design.controllers.closed_loop_linear` on
:func:`design.plant.build_model` of the sampled plant: negative means locally
asymptotically stable. The controller is fixed (designed for the nominal
plant); only the plant and alpha move.

Each uncertain *direction* (one parameter moving over its box, the others
nominal) and the joint box end with one verdict:

``certified``
    alpha only: the loop is affine in alpha (eq. 18), so the polytopic LMI of
    :func:`verify.certify.lmi.robust_stability` at the two ends of the alpha box,
    re-checked in exact rational arithmetic (:func:`verify.certify.exact.check_certificate`),
    proves stability for every alpha of the box.
``counter-example at ...``
    a point of the box where the abscissa is >= 0 (found by the search).
``worst found = ...``
    otherwise: the largest abscissa the search found, with, for a plant
    parameter, a gridded bound (:func:`gridded_bound`: per grid cell, the mean
    of its end values plus ``L h / 2`` with the slope ``L`` estimated from the
    grid times :data:`SLOPE_SAFETY`) -- a stated margin, not a proof -- and
    whether the alpha interval is LMI-certified at the worst plant found.

The search: a grid over the parameter (and over alpha, inner), refined by
bounded scalar minimisation (scipy); for the joint box, Nelder-Mead with
bounds (scipy) from the worst Monte Carlo samples and the box centre.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
import pandas as pd
import scipy.optimize

from design.controllers import Controller, closed_loop_affine, closed_loop_linear
from design.params import Study
from design.plant import FlexibleLink, build_model
from verify.certify import lmi
from verify.certify.exact import check_certificate
from verify.study.box import NORMAL_SIGMAS, Box, box_of, check_box_resolution  # noqa: F401 (re-exported)

__all__ = ["Box", "box_of", "abscissa", "alpha_certificate", "worst_direction", "worst_joint",
           "worstcase_table", "gridded_bound", "GRID", "ALPHA_GRID", "SLOPE_SAFETY", "COLUMNS"]

#: Grid points over a plant parameter, and over alpha inside each.
GRID, ALPHA_GRID = 17, 21
#: Factor on the largest observed slope in the gridded bound's margin.
SLOPE_SAFETY = 2.0
COLUMNS = ["controller", "direction", "box", "verdict", "worst_abscissa_1_s", "at", "method",
           "grid_bound_1_s", "worst_sampled_1_s", "alpha_lmi"]


@functools.lru_cache(maxsize=256)
def _affine(plant, study: Study, ctrl: Controller, checked: bool = False) -> tuple[np.ndarray, np.ndarray]:
    # ``checked``: the plant lies in a box whose corners check_box_resolution has checked (the
    # search's own points); any other plant gets the model's own mesh check
    model = build_model(plant, study.disturbance, study.discretisation, check_resolution=not checked)
    return closed_loop_affine(model, ctrl)


def _abscissa_of(A: np.ndarray) -> float:
    return float(np.max(np.linalg.eigvals(A).real))


def abscissa(study: Study, ctrl: Controller, point: dict[str, float], *, in_checked_box: bool = False) -> float:
    """Spectral abscissa [1/s] of the linearised loop at ``point`` (alpha and plant fields).

    ``in_checked_box``: the point lies in a box :func:`check_box_resolution` has checked, so the
    model skips its own (costly) mesh check.
    """
    plant_part = {k: float(v) for k, v in point.items() if k != "alpha"}
    plant = replace(study.plant, **plant_part) if plant_part else study.plant
    alpha = float(point.get("alpha", _nominal_alpha(study)))
    A0, A1 = _affine(plant, study, ctrl, in_checked_box)
    return _abscissa_of(A0 + alpha * A1)


def _nominal_alpha(study: Study) -> float:
    d = study.disturbance
    return 0.5 * (d.alpha_min + d.alpha_max)


def _worst_alpha(study: Study, ctrl: Controller, plant_point: dict[str, float], lo: float, hi: float
                 ) -> tuple[float, float]:
    """(max abscissa over alpha in [lo, hi], its alpha): grid, then bounded refinement."""
    grid = np.linspace(lo, hi, ALPHA_GRID)
    vals = [abscissa(study, ctrl, {**plant_point, "alpha": a}, in_checked_box=True) for a in grid]
    k = int(np.argmax(vals))
    best, a_best = vals[k], float(grid[k])
    a, b = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
    if b > a:
        r = scipy.optimize.minimize_scalar(
            lambda x: -abscissa(study, ctrl, {**plant_point, "alpha": x}, in_checked_box=True),
            bounds=(a, b), method="bounded", options={"xatol": 1e-6})
        if -r.fun > best:
            best, a_best = float(-r.fun), float(r.x)
    return best, a_best


def alpha_certificate(study: Study, ctrl: Controller, plant_point: dict[str, float], lo: float,
                      hi: float) -> tuple[bool, str]:
    """Polytopic LMI (exactly re-checked) for every alpha in [lo, hi] at one plant: (holds, text)."""
    plant = replace(study.plant, **plant_point) if plant_point else study.plant
    model: FlexibleLink = build_model(plant, study.disturbance, study.discretisation)
    poly = lmi.polytope_from_function(lambda a: closed_loop_linear(model, ctrl, a), lo, hi,
                                      inputs="w", outputs="e", name=f"{ctrl.name} montecarlo")
    cert = lmi.robust_stability(poly, eps=study.certificates.eps)
    chk = check_certificate(cert)
    if chk.holds:
        which = "common P" if cert.kind == "quadratic_stability" else "P0 + alpha P1"
        return True, f"certified on [{lo:g}, {hi:g}] ({which}, margin {cert.bound:.3g}, exact re-check)"
    return False, f"not certified: {chk.reason}"[:240]


def _fmt_point(point: dict[str, float]) -> str:
    return ", ".join(f"{k} = {v:.6g}" for k, v in point.items())


def gridded_bound(vals: np.ndarray) -> float:
    """Upper estimate of max f over the gridded interval from f on an even grid.

    On cell k, f <= (f_k + f_k+1) / 2 + L_k h / 2 for an L_k-Lipschitz f; L_k is
    taken as :data:`SLOPE_SAFETY` times the largest slope over the cell and its
    two neighbours. A stated margin, not a proof (L_k is estimated).
    """
    v = np.asarray(vals, dtype=float)
    if v.size < 2:
        return float(v.max())
    d = np.abs(np.diff(v))  # |f_k+1 - f_k| = slope_k h
    near = np.maximum(d, np.maximum(np.concatenate([[0.0], d[:-1]]), np.concatenate([d[1:], [0.0]])))
    return float(np.max(0.5 * (v[:-1] + v[1:]) + SLOPE_SAFETY * near / 2))


def worst_direction(study: Study, ctrl: Controller, box: Box, name: str) -> dict:
    """The verdict row for direction ``name`` (the other parameters nominal)."""
    i = box.names.index(name)
    lo, hi = float(box.lo[i]), float(box.hi[i])
    if "alpha" in box.names:
        j = box.names.index("alpha")
        a_lo, a_hi = float(box.lo[j]), float(box.hi[j])
    else:
        a_lo = a_hi = _nominal_alpha(study)
    row = {"direction": name, "box": box.text(name)}
    if name == "alpha":
        holds, text = alpha_certificate(study, ctrl, {}, lo, hi)
        worst, a_w = _worst_alpha(study, ctrl, {}, lo, hi)
        row.update(worst_abscissa_1_s=worst, at=f"alpha = {a_w:.6g}", alpha_lmi=text,
                   method="polytopic LMI over alpha + grid/bounded search", grid_bound_1_s=math.nan)
        if holds:
            row["verdict"] = "certified"
        elif worst >= 0:
            row["verdict"] = f"counter-example at alpha = {a_w:.6g} (abscissa {worst:.3g} 1/s)"
        else:
            row["verdict"] = f"worst found = {worst:.3g} 1/s at alpha = {a_w:.6g}"
        return row
    grid = np.linspace(lo, hi, GRID)
    vals, alphas = [], []
    for p in grid:
        v, a = _worst_alpha(study, ctrl, {name: float(p)}, a_lo, a_hi)
        vals.append(v)
        alphas.append(a)
    vals_a = np.array(vals)
    k = int(np.argmax(vals_a))
    best, p_best, a_best = float(vals_a[k]), float(grid[k]), alphas[k]
    a, b = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
    r = scipy.optimize.minimize_scalar(lambda x: -_worst_alpha(study, ctrl, {name: x}, a_lo, a_hi)[0],
                                       bounds=(a, b), method="bounded", options={"xatol": 1e-6 * (hi - lo)})
    if -r.fun > best:
        p_best = float(r.x)
        best, a_best = _worst_alpha(study, ctrl, {name: p_best}, a_lo, a_hi)
    bound = gridded_bound(vals_a)
    point = {name: p_best, "alpha": a_best}
    holds, text = alpha_certificate(study, ctrl, {name: p_best}, a_lo, a_hi) if a_hi > a_lo else (False, "")
    row.update(worst_abscissa_1_s=best, at=_fmt_point(point), grid_bound_1_s=bound, alpha_lmi=text,
               method=f"grid {GRID} x alpha grid {ALPHA_GRID} + bounded search; LMI over alpha at the worst")
    if best >= 0:
        row["verdict"] = f"counter-example at {_fmt_point(point)} (abscissa {best:.3g} 1/s)"
    else:
        row["verdict"] = (f"worst found = {best:.3g} 1/s at {_fmt_point(point)}; gridded bound "
                          f"{bound:.3g} 1/s (grid max {vals_a.max():.3g} + margin {bound - vals_a.max():.3g})")
    return row


def worst_joint(study: Study, ctrl: Controller, box: Box, starts: Sequence[dict[str, float]]) -> dict:
    """The verdict row for the joint box: Nelder-Mead (bounded) from ``starts`` and the centre.

    ``starts`` are points of the box (the worst Monte Carlo samples); the row also
    gives the largest abscissa among them (``worst_sampled_1_s``), which the search
    can only improve on.
    """
    names = box.names
    span = np.where(box.hi > box.lo, box.hi - box.lo, 1.0)

    def point_of(z: np.ndarray) -> dict[str, float]:
        x = box.lo + np.clip(z, 0.0, 1.0) * span
        return {n: float(v) for n, v in zip(names, x, strict=True)}

    def f(z: np.ndarray) -> float:
        return -abscissa(study, ctrl, point_of(z), in_checked_box=True)

    z0s = [np.full(len(names), 0.5)]
    sampled = [abscissa(study, ctrl, dict(s)) for s in starts]
    for s in starts:
        z0s.append(np.clip((np.array([s[n] for n in names]) - box.lo) / span, 0.0, 1.0))
    best_z, best = z0s[0], -math.inf
    for z0 in z0s:
        r = scipy.optimize.minimize(f, z0, method="Nelder-Mead", bounds=[(0.0, 1.0)] * len(names),
                                    options={"xatol": 1e-5, "fatol": 1e-9, "maxfev": 400})
        if -r.fun > best:
            best, best_z = float(-r.fun), np.asarray(r.x)
    point = point_of(best_z)
    row = {"direction": "all (joint box)", "box": "; ".join(f"{n} {box.text(n)}" for n in names),
           "worst_abscissa_1_s": best, "at": _fmt_point(point), "grid_bound_1_s": math.nan,
           "worst_sampled_1_s": max(sampled) if sampled else math.nan,
           "method": f"Nelder-Mead (bounded) from {len(z0s)} starts (box centre + worst samples)"}
    plant_point = {k: v for k, v in point.items() if k != "alpha"}
    if "alpha" in names:
        j = names.index("alpha")
        row["alpha_lmi"] = alpha_certificate(study, ctrl, plant_point, float(box.lo[j]), float(box.hi[j]))[1]
    else:
        row["alpha_lmi"] = ""
    row["verdict"] = (f"counter-example at {_fmt_point(point)} (abscissa {best:.3g} 1/s)" if best >= 0
                      else f"worst found = {best:.3g} 1/s at {_fmt_point(point)}")
    return row


def worstcase_table(study: Study, ctrls: dict[str, Controller], starts: dict[str, list[dict]]) -> pd.DataFrame:
    """Every direction and the joint box for every controller (columns :data:`COLUMNS`)."""
    box = box_of(study)
    check_box_resolution(study, box)
    rows = []
    for label, ctrl in ctrls.items():
        for name in box.names:
            rows.append({"controller": label, **worst_direction(study, ctrl, box, name)})
        rows.append({"controller": label, **worst_joint(study, ctrl, box, starts.get(label, []))})
    return pd.DataFrame(rows).reindex(columns=COLUMNS)
