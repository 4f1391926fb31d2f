"""The paper's structure as a tunable design: the observed sliding mode and hybrid (issue 10, 18).

The corrected hybrid (equivalent-control sliding mode + synthesised H-infinity lag, fuzzy
estimator and normalised weights) and the pure sliding mode, each behind a rate observer
(:mod:`design.observer`), with the design variables of :data:`VARIABLES` (bounds and start in
``[design]``):

* ``lam`` -- the sliding slope lambda of S = e_dot + lambda e [1/s];
* ``k_ratio`` -- the switching gain k of k sat(S/phi) over the paper's eq. 17 minimum
  sup|d - d_hat| (>= 1 keeps eq. 17) [-];
* ``gain`` -- the linear gain k/phi of the switching term [N m s/rad] (phi = k / gain is
  the boundary layer);
* ``observer_bandwidth`` -- omega_o of the rate observer [rad/s];
* ``hinf_scale`` -- factor on the synthesised H-infinity branch's output [-] (hybrid only).

:func:`build_tuned` builds the controller from design values (``tables/design.json``), and
:func:`paper_structure_constants` gives the fixed parts of its linearisation that the design
model needs (:mod:`design.families`). They are tuned by the one optimiser every design of the
study uses (:mod:`design.optimise`, on the design model :mod:`design.sampled_loop`), the
switching term at its random-input describing-function gain
(:func:`design.families.describing_gain`).
"""

from __future__ import annotations

import functools
from dataclasses import replace

import numpy as np

from design.controllers import make_controller
from design.observer import ObservedController, ObserverParams, observe
from design.params import Study
from design.readings import READINGS

__all__ = ["VARIABLES", "build_tuned", "paper_structure_constants", "disturbance_residual"]

#: Design variables per controller kind.
VARIABLES = {"hybrid": ("lam", "k_ratio", "gain", "observer_bandwidth", "hinf_scale"),
             "smc": ("lam", "k_ratio", "gain", "observer_bandwidth")}


def _tuned_reading(kind: str, hinf_scale: float):
    base = READINGS["corrected"]
    return base.with_(name="optimised", switching_gain="config", boundary_layer="config",
                      hinf_scale=float(hinf_scale))


def build_tuned(study: Study, kind: str, values: dict, *, label: str = "") -> ObservedController:
    """The tuned controller of ``kind`` with design variable ``values``.

    Raises
    ------
    ValueError
        For an unknown kind or a value outside what the controller accepts.
    """
    if kind not in VARIABLES:
        raise ValueError(f"unknown design kind {kind!r}; known: {', '.join(VARIABLES)}")
    missing = set(VARIABLES[kind]) - set(values)
    if missing:
        raise ValueError(f"design values miss {sorted(missing)} for kind {kind!r}")
    rd = _tuned_reading(kind, values.get("hinf_scale", 1.0))
    # k = eq. 17 (the paper's rule) is fixed by the estimator; phi = k / gain. The values
    # go in through the study's controller section (the reading and the section both have
    # a field called boundary_layer: the rule and the width).
    lam = float(values["lam"])
    k = _switching_gain(study, kind) * float(values["k_ratio"])
    phi = k / float(values["gain"])
    st = study.replace(controller=replace(study.controller, lam=lam, k=k, boundary_layer=phi))
    inner = make_controller(st, rd, kind)
    return observe(inner, ObserverParams(float(values["observer_bandwidth"])),
                   label=label or f"optimised/{kind}")


def paper_structure_constants(study: Study, kind: str) -> tuple[tuple, object]:
    """The fixed parts of the observed sliding-mode / hybrid controller's linearisation (what
    :func:`design.families` needs besides the design variables) and its fuzzy estimator.

    Returns
    -------
    (constants, estimator)
        ``constants``: sorted (name, value) pairs: J, d0 = d_hat(0), d1 = d_hat'(0), k17 (eq. 17's
        switching gain with its margin), observer_damping, and for the hybrid the weights' values
        and slopes at 0 (k_s0, k_i0, dk_s0, dk_i0) and the H-infinity branch (k_e, k_ed, k_v).
    """
    from design.controllers import _slope

    start = study.design.start_map
    ctrl = build_tuned(study, kind, {k: start[k] for k in VARIABLES[kind]})
    est = ctrl.estimator
    g = dict(ctrl.inner.gains)
    c = {"J": float(g["J_hat"]), "d0": float(est(np.array([0.0]))[0]), "d1": float(_slope(est)),
         "k17": float(_switching_gain(study, kind)), "observer_damping": float(ctrl.observer.damping)}
    if kind == "hybrid":
        c.update({k: float(g[k]) for k in ("k_s0", "k_i0", "dk_s0", "dk_i0", "k_e", "k_ed", "k_v")})
    return tuple(sorted(c.items())), est


@functools.lru_cache(maxsize=8)
def _switching_gain(study: Study, kind: str) -> float:
    """k of eq. 17 for the corrected reading (with its margin; independent of lambda and phi)."""
    probe = make_controller(study, READINGS["corrected"], kind)
    return float(probe.gains["k"])


def disturbance_residual(study: Study, ctrl: ObservedController, alpha: float, theta_dot: np.ndarray
                         ) -> np.ndarray:
    """d(theta_dot; alpha) - d_hat(theta_dot) [N m], what the estimator leaves of eq. 4."""
    d = study.disturbance.torque(theta_dot, alpha)
    est = ctrl.estimator
    return d - (est(theta_dot) if est is not None else 0.0)
