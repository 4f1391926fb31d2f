"""The Monte Carlo uncertainty box and the mesh check over it (one job: which plants a study may draw).

The Monte Carlo tasks and the worst-case search (:mod:`verify.study.worstcase`) build thousands of
plants inside the box of ``montecarlo.uncertain``; :func:`check_box_resolution` checks the FE mesh
at its corners once, so that each of them may skip :func:`design.plant.build_model`'s own check
(most of a model's cost).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, replace

import numpy as np

from design.params import ConfigError, PlantParams, Study, UncertainParam
from design.plant import build_model, resolution_error

__all__ = ["Box", "box_of", "check_box_resolution", "in_box", "NORMAL_SIGMAS"]

#: Half-width, in standard deviations, of a normal parameter's box.
NORMAL_SIGMAS = 3.0


@dataclass(frozen=True)
class Box:
    """The uncertainty box: ``bounds[name] = (lo, hi)`` for each uncertain parameter."""

    names: tuple[str, ...]
    lo: np.ndarray
    hi: np.ndarray

    def text(self, name: str) -> str:
        i = self.names.index(name)
        return f"[{self.lo[i]:.6g}, {self.hi[i]:.6g}]"


def box_of(study: Study) -> Box:
    """The box of ``study.montecarlo.uncertain``: the support, or mean +- 3 std for a normal.

    Raises
    ------
    ConfigError
        If a corner of a plant parameter's box is not a valid plant (a normal whose
        mean - 3 std is negative, say), naming the parameter.
    """
    names, lo, hi = [], [], []
    for u in study.montecarlo.uncertain:
        a, b = _interval(u)
        if u.name == "alpha":
            a, b = max(a, study.disturbance.alpha_min), min(b, study.disturbance.alpha_max)
        else:
            for v in (a, b):
                try:
                    replace(study.plant, **{u.name: v})
                except ConfigError as exc:
                    raise ConfigError(f"montecarlo.uncertain.{u.name}: the worst-case box [{a:.6g}, {b:.6g}] "
                                      f"(mean +- {NORMAL_SIGMAS:g} std) reaches an invalid plant: {exc}") from None
        names.append(u.name)
        lo.append(a)
        hi.append(b)
    return Box(tuple(names), np.array(lo, dtype=float), np.array(hi, dtype=float))


def _interval(u: UncertainParam) -> tuple[float, float]:
    if u.distribution == "normal":
        return u.mean - NORMAL_SIGMAS * u.std, u.mean + NORMAL_SIGMAS * u.std
    return float(u.low), float(u.high)


#: Plant parameters that move the link's frequencies (the others leave the mesh check unchanged).
_MESH_PARAMS = ("I_h", "EI", "rho", "m", "L")


def check_box_resolution(study: Study, box: Box) -> float:
    """The mesh check of :func:`design.plant.build_model` at the nominal plant and at every corner
    of ``box`` in the parameters that move the frequencies; returns the largest relative error.

    The worst-case search and the Monte Carlo tasks (:func:`verify.study.montecarlo.sample_models`)
    build thousands of plants inside the box and skip the check for each (it is most of a
    model's cost). The FE error of the highest kept mode is a smooth function of the
    plant, and nearly constant over a box (at the defaults it varies by 1e-9 relative over
    the Monte Carlo box, 2.26e-5 against the tolerance 1e-3), so its corners stand for it.

    Raises
    ------
    ConfigError
        If the mesh does not resolve the kept modes at a corner (as :func:`build_model`).
    """
    disc = study.discretisation
    build_model(study.plant, study.disturbance, disc)  # the nominal plant (the search's other point)
    worst = resolution_error(study.plant, disc.n_elements, disc.n_modes, disc.basis) if disc.n_modes else 0.0
    hull = _mesh_hull(box, study.plant)
    for corner in itertools.product(*hull.values()):
        plant = replace(study.plant, **{n: float(v) for n, v in zip(hull, corner, strict=True)})
        build_model(plant, study.disturbance, disc)  # raises the documented ConfigError
        if disc.n_modes:
            worst = max(worst, resolution_error(plant, disc.n_elements, disc.n_modes, disc.basis))
    return worst


def _mesh_hull(box: Box, nominal: PlantParams) -> dict[str, tuple[float, float]]:
    """The hull of ``box`` and the ``nominal`` plant in each boxed parameter that moves the link's
    frequencies (a one-direction scan of the search holds the others nominal)."""
    out = {}
    for i, n in enumerate(box.names):
        if n in _MESH_PARAMS:
            v0 = float(getattr(nominal, n))
            out[n] = (min(float(box.lo[i]), v0), max(float(box.hi[i]), v0))
    return out


def in_box(box: Box, plant: PlantParams, nominal: PlantParams) -> bool:
    """Does ``plant`` lie in the hull of ``box`` and the ``nominal`` plant, in every parameter
    that moves the link's frequencies (what :func:`check_box_resolution` checks)?"""
    hull = _mesh_hull(box, nominal)
    for n in _MESH_PARAMS:
        v = float(getattr(plant, n))
        lo, hi = hull.get(n, (float(getattr(nominal, n)),) * 2)
        if not lo <= v <= hi:
            return False
    return True
