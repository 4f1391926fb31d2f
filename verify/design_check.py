"""The optimised designs a report's certificates are about, checked against the study (issue 22).

The certificates of the ``optimised/*`` rows are posed on the controllers that
``tables/design.json`` describes. The gate (:mod:`verify.gate`) does not take that
file on trust: :func:`design_problems` re-derives, from the config and the design
stage's recorded outputs, everything the file must agree with --

1. its shape: exactly the kinds of :data:`design.tune.VARIABLES`, each with exactly
   its variables, finite and positive;
2. the config: every value inside ``design.bounds`` (to the 6 significant digits the
   stage writes);
3. ``tables/design.csv``: its variable rows carry the same values and the config's
   bounds;
4. the model the design was optimised on, rebuilt from the config at those values
   (:func:`design.tune.quasi_linear_cost` at the recorded equivalent gain): the
   objective and every constraint printed in ``design.csv`` are what the model gives
   (:data:`DESIGN_RTOL`), each constraint holds for this config's limits, and the
   describing-function fixed point holds. The objective and the noise constraints
   depend on the noise power and the plant: a design optimised for another noise
   power, another plant or other limits is refused here.

Optimality is not re-checked (that would be re-running the design); consistency and
feasibility are. Each check is one small function of :data:`CHECKS`, so a new design
(new controllers, new ``design.json`` contents) adds or replaces its own.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import pandas as pd

from design.params import Study

__all__ = ["design_problems", "CHECKS", "DESIGN_RTOL", "ROUNDING_RTOL"]

#: Relative agreement asked of design.csv's objective and constraints with the model rebuilt
#: at design.json's values: the csv holds them at the optimiser's point, the json its values
#: to 6 significant digits (measured on the reduced study: 8e-6 at most).
DESIGN_RTOL = 1e-4
#: A value written to 6 significant digits may lie this far (relative) beyond a bound it met.
ROUNDING_RTOL = 5e-6

Check = Callable[[Study, str, Mapping[str, float], pd.DataFrame], list[str]]


def _close(a: float, b: float, rtol: float = DESIGN_RTOL) -> bool:
    if math.isinf(a) or math.isinf(b):
        return a == b
    return abs(a - b) <= rtol * max(abs(a), abs(b)) + 1e-12


def _shape(study: Study, kind: str, values: Mapping[str, float], csv: pd.DataFrame) -> list[str]:
    from design.tune import VARIABLES

    names = set(VARIABLES[kind])
    got = set(values)
    if got != names:
        return [f"tables/design.json: the {kind} design has variables {sorted(got)}, expected "
                f"{sorted(names)}"]
    bad = [n for n in sorted(names) if not (isinstance(values[n], (int, float)) and not isinstance(
        values[n], bool) and math.isfinite(values[n]) and values[n] > 0)]
    return [f"tables/design.json: {kind}.{n} = {values[n]!r} is not a finite positive number"
            for n in bad]


def _bounds(study: Study, kind: str, values: Mapping[str, float], csv: pd.DataFrame) -> list[str]:
    out = []
    for n, v in sorted(values.items()):
        lo, hi = study.design.bounds_map[n]
        if not lo * (1 - ROUNDING_RTOL) <= v <= hi * (1 + ROUNDING_RTOL):
            out.append(f"tables/design.json: {kind}.{n} = {v!r} lies outside the config's "
                       f"design.bounds.{n} = [{lo:g}, {hi:g}]: not a design of this study")
    return out


def _csv_rows(study: Study, kind: str, values: Mapping[str, float], csv: pd.DataFrame) -> list[str]:
    out = []
    rows = csv[csv["kind"] == kind].set_index("quantity")
    for n, v in sorted(values.items()):
        if n not in rows.index:
            out.append(f"tables/design.csv has no row for {kind}.{n}")
            continue
        r = rows.loc[n]
        lo, hi = study.design.bounds_map[n]
        if float(r["value"]) != float(v):
            out.append(f"tables/design.csv: {kind}.{n} = {r['value']}, tables/design.json says {v!r}")
        if (float(r["lower_bound"]), float(r["upper_bound"])) != (lo, hi):
            out.append(f"tables/design.csv: {kind}.{n} has bounds [{r['lower_bound']}, {r['upper_bound']}], "
                       f"the config's design.bounds.{n} = [{lo:g}, {hi:g}]")
    return out


#: design.csv quantity -> (key of quasi_linear_cost's result, sign, config limit: (attr, "min"/"max") or None)
_MODEL_ROWS: dict[str, tuple[str, float, tuple[str, str] | None]] = {
    "objective": ("objective", 1.0, None),
    "decay_margin": ("abscissa", -1.0, ("decay_margin", "min")),
    "torque_rms": ("torque_rms", 1.0, ("torque_rms_max", "max")),
    "step_peak_torque": ("step_peak_torque", 1.0, ("torque_peak_max", "max")),
    "step_peak_rate": ("step_peak_rate", 1.0, ("rate_peak_max", "max")),
    "rate_rms": ("rate_rms", 1.0, ("rate_rms_max", "max")),
    "qsr_excess": ("qsr_excess", 1.0, None),
}


def _model(study: Study, kind: str, values: Mapping[str, float], csv: pd.DataFrame) -> list[str]:
    from design import tune
    from design.plant import build_model
    from design.readings import reading_plant

    rows = csv[csv["kind"] == kind].set_index("quantity")
    need = set(_MODEL_ROWS) | {"equivalent_gain"}
    if not need <= set(rows.index):
        return [f"tables/design.csv lacks the {kind} rows {sorted(need - set(rows.index))}"]
    spec = study.design
    g_eq = float(rows.loc["equivalent_gain", "value"])
    model = build_model(reading_plant(study, "corrected"), study.disturbance, study.discretisation)
    try:
        res = tune.quasi_linear_cost(study, kind, dict(values), g_eq, model, spec)
    except (ValueError, RuntimeError, ArithmeticError) as exc:
        return [f"the {kind} design cannot be evaluated on this study's model: {type(exc).__name__}: {exc}"]
    out = []
    for q, (key, sign, limit) in _MODEL_ROWS.items():
        printed, mine = float(rows.loc[q, "value"]), sign * float(res[key])
        if not _close(printed, mine):
            out.append(f"tables/design.csv: {kind} {q} = {printed:.10g}, but the design's model rebuilt from "
                       f"this config gives {mine:.10g}: the design was not derived from this study (its "
                       "plant, noise power or limits)")
        if limit is not None:
            bound = float(getattr(spec, limit[0]))
            ok = mine >= bound * (1 - tune.FEAS_TOL) if limit[1] == "min" else mine <= bound * (1 + tune.FEAS_TOL)
            if not ok:
                out.append(f"the {kind} design violates design.{limit[0]} = {bound:g}: {q} = {mine:.6g} on this "
                           "study's model")
    if not float(res["qsr_excess"]) <= tune.FEAS_TOL:  # the QSR constraint: excess <= 0
        out.append(f"the {kind} design violates design.qsr_rho_min = {spec.qsr_rho_min:g}: QSR excess "
                   f"{float(res['qsr_excess']):.3g} > 0 on this study's model")
    gfp = float(res.get("gain_fixed_point", math.nan))
    if not (math.isfinite(gfp) and gfp > 0 and abs(math.log(gfp / g_eq)) <= 2 * tune.FEAS_TOL):
        out.append(f"the {kind} design's equivalent gain {g_eq:.10g} (tables/design.csv) is not the "
                   f"describing-function gain {gfp:.10g} it produces on this study's model")
    return out


#: The checks, in order; each returns its problems (a later one is skipped once one fails).
CHECKS: tuple[Check, ...] = (_shape, _bounds, _csv_rows, _model)


def design_problems(study: Study, out: str | Path, designs: Any) -> list[str]:
    """Problems of ``tables/design.json`` (``designs``, as read) against the study (module docstring).

    Never raises: a missing or malformed ``design.csv`` is a problem.
    """
    from design.tune import VARIABLES

    if not isinstance(designs, Mapping) or set(designs) != set(VARIABLES):
        kinds = sorted(designs) if isinstance(designs, Mapping) else type(designs).__name__
        return [f"tables/design.json holds {kinds}, expected the designs {sorted(VARIABLES)}"]
    try:
        csv = pd.read_csv(Path(out) / "tables" / "design.csv", dtype={"kind": str, "quantity": str})
    except (OSError, ValueError) as exc:
        return [f"cannot read tables/design.csv (the design stage's record of the designs): {exc}"]
    problems: list[str] = []
    for kind in sorted(VARIABLES):
        values = designs[kind]
        if not isinstance(values, Mapping):
            problems.append(f"tables/design.json: the {kind} design is not a table of variables")
            continue
        for check in CHECKS:
            try:
                found = check(study, kind, values, csv)
            except (KeyError, TypeError, ValueError) as exc:
                found = [f"tables/design.csv cannot be read for the {kind} design: {type(exc).__name__}: {exc}"]
            problems += found
            if found:
                break
    return problems
