"""The study's controllers, by label: one registry for every stage.

A label is ``"<reading>/<name>"``: the reading (:mod:`design.readings`) fixes
every choice the paper leaves open, the name the controller kind and any
override (:func:`design.controllers.make_controller`). Each reading's
controllers run on that reading's plant (:func:`design.readings.reading_plant`:
the paper reading's link is undamped, as printed).

The ``optimised`` designs (:mod:`design.tune`) are the corrected reading's
controllers behind a rate observer with optimised parameters; the ``baseline``
designs are linear controllers (:mod:`design.families`: a 2-DOF PID, an LQG with
integral action, an H-infinity mixed-sensitivity design) with the midrange
feedforward (:mod:`design.tracking`); the ``adaptive`` designs are linear
feedbacks with the feedforward of an online estimate of alpha
(:mod:`design.adaptive`). Both feed the reference forward through the model
inverse of the link (:mod:`design.inverse`) unless ``design.feedforward_model``
is ``"rigid"`` (``J theta_d''``). All are tuned by the design stage on the same model,
objective and constraints (:mod:`design.optimise`); their values come from
``tables/design.json`` (``{"designs": {label: {variable: value}}, "recommended":
label}``) and are passed to :func:`build`.

:func:`recommended` names the study's recommended design, chosen by the design
stage on its stated criterion: the one whose certificates the gate requires
(:mod:`verify.study.required`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any

import control

from design.adaptive import AdaptiveController, ekf_params
from design.controllers import Controller, make_controller
from design.families import FAMILIES, FamilyContext, numeric_matrices
from design.inverse import inverse_feedforward
from design.lti import LTIController
from design.params import DiscretisationParams, PlantParams, Study
from design.plant import FlexibleLink, build_model
from design.readings import reading_plant
from design.startup import start_up
from design.tracking import TrackingController
from design.tune import build_tuned

__all__ = ["ControllerSpec", "REGISTRY", "RECOMMENDED", "K_OUT", "K_PAPER", "spec", "build",
           "plant_for", "model_for", "labels", "recommended", "design_values", "TUNED_READINGS",
           "LINEAR_READINGS", "tuned_labels", "build_loop", "loop_of", "display", "KIND_WORDS", "kind_words"]

#: Readings whose controllers are tuned by the design stage (values in tables/design.json).
TUNED_READINGS = ("optimised", "baseline", "adaptive")
#: Readings whose controllers are a linear family's feedback plus a feedforward.
LINEAR_READINGS = ("baseline", "adaptive")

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
        What a reader calls it, in full (figure legends).
    short : str
        What a reader calls it in a sentence or a table cell (:func:`display`).
    """

    label: str
    reading: str
    kind: str
    overrides: Mapping[str, Any] = field(default_factory=dict)
    title: str = ""
    short: str = ""

    @property
    def name(self) -> str:
        """The part after the reading (``"hybrid_K2"``)."""
        return self.label.split("/", 1)[1]


#: The part of a label after the reading, in words: a legend under a panel titled by the reading,
#: and with the reading's word, the controller's short name ("paper's sliding mode", "tuned PID").
KIND_WORDS = MappingProxyType({"smc": "sliding mode", "hinf": "H∞ alone", "hybrid": "hybrid",
                               "hybrid_K2": "hybrid, K = 2", "pid": "PID", "lqg": "LQG",
                               "mixsyn": "H∞ mixed-sensitivity"})


def _specs() -> dict[str, ControllerSpec]:
    out = {}
    for reading in ("paper", "corrected"):
        k2 = {"K_hinf": K_OUT} if reading == "paper" else {"hinf_scale": K_OUT / K_PAPER}
        who = "paper's" if reading == "paper" else "corrected"
        for name, kind, over, title in (
            ("smc", "smc", {}, "sliding mode"),
            ("hinf", "hinf", {}, "H∞ alone"),
            ("hybrid", "hybrid", {}, "hybrid"),
            ("hybrid_K2", "hybrid", k2, "hybrid, gain outside the paper's range (Fig. 6c)"),
        ):
            lab = f"{reading}/{name}"
            out[lab] = ControllerSpec(lab, reading, kind, MappingProxyType(dict(over)),
                                      f"{reading} {title}", f"{who} {KIND_WORDS[name]}")
    return out


def _all_specs() -> dict[str, ControllerSpec]:
    out = _specs()
    for kind in ("smc", "hybrid"):
        lab = f"optimised/{kind}"
        out[lab] = ControllerSpec(lab, "optimised", kind, MappingProxyType({}),
                                  f"optimised {KIND_WORDS[kind]} + rate observer", f"optimised {KIND_WORDS[kind]}")
    for fam in ("pid", "lqg", "mixsyn"):
        lab = f"baseline/{fam}"
        out[lab] = ControllerSpec(lab, "baseline", fam, MappingProxyType({}),
                                  f"{FAMILIES[fam].what} + midrange feedforward",
                                  f"tuned {KIND_WORDS[fam]}")
    for fam in ("pid", "lqg"):
        lab = f"adaptive/{fam}"
        out[lab] = ControllerSpec(lab, "adaptive", fam, MappingProxyType({}),
                                  f"{FAMILIES[fam].what} + feedforward of the estimated α",
                                  f"adaptive {KIND_WORDS[fam]}")
    return out


def kind_words(name: str) -> str:
    """:data:`KIND_WORDS` of ``name`` (``"smc"`` -> ``"sliding mode"``); other names unchanged."""
    return KIND_WORDS.get(name, name)


#: Every registered controller, in a fixed order.
REGISTRY: Mapping[str, ControllerSpec] = MappingProxyType(_all_specs())
#: The recommended design when tables/design.json names none (a report made before issue 18).
RECOMMENDED = "optimised/hybrid"


def tuned_labels(study: Study) -> tuple[str, ...]:
    """The labels the design stage tunes for ``study``, in registry order."""
    out = ["optimised/smc", "optimised/hybrid"] + [f"baseline/{f}" for f in ("pid", "lqg", "mixsyn")]
    out += [f"adaptive/{f}" for f in study.design.adaptive.feedback]
    if study.design.designs:
        out = [k for k in out if k in study.design.designs]
    return tuple(k for k in REGISTRY if k in out)


def recommended(designs: Mapping | None) -> str:
    """The recommended design named in ``tables/design.json`` (:data:`RECOMMENDED` if none)."""
    if designs and isinstance(designs.get("recommended"), str):
        return designs["recommended"]
    return RECOMMENDED


def design_values(designs: Mapping | None, label: str) -> dict:
    """The design variables of ``label`` from ``tables/design.json``.

    Raises
    ------
    ValueError
        If the design stage has not written them.
    """
    table = (designs or {}).get("designs", {})
    if label not in table:
        raise ValueError(f"controller {label!r} needs its design values (run the design stage: "
                         f"make report, or python -m verify run design; tables/design.json)")
    return dict(table[label])


def display(label: str) -> str:
    """What a reader calls the controller ``label`` ("adaptive PID" for ``adaptive/pid``); an
    unregistered label (a user's own controller) is returned as it is."""
    s = REGISTRY.get(label)
    return s.short or s.title if s is not None else label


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
        return build_tuned(study, s.kind, design_values(designs, label), label=label)
    if s.reading in LINEAR_READINGS:
        return build_linear(study, label, design_values(designs, label))
    return make_controller(study, s.reading, s.kind, **dict(s.overrides))


def build_loop(study: Study, label: str, designs: Mapping | None = None) -> Controller:
    """What closes the loop of ``label``: :func:`loop_of` of :func:`build`."""
    return loop_of(build(study, label, designs))


def loop_of(ctrl: Controller) -> Controller:
    """What closes the loop of ``ctrl``: the controller, or for a tracking design (baseline/*,
    adaptive/*) its LTI feedback -- the reference feedforward is an exogenous, bounded torque,
    so the certificates are posed on the feedback."""
    return getattr(ctrl, "feedback", ctrl)


def family_context(study: Study, label: str) -> FamilyContext:
    """What a linear family builds its controller from: the label's plant at the nominal alpha."""
    model = model_for(study, label)
    d = study.disturbance
    sim = study.simulation
    return FamilyContext.of(model, 0.5 * (d.alpha_min + d.alpha_max), sim.power_of("theta"),
                            1.0 / float(sim.sample_rate_hz), study.plant.J_rigid)


def build_linear(study: Study, label: str, values: Mapping[str, float]):
    """A ``baseline/*`` or ``adaptive/*`` controller from its design ``values``."""
    s = spec(label)
    fam = FAMILIES[s.kind]
    Ac, Bc, Cc, Dc = numeric_matrices(fam, dict(values), family_context(study, label))
    sim = study.simulation
    fb = LTIController(control.ss(Ac, Bc, Cc, Dc), sim, name=f"{label}_feedback")
    J = study.plant.J_rigid
    inv = (inverse_feedforward(model_for(study, label), 1.0 / float(sim.sample_rate_hz))
           if study.design.feedforward_model == "inverse" else None)
    J_ff = J if inv is None else inv.D
    gains = {k: float(v) for k, v in values.items()}
    startup = start_up(study)
    if s.reading == "baseline":
        return TrackingController(fb, "midrange", J_ff, study.disturbance, name=label, kind=s.kind,
                                  gains=gains, inverse=inv, startup=startup)
    ekf = ekf_params(study)
    return AdaptiveController(fb, J_ff, study.disturbance, ekf, name=label, kind=s.kind, gains=gains,
                              inverse=inv, startup=startup)



def plant_for(study: Study, label: str) -> PlantParams:
    """The plant parameters (with the reading's damping) controller ``label`` runs on."""
    reading = spec(label).reading
    return reading_plant(study, "corrected" if reading in TUNED_READINGS else reading)


def model_for(study: Study, label: str, discretisation: DiscretisationParams | None = None,
              *, n_modes: int | None = None) -> FlexibleLink:
    """The reduced model controller ``label`` runs on (the study's mesh unless given)."""
    disc = discretisation or study.discretisation
    if n_modes is not None:
        disc = replace(disc, n_modes=n_modes)
    return build_model(plant_for(study, label), study.disturbance, disc)
