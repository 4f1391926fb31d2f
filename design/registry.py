"""The study's controllers, by label: one registry for every stage.

A label is ``"<reading>/<name>"``: the reading (:mod:`design.readings`) fixes
every choice the paper leaves open, the name the controller kind and any
override (:func:`design.controllers.make_controller`). Each reading's
controllers run on that reading's plant (:func:`design.readings.reading_plant`:
the paper reading's link is undamped, as printed).

The ``optimised`` designs (:mod:`design.tune`) are the corrected reading's
controllers behind a rate observer with optimised parameters; their values come
from the design stage (``tables/design.json``) and are passed to :func:`build`.

:data:`RECOMMENDED` is the study's recommended design: the one whose
certificates the gate requires (:mod:`verify.required`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any

from design.controllers import Controller, make_controller
from design.params import DiscretisationParams, PlantParams, Study
from design.plant import FlexibleLink, build_model
from design.readings import reading_plant
from design.tune import build_tuned

__all__ = ["ControllerSpec", "REGISTRY", "RECOMMENDED", "K_OUT", "K_PAPER", "spec", "build",
           "plant_for", "model_for", "labels"]

#: The paper's out-of-range gain and its computed one (Fig. 6c, 6d).
K_OUT, K_PAPER = 2.0, 0.22


@dataclass(frozen=True)
class ControllerSpec:
    """One registered controller.

    Attributes
    ----------
    label : str
        ``"<reading>/<name>"``.
    reading : str
    kind : str
        ``"smc"``, ``"hinf"`` or ``"hybrid"``.
    overrides : Mapping
        Keyword overrides of :func:`design.controllers.make_controller`.
    title : str
        What a reader calls it.
    """

    label: str
    reading: str
    kind: str
    overrides: Mapping[str, Any] = field(default_factory=dict)
    title: str = ""

    @property
    def name(self) -> str:
        """The part after the reading (``"hybrid_K2"``)."""
        return self.label.split("/", 1)[1]


def _specs() -> dict[str, ControllerSpec]:
    out = {}
    for reading in ("paper", "corrected"):
        k2 = {"K_hinf": K_OUT} if reading == "paper" else {"hinf_scale": K_OUT / K_PAPER}
        for name, kind, over, title in (
            ("smc", "smc", {}, "sliding mode"),
            ("hinf", "hinf", {}, "H-infinity alone"),
            ("hybrid", "hybrid", {}, "hybrid"),
            ("hybrid_K2", "hybrid", k2, "hybrid, gain outside the paper's range (Fig. 6c)"),
        ):
            lab = f"{reading}/{name}"
            out[lab] = ControllerSpec(lab, reading, kind, MappingProxyType(dict(over)),
                                      f"{reading} {title}")
    return out


def _all_specs() -> dict[str, ControllerSpec]:
    out = _specs()
    for kind, title in (("smc", "optimised sliding mode + rate observer"),
                        ("hybrid", "optimised hybrid + rate observer")):
        lab = f"optimised/{kind}"
        out[lab] = ControllerSpec(lab, "optimised", kind, MappingProxyType({}), title)
    return out


#: Every registered controller, in a fixed order.
REGISTRY: Mapping[str, ControllerSpec] = MappingProxyType(_all_specs())
#: The study's recommended design.
RECOMMENDED = "optimised/hybrid"


def spec(label: str) -> ControllerSpec:
    """The registered controller ``label``.

    Raises
    ------
    ValueError
        For an unknown label (the message lists the known ones).
    """
    if label not in REGISTRY:
        raise ValueError(f"unknown controller {label!r}; known: {', '.join(REGISTRY)}")
    return REGISTRY[label]


def labels(reading: str | None = None) -> tuple[str, ...]:
    """All labels, or those of one reading, in registry order."""
    return tuple(k for k, s in REGISTRY.items() if reading is None or s.reading == reading)


def build(study: Study, label: str, designs: Mapping[str, Mapping[str, float]] | None = None
          ) -> Controller:
    """Build the controller ``label`` for ``study``.

    Parameters
    ----------
    designs : mapping kind -> design values, optional
        The optimised designs' values (``tables/design.json``); needed for ``optimised/*``.

    Raises
    ------
    ValueError
        For an unknown label, or an optimised label without its design values.
    """
    s = spec(label)
    if s.reading == "optimised":
        if not designs or s.kind not in designs:
            raise ValueError(f"controller {label!r} needs its optimised design values (run the design "
                             "stage; tables/design.json)")
        return build_tuned(study, s.kind, dict(designs[s.kind]), label=label)
    return make_controller(study, s.reading, s.kind, **dict(s.overrides))


def plant_for(study: Study, label: str) -> PlantParams:
    """The plant parameters (with the reading's damping) controller ``label`` runs on."""
    reading = spec(label).reading
    return reading_plant(study, "corrected" if reading == "optimised" else reading)


def model_for(study: Study, label: str, discretisation: DiscretisationParams | None = None,
              *, n_modes: int | None = None) -> FlexibleLink:
    """The reduced model controller ``label`` runs on (the study's mesh unless given)."""
    disc = discretisation or study.discretisation
    if n_modes is not None:
        disc = replace(disc, n_modes=n_modes)
    return build_model(plant_for(study, label), study.disturbance, disc)
