"""The tuned designs a report's certificates are about, checked against the study (issues 18, 22).

The certificates of the tuned rows (``baseline/*``, ``adaptive/*``, ``optimised/*``)
are posed on the controllers that ``tables/design.json`` describes, and the
required set is the recommended design's. The gate (:mod:`verify.pipeline.gate`) does not
take that file on trust: :func:`design_problems` re-derives, from the config and
the design stage's recorded outputs, everything the file must agree with --

1. its shape: ``{"designs": {label: {variable: value}}, "recommended": label}``,
   every label one the study tunes (:func:`design.registry.tuned_labels`), each with
   exactly its family's variables, finite and positive;
2. the config: every value inside the family's bounds (to the 6 significant digits
   the stage writes);
3. ``tables/design.csv``: its variable rows carry the same values and bounds;
4. the design model (:func:`design.optimise.predict`, the sampled loop), rebuilt from
   the config at those values: the model columns of ``tables/design_check.csv`` at each
   check alpha are what it gives (:data:`DESIGN_RTOL`), and every constraint holds for
   this config's limits there (:data:`LIMIT_RTOL`). The predictions depend on the noise
   power, the plant, the metric window and the sample rate: a design table written for
   another study is refused here;
   ``tables/design.csv``'s predicted rows -- the worst-alpha metric of each cell, every
   constraint's value and limits, the QSR floor -- are what it gives over the optimiser's
   alphas (:data:`CSV_RTOL`);
5. the recommendation: ``recommended`` is what :func:`recommend` gives on
   ``tables/design_check.csv`` (the simulated re-check), and that table is about exactly
   the designs of the file.

Optimality is not re-checked (that would be re-running the design); consistency,
feasibility and the recommendation are. Each per-design check is one small function
of :data:`CHECKS`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from design import interrupts, registry
from design.params import Study

__all__ = ["design_problems", "recommend", "ranked", "screens", "CHECKS", "CSV_RTOL", "DESIGN_RTOL", "ROUNDING_RTOL",
           "LIMIT_RTOL"]

#: Relative agreement asked of design_check.csv's model columns with the model rebuilt at
#: design.json's values (the csv holds 6 significant digits; the model is deterministic).
DESIGN_RTOL = 1e-4
#: A value written to 6 significant digits may lie this far (relative) beyond a bound it met.
ROUNDING_RTOL = 5e-6
#: How far (relative to the limit) a constraint may be exceeded at a check alpha: the optimiser
#: holds the constraints on its exchange grid (design.exchange_alphas), and between those
#: points a smooth constraint may rise by this much; more is a design that breaks its limits.
LIMIT_RTOL = 1e-2

Check = Callable[[Study, str, Mapping[str, float], Mapping[str, pd.DataFrame]], list[str]]


def _close(a: float, b: float, rtol: float = DESIGN_RTOL) -> bool:
    if not (math.isfinite(a) and math.isfinite(b)):
        return a == b or (math.isnan(a) and math.isnan(b))
    return abs(a - b) <= rtol * max(abs(a), abs(b)) + 1e-12


@functools.lru_cache(maxsize=64)
def _problem(study: Study, label: str):
    """The label's tuning problem (one per study and label: every check reads its bounds)."""
    from design.optimise import problem_for

    return problem_for(study, label)


def _design_alphas(study: Study, label: str) -> list[float]:
    """The alphas design.csv's predicted rows are the worst over: the objective's grid and the
    exchange grid (every alpha the optimiser may add is on the second)."""
    p = _problem(study, label)
    return sorted({*map(float, p.alphas), *map(float, p.check_alphas)})


def _predictions(study: Study, label: str, values: Mapping[str, float], tables) -> dict:
    """The design model rebuilt at ``values``, at design_check.csv's alphas for ``label`` and the
    optimiser's (:func:`_design_alphas`), in one evaluation shared by the checks that read it."""
    chk = tables["design_check.csv"]
    mine = {float(a) for a in chk.loc[chk["design"] == label, "alpha"]}
    return _predicted(study, label, tuple(sorted(values.items())), tuple(sorted(mine | set(_design_alphas(
        study, label)))))


@functools.lru_cache(maxsize=16)
def _predicted(study: Study, label: str, values: tuple, alphas: tuple) -> dict:
    from design.optimise import predict

    return predict(_problem(study, label), dict(values), registry.model_for(study, label), study.simulation,
                   list(alphas), study.plant.J_rigid)


def _as_written(x: float) -> float:
    """``x`` as a table stores it (:data:`verify.common.io.FLOAT_FORMAT`)."""
    from verify.common.io import FLOAT_FORMAT

    return float(FLOAT_FORMAT % float(x))


def _shape(study: Study, label: str, values: Mapping[str, float], tables) -> list[str]:
    names = set(_problem(study, label).bounds)
    got = set(values)
    if got != names:
        return [f"tables/design.json: the {label} design has variables {sorted(got)}, expected "
                f"{sorted(names)}"]
    bad = [n for n in sorted(names) if not (isinstance(values[n], (int, float)) and not isinstance(
        values[n], bool) and math.isfinite(values[n]) and values[n] > 0)]
    return [f"tables/design.json: {label}.{n} = {values[n]!r} is not a finite positive number"
            for n in bad]


def _bounds(study: Study, label: str, values: Mapping[str, float], tables) -> list[str]:
    out = []
    bounds = _problem(study, label).bounds
    for n, v in sorted(values.items()):
        lo, hi = bounds[n]
        if not lo * (1 - ROUNDING_RTOL) <= v <= hi * (1 + ROUNDING_RTOL):
            out.append(f"tables/design.json: {label}.{n} = {v!r} lies outside the config's bounds "
                       f"[{lo:g}, {hi:g}]: not a design of this study")
    return out


def _csv_rows(study: Study, label: str, values: Mapping[str, float], tables) -> list[str]:
    csv = tables["design.csv"]
    out = []
    rows = csv[csv["design"] == label].set_index("quantity")
    bounds = _problem(study, label).bounds
    for n, v in sorted(values.items()):
        if n not in rows.index:
            out.append(f"tables/design.csv has no row for {label}.{n}")
            continue
        r = rows.loc[n]
        lo, hi = bounds[n]
        # exactly what the stage writes (io.FLOAT_FORMAT): the same number, not a nearby one
        if float(r["value"]) != _as_written(v):
            out.append(f"tables/design.csv: {label}.{n} = {r['value']}, tables/design.json says {v!r}")
        if (float(r["lower_bound"]), float(r["upper_bound"])) != (_as_written(lo), _as_written(hi)):
            out.append(f"tables/design.csv: {label}.{n} has bounds [{r['lower_bound']}, {r['upper_bound']}], "
                       f"the config's [{lo:g}, {hi:g}]")
    return out


#: design_check.csv model column -> the prediction's quantity (design.optimise.noise_key; the metric's
#: key is per cell).
_MODEL_COLUMNS = {"metric_model": "metric", "rms_noise_torque_model": "rms_tau", "rms_noise_rate_model": "rms_rate"}


def _model(study: Study, label: str, values: Mapping[str, float], tables) -> list[str]:
    from design.optimise import noise_key, worst_noise

    chk = tables["design_check.csv"]
    mine = chk[chk["design"] == label]
    if mine.empty:
        return [f"tables/design_check.csv has no rows for {label}"]
    problem = _problem(study, label)
    try:
        pred = _predictions(study, label, values, tables)
    except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError) as exc:
        interrupts.raise_if_signalled()  # a signal a library turned into an error
        return [f"the {label} design cannot be evaluated on this study's model: {type(exc).__name__}: {exc}"]
    out = []
    for _, r in mine.iterrows():
        p = pred[float(r["alpha"])]
        for col, q in _MODEL_COLUMNS.items():
            ref, non = r["reference"], r["noise_on"]
            want = p[f"metric_{ref}_{non}" if q == "metric" else noise_key(q, ref, non)]
            if not _close(float(r[col]), want):
                out.append(f"tables/design_check.csv: {label} {col} at alpha = {r['alpha']}, "
                           f"{r['reference']}, noise on {r['noise_on']} is {r[col]}, but the design model "
                           f"rebuilt from this config gives {want:.8g}: not derived from this study")
                return out
    lim = problem.limits
    h = 1.0 / float(study.simulation.sample_rate_hz)
    for a, p in sorted(pred.items()):
        if a not in {float(x) for x in mine["alpha"]}:
            continue
        decay = -math.log(p["radius"]) / h if p["radius"] > 0 else math.inf
        worst = [("decay rate", lim.decay_margin, decay, "min"),
                 ("rms noise torque (angle noise)", lim.torque_rms_max, worst_noise(p, "rms_tau", "theta"), "max"),
                 ("rms noise torque (torque noise)", lim.torque_rms_max, worst_noise(p, "rms_tau", "torque"), "max"),
                 ("rms noise rate (angle noise)", lim.rate_rms_max, worst_noise(p, "rms_rate", "theta"), "max"),
                 ("rms noise rate (torque noise)", lim.rate_rms_max, worst_noise(p, "rms_rate", "torque"), "max"),
                 ("step peak torque", lim.torque_peak_max, p["peak_tau"], "max"),
                 ("step peak rate", lim.rate_peak_max, p["peak_rate"], "max")]
        for what, bound, v, side in worst:
            ok = v >= bound * (1 - LIMIT_RTOL) if side == "min" else v <= bound * (1 + LIMIT_RTOL)
            if not ok:
                out.append(f"the {label} design breaks its limit on the {what} at alpha = {a:g}: "
                           f"{v:.6g} against {bound:g} on this study's design model")
        if "qsr_violation" in p and p["qsr_violation"] > LIMIT_RTOL:  # imposed: floor >= -1 % of nu
            out.append(f"the {label} design breaks the QSR condition at alpha = {a:g}: Re T - rho |T|^2 + nu "
                       f"= {p['qsr_floor']:.6g} at {p['qsr_omega']:.4g} rad/s on this study's design model "
                       "(design.passivity)")
    return out


#: Relative agreement asked of design.csv's predicted rows with the model rebuilt at design.json's
#: values. The rows are the optimiser's, at its unrounded optimum; design.json holds that optimum to
#: 6 significant digits, which moves a prediction a little: on the paper study by at most 3.5e-6
#: relative for the tuned PIDs, LQGs and the paper structure, 6.8e-5 for the mixed-sensitivity
#: design's decay rate (its synthesis amplifies the weights' last digits). A row off by more than
#: 1e-3 is not this design's prediction on this model.
CSV_RTOL = 1e-3


def _csv_predictions(study: Study, label: str, values: Mapping[str, float], tables) -> list[str]:
    """design.csv's predicted rows (the metric cells, the constraints with their limits, the QSR
    floor) against the model rebuilt at design.json's values, each the worst over the alphas the
    optimiser reports on: the objective's grid and the exchange grid (every alpha it may add is on
    the second)."""
    from design.optimise import worst_noise

    problem = _problem(study, label)
    alphas = _design_alphas(study, label)
    try:
        pred = _predictions(study, label, values, tables)
    except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError) as exc:
        interrupts.raise_if_signalled()  # a signal a library turned into an error
        return [f"the {label} design cannot be evaluated on this study's model: {type(exc).__name__}: {exc}"]
    ps = [pred[a] for a in alphas]
    lim = problem.limits
    radius = max(p["radius"] for p in ps)
    want = {f"metric_{ref}_{non}": (max(p[f"metric_{ref}_{non}"] for p in ps), None)
            for ref in ("sine", "square") for non in ("theta", "torque")}
    want["decay_rate"] = (-math.log(radius) * float(study.simulation.sample_rate_hz) if radius > 0 else math.inf,
                          (lim.decay_margin, math.inf))
    for q, name, hi in (("rms_tau", "torque_rms", lim.torque_rms_max), ("rms_rate", "rate_rms", lim.rate_rms_max)):
        for non in ("theta", "torque"):
            want[f"{name}_{non}"] = (max(worst_noise(p, q, non) for p in ps), (0.0, hi))
    want["step_peak_torque"] = (max(p["peak_tau"] for p in ps), (0.0, lim.torque_peak_max))
    want["step_peak_rate"] = (max(p["peak_rate"] for p in ps), (0.0, lim.rate_peak_max))
    if all("qsr_floor" in p for p in ps):
        want["qsr_floor"] = (min(p["qsr_floor"] for p in ps), (0.0, math.inf))
    csv = tables["design.csv"]
    rows = csv[csv["design"] == label].set_index("quantity")
    out = []
    for q, (v, bounds) in want.items():
        if q not in rows.index:
            out.append(f"tables/design.csv has no row {label}.{q} (the design model gives {v:.8g})")
            continue
        r = rows.loc[q]
        if not _close(float(r["value"]), v, CSV_RTOL):
            out.append(f"tables/design.csv: {label}.{q} = {r['value']}, but the design model rebuilt from this "
                       f"config at tables/design.json's values gives {v:.8g} (worst over alpha "
                       f"{', '.join(f'{a:g}' for a in alphas)}): not this design's prediction")
        if bounds is not None and (float(r["lower_bound"]), float(r["upper_bound"])) != tuple(map(float, bounds)):
            out.append(f"tables/design.csv: {label}.{q} has limits [{float(r['lower_bound']):g}, "
                       f"{float(r['upper_bound']):g}], "
                       f"this config's are [{bounds[0]:g}, {bounds[1]:g}]")
    return out


#: The checks, in order; each returns its problems (a later one is skipped once one fails).
CHECKS: tuple[Check, ...] = (_shape, _bounds, _csv_rows, _model, _csv_predictions)


def _scores(check: pd.DataFrame) -> tuple[dict[str, float], dict[str, int]]:
    scores: dict[str, float] = {}
    diverged: dict[str, int] = {}
    for label, g in check.groupby("design", sort=False):
        worst = g.groupby(["reference", "noise_on"])["metric_sim"].max()
        scores[str(label)] = float(worst.mean()) if worst.notna().all() else math.inf
        diverged[str(label)] = int(g["diverged"].sum())
    return scores, diverged


def ranked(check: pd.DataFrame) -> list[str]:
    """The designs of ``tables/design_check.csv`` best first: the fewest diverged runs, then the
    smallest mean over the (reference, noise) cells of the worst-alpha measured metric over the
    runs that did not diverge, then the order listed."""
    scores, diverged = _scores(check)
    order = list(scores)
    return sorted(scores, key=lambda k: (diverged[k], scores[k], order.index(k)))


def screens(check: pd.DataFrame) -> dict[str, str]:
    """design -> its ``certificate_screen`` entry ("holds", "fails: <kind>" or "not screened");
    empty for a table without the column."""
    if "certificate_screen" not in check:
        return {}
    return {str(k): str(v) for k, v in check.groupby("design", sort=False)["certificate_screen"].first().items()}


def _screen_problems(check: pd.DataFrame, best: str, study: Study | None = None,
                     designs: Mapping | None = None) -> list[str]:
    """The screen as the design stage runs it: every design ranked before the recommended one
    screened and failed, the recommended one passed (when any did). Given the study and its
    designs, each "fails" entry is re-posed (:func:`verify.study.screen.certificate_screen`): an
    entry that says a design fails a certificate it holds would hand the recommendation to a
    worse design."""
    screen = screens(check)
    if not screen:
        return []
    out = []
    for label in ranked(check):
        if label == best:
            break
        if not screen[label].startswith("fails"):
            out.append(f"tables/design_check.csv: {label} ranks before the recommended {best} but its "
                       f"certificate screen reads {screen[label]!r}: the design stage screens best first "
                       "and recommends the first that holds")
        elif study is not None and designs is not None:
            from verify.study.screen import certificate_screen

            try:
                found = certificate_screen(study, label, registry.build(study, label, designs))
            except (ValueError, KeyError, TypeError, RuntimeError, ArithmeticError) as exc:
                interrupts.raise_if_signalled()  # a signal a library turned into an error
                out.append(f"tables/design_check.csv: the certificate screen of {label} reads {screen[label]!r}, "
                           f"but its design cannot be built or screened again: {type(exc).__name__}: {exc}")
                continue
            want = f"fails: {found}" if found else "holds"
            if want != screen[label]:
                out.append(f"tables/design_check.csv: the certificate screen of {label} reads "
                           f"{screen[label]!r}, but posed and proved again on this study it {want}")
    return out


def recommend(check: pd.DataFrame) -> tuple[str, dict[str, float]]:
    """The recommended design (``tables/design_check.csv``): the first of :func:`ranked` whose
    certificate screen holds (column ``certificate_screen``: the required certificates a robustly
    stable loop can fail, :func:`verify.study.screen.certificate_screen`); the first
    of :func:`ranked` when none holds or the column is absent.

    Returns
    -------
    (label, scores)
        The label, and each design's score [rad] (a design whose every run of a cell diverged
        scores inf).
    """
    scores, _ = _scores(check)
    order = ranked(check)
    screen = screens(check)
    return next((k for k in order if screen.get(k) == "holds"), order[0]), scores


def _file_shape(study: Study, designs: Any) -> list[str]:
    if not isinstance(designs, Mapping) or set(designs) != {"designs", "recommended"}:
        keys = sorted(designs) if isinstance(designs, Mapping) else type(designs).__name__
        return [f"tables/design.json holds {keys}, expected {{'designs': ..., 'recommended': ...}}"]
    table = designs["designs"]
    if not isinstance(table, Mapping) or not table:
        return ["tables/design.json: 'designs' is not a non-empty table of designs"]
    tuned = registry.tuned_labels(study)
    out = [f"tables/design.json: {lab!r} is not a design this study tunes ({', '.join(tuned)})"
           for lab in table if lab not in tuned]
    out += [f"tables/design.json: the {lab} design is not a table of variables"
            for lab in table if lab in tuned and not isinstance(table[lab], Mapping)]
    if designs["recommended"] not in table:
        out.append(f"tables/design.json recommends {designs['recommended']!r}, which it does not describe")
    return out


def design_problems(study: Study, out: str | Path, designs: Any) -> list[str]:
    """Problems of ``tables/design.json`` (``designs``, as read) against the study (module docstring).

    Never raises: a missing or malformed ``design.csv`` or ``design_check.csv`` is a problem.
    """
    problems = _file_shape(study, designs)
    if problems:
        return problems
    tables = {}
    for name in ("design.csv", "design_check.csv"):
        try:
            tables[name] = pd.read_csv(Path(out) / "tables" / name, dtype={"design": str, "quantity": str,
                                                                           "reference": str, "noise_on": str})
        except (OSError, ValueError) as exc:
            return [f"cannot read tables/{name} (the design stage's record of the designs): {exc}"]
    table = designs["designs"]
    for label in sorted(table):
        for check in CHECKS:
            try:
                found = check(study, label, table[label], tables)
            except (KeyError, TypeError, ValueError) as exc:
                found = [f"tables/design.csv cannot be read for the {label} design: {type(exc).__name__}: {exc}"]
            problems += found
            if found:
                break
    chk = tables["design_check.csv"]
    try:
        listed = set(chk["design"])
        if listed != set(table):
            problems.append(f"tables/design_check.csv re-checks {sorted(listed)}, tables/design.json "
                            f"describes {sorted(table)}")
        else:
            best, scores = recommend(chk)
            if best != designs["recommended"]:
                problems.append(f"tables/design.json recommends {designs['recommended']}, but the re-check "
                                f"by simulation (tables/design_check.csv) makes {best} the best "
                                f"({scores[best]:.6g} rad against {scores.get(designs['recommended'], math.nan):.6g})")
            problems += _screen_problems(chk, best, study, designs)
    except (KeyError, TypeError, ValueError) as exc:
        problems.append(f"tables/design_check.csv cannot be read: {type(exc).__name__}: {exc}")
    return problems
