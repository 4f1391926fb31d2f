"""Named readings of the paper's controller (Section IV-V): ``"paper"`` and ``"corrected"``.

The paper leaves the controller under-specified and partly inconsistent:
eq. 13 does not yield eq. 14; the ``- k sat(S)`` of eq. 16 pushes *away* from
the surface; what the "H-infinity gain" K multiplies is never said; eq. 22
sets omega_sf = omega_if while Table 3 gives them opposite rules. A
:class:`Reading` fixes every such choice, and :func:`choices` lists each one
with its value and a one-sentence justification (the report prints them).

``paper``
    The equations as printed: S = e_dot + lam e (eq. 12), tau_s = S - k sat(S / phi)
    (eq. 16, phi = ``controller.boundary_layer``), tau_inf = K x (x chosen by
    ``controller.K_multiplies``), tau = k_s tau_s + k_i tau_inf (eq. 20) with the
    unnormalised weights of eq. 21-22 / Table 3 fed by the intuitive estimator.
``corrected``
    What a control engineer would accept: an equivalent-control sliding mode
    tau_s = J_hat (theta_d_ddot + lam e_dot) - d_hat(theta_dot) + k sat(S / phi)
    with d_hat from the minimax-optimal estimator, k from eq. 17 on the
    estimator's estimated error bound, phi from the boundary-layer balance
    condition; an H-infinity controller synthesised for the linearised plant
    over the alpha polytope (:mod:`design.hinf`); normalised weights.

Quantities are SI (rad, s, N m).
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

from design.params import ControllerParams, PlantParams, Study, check_choice, check_range

__all__ = ["Reading", "Choice", "READINGS", "get_reading", "choices", "controller_fields_used",
           "reading_plant", "damping_label"]


@dataclass(frozen=True)
class Reading:
    """Every controller choice the paper does not fix, for one reading.

    Attributes
    ----------
    name : str
        ``"paper"`` or ``"corrected"`` (or a user label for a modified copy).
    smc_law : str
        ``"printed"``: tau_s = S - k sat(S / phi) (eq. 16). ``"equivalent"``:
        tau_s = J_hat (theta_d_ddot + lam e_dot) - d_hat + k sat(S / phi).
    switching_gain : str
        ``"config"``: k = ``controller.k``. ``"eq17"``: k = (1 + switching_margin)
        sup |d - d_hat| over the estimator's universe and the alpha interval.
    switching_margin : float
        Relative margin on the estimated bound for ``"eq17"`` [-].
    boundary_layer : str
        ``"config"``: phi = ``controller.boundary_layer`` [rad/s]. ``"balance"``:
        phi = k / (lam J_hat), the boundary layer whose linear gain k / phi
        gives S the bandwidth lam (Slotine & Li 1991, Sec. 7.2).
    hinf : str
        ``"static"``: tau_inf = K x with K = ``controller.K_hinf``.
        ``"synthesised"``: the LMI design of :mod:`design.hinf`.
    hinf_feedforward : bool
        Whether tau_inf also carries the model feedforward J_hat theta_d_ddot - d_hat.
    hinf_scale : float
        Factor on the synthesised controller's output (1 = the design; the
        Fig. 6c analogue uses 2 / 0.22, the paper's ratio of gains).
    estimator : str
        ``"intuitive"`` (eq. 29, reconstructed Table 2) or ``"minimax"``
        (:func:`design.fuzzy.optimal_estimator` with objective ``"minimax"``).
    normalise_weights : bool
        False: the paper's k_s = f_s, k_i = f_i; True: k_s + k_i = 1.
    error_scale, torque_scale, torque_rate_scale, disturbance_scale : float
        Signal scales of the H-infinity design (:mod:`design.hinf`): tolerated
        tracking error [rad], torque [N m], torque rate [N m/s], and the size of
        the hub disturbance torque [N m].
    pole_radius : float
        Every closed-loop pole of the H-infinity design lies in |s| <= pole_radius [rad/s].
    lmi_eps : float
        Strictness margin of the design LMIs.
    damping : str
        Structural damping of the link under this reading: ``"none"`` (the
        undamped Euler-Bernoulli beam, zeta = 0, as the paper prints it) or
        ``"config"`` (``plant.zeta`` / ``plant.damping_model``, the named damping
        assumption). :func:`reading_plant` applies it.
    """

    name: str
    smc_law: str
    switching_gain: str
    boundary_layer: str
    hinf: str
    hinf_feedforward: bool
    estimator: str
    normalise_weights: bool
    switching_margin: float = 0.2
    hinf_scale: float = 1.0
    error_scale: float = 0.02
    torque_scale: float = 1.0
    torque_rate_scale: float = 1.0
    disturbance_scale: float = 1.0
    pole_radius: float = 100.0
    lmi_eps: float = 1e-7
    damping: str = "config"

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"reading.name must be a non-empty string, got {self.name!r}")
        check_choice("reading.smc_law", self.smc_law, ("printed", "equivalent"))
        check_choice("reading.switching_gain", self.switching_gain, ("config", "eq17"))
        check_choice("reading.boundary_layer", self.boundary_layer, ("config", "balance"))
        check_choice("reading.hinf", self.hinf, ("static", "synthesised"))
        check_choice("reading.estimator", self.estimator, ("intuitive", "minimax"))
        for flag in ("hinf_feedforward", "normalise_weights"):
            if not isinstance(getattr(self, flag), bool):
                raise ValueError(f"reading.{flag} must be a bool, got {getattr(self, flag)!r}")
        check_range("reading.switching_margin", self.switching_margin, 0)
        check_range("reading.hinf_scale", self.hinf_scale, 0)
        for f in ("error_scale", "torque_scale", "torque_rate_scale", "disturbance_scale",
                  "pole_radius"):
            check_range(f"reading.{f}", getattr(self, f), 0, lo_open=True)
        check_range("reading.lmi_eps", self.lmi_eps, 0, 1e-2, lo_open=True)
        check_choice("reading.damping", self.damping, ("none", "config"))
        if self.smc_law == "printed" and (self.switching_gain == "eq17"
                                          or self.boundary_layer == "balance"):
            raise ValueError("reading: switching_gain='eq17' and boundary_layer='balance' need "
                             "smc_law='equivalent' (they use J_hat and d_hat)")
        if self.hinf == "static" and self.hinf_feedforward:
            raise ValueError("reading.hinf_feedforward needs hinf='synthesised'")

    def with_(self, **changes: Any) -> Reading:
        """Validated copy with some fields replaced."""
        return replace(self, **changes)


PAPER = Reading(
    name="paper", smc_law="printed", switching_gain="config", boundary_layer="config",
    hinf="static", hinf_feedforward=False, estimator="intuitive", normalise_weights=False,
    damping="none",
)
CORRECTED = Reading(
    name="corrected", smc_law="equivalent", switching_gain="eq17", boundary_layer="balance",
    hinf="synthesised", hinf_feedforward=True, estimator="minimax", normalise_weights=True,
)
#: The two named readings.
READINGS: dict[str, Reading] = {"paper": PAPER, "corrected": CORRECTED}

def reading_plant(study: Study, reading: Reading | str) -> PlantParams:
    """The plant parameters a reading's controllers are designed for and run on.

    ``study.plant`` itself under ``damping = "config"``; the same link with
    zeta = 0 under ``damping = "none"`` (the ``paper`` reading).
    """
    rd = get_reading(reading) if isinstance(reading, str) else reading
    return study.plant.undamped() if rd.damping == "none" else study.plant


def damping_label(plant: PlantParams) -> str:
    """Short text naming a plant's damping assumption, e.g. ``"zeta=0.005 modal"``."""
    if plant.zeta == 0.0:
        return "zeta=0 (undamped)"
    kind = "modal" if plant.damping_model == "modal" else "Kelvin-Voigt"
    return f"zeta={plant.zeta:g} {kind}"


def controller_fields_used(reading: Reading) -> tuple[str, ...]:
    """ControllerParams fields that ``reading`` reads."""
    used = ["lam"]
    if reading.switching_gain == "config":
        used.append("k")
    if reading.boundary_layer == "config":
        used.append("boundary_layer")
    if reading.hinf == "static":
        used += ["K_hinf", "K_multiplies"]
    return tuple(used)


def get_reading(name: str, **overrides: Any) -> Reading:
    """The named reading, optionally with some of its own fields overridden.

    Raises
    ------
    ValueError
        For an unknown name or field, or an invalid value.
    """
    if name not in READINGS:
        raise ValueError(f"unknown reading {name!r}; known: {', '.join(map(repr, READINGS))}")
    allowed = {f.name for f in fields(Reading)} - {"name"}
    bad = sorted(set(overrides) - allowed)
    if bad:
        raise ValueError(f"unknown reading field(s) {', '.join(map(repr, bad))}")
    return READINGS[name].with_(**overrides) if overrides else READINGS[name]


@dataclass(frozen=True)
class Choice:
    """One documented choice: parameter, value, where it comes from, why."""

    parameter: str
    value: str
    source: str
    justification: str


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def choices(reading: Reading, controller: ControllerParams | None = None,
            plant: PlantParams | None = None) -> tuple[Choice, ...]:
    """The reading's choices with values and one-sentence justifications.

    Parameters
    ----------
    reading : Reading
    controller : ControllerParams, optional
        The controller section whose values the reading uses (default: the paper's).
    plant : PlantParams, optional
        The study's plant section (for the damping assumption; default: the paper's).

    Returns
    -------
    tuple of Choice
        Only the parameters that ``reading`` actually uses.
    """
    c = controller or ControllerParams()
    r = reading
    out: list[Choice] = [
        Choice("lam", _fmt(c.lam), "paper Sec. V", "Slope of S = e_dot + lam e (eq. 12) as given."),
        *_smc_choices(r, c),
    ]
    out.append(Choice("estimator", r.estimator,
                      "paper eq. 29" if r.estimator == "intuitive" else "ours (fuzzy issue)",
                      "The intuitive Mamdani design of eq. 29 with the reconstructed Table 2."
                      if r.estimator == "intuitive" else
                      "The minimax-optimal consequents minimise the sup |d - d_hat| that eq. 17 "
                      "charges to k."))
    out += _hinf_choices(r, c)
    out += _weight_and_damping_choices(r, plant or PlantParams())
    return tuple(out)


def _smc_choices(r: Reading, c: ControllerParams) -> list[Choice]:
    """The sliding-mode law: as printed (eq. 16) or the equivalent control of eq. 13."""
    out: list[Choice] = []
    if r.smc_law == "printed":
        out += [
            Choice("smc_law", r.smc_law, "paper eq. 16",
                   "tau_s = S - k sat(S/phi) exactly as printed, although the -k sat term "
                   "opposes the sliding condition of eq. 13."),
            Choice("k", _fmt(c.k), "paper Sec. V", "The paper's k_min = 0.4 from eq. 17."),
            Choice("boundary_layer", _fmt(c.boundary_layer), "paper eq. 16 (ours)",
                   "The paper writes sat(S) with no width, i.e. a unit boundary layer phi = 1 rad/s."),
        ]
    else:
        out += [
            Choice("smc_law", r.smc_law, "ours (eq. 13)",
                   "Equivalent control J_hat (theta_d_ddot + lam e_dot) - d_hat plus a switching "
                   "term +k sat(S/phi) is what eq. 13 yields for J theta_ddot = tau + d and makes "
                   "S dS/dt <= -eta |S| hold outside the layer."),
            Choice("J_hat", "J_rigid = I_h + rho L^3/3 + m L^2", "ours",
                   "The rigid-body inertia is the inertia the hub sees at low frequency, the only "
                   "one a rigid-model sliding law can use."),
            Choice("switching_gain", "eq17", "paper eq. 17",
                   "k > |d - d_hat| is the paper's own rule, evaluated on the sup of the "
                   "estimator error over |theta_dot| <= 1 rad/s and the alpha interval (a 4001-point "
                   "grid refined by Brent's method: an estimate, not a proven bound)."),
            Choice("switching_margin", _fmt(r.switching_margin), "ours",
                   "Eq. 17 is strict, its sup is estimated numerically and it holds only on the rigid "
                   "model and the estimator's universe, so k exceeds it by this relative margin "
                   "(eta of eq. 13)."),
            Choice("boundary_layer", "balance: phi = k / (lam J_hat)", "ours (Slotine & Li 1991)",
                   "The balance condition k / (J_hat phi) = lam gives the boundary-layer dynamics "
                   "of S the same bandwidth lam as the sliding surface, so the layer adds no "
                   "slower pole."),
        ]
    return out


def _hinf_choices(r: Reading, c: ControllerParams) -> list[Choice]:
    """The H-infinity branch: the paper's static gain K or the synthesised controller."""
    out: list[Choice] = []
    if r.hinf == "static":
        out += [
            Choice("K_hinf", _fmt(c.K_hinf), "paper eq. 30", "The paper's ||K|| <= 0.22 (2 for Fig. 6c)."),
            Choice("K_multiplies", c.K_multiplies, "ours",
                   "The paper never says what K multiplies; 'e' is the only signal named in the "
                   "tracking problem and the others ('-theta', 'S', 'e_dot') are a parameter."),
        ]
    else:
        out += [
            Choice("hinf", "synthesised", "ours",
                   "State-feedback H-infinity LMI on the rigid linearised error dynamics with a "
                   "torque-rate penalty, common Lyapunov matrix at both alpha vertices, so the "
                   "bound holds on the whole interval (design/hinf.py)."),
            Choice("hinf_feedforward", _fmt(r.hinf_feedforward), "ours",
                   "With k_s + k_i = 1 a feedforward in one branch only would be scaled by that "
                   "branch's weight; giving both branches J_hat theta_d_ddot - d_hat makes the "
                   "blend act on feedback only."),
            Choice("error_scale", _fmt(r.error_scale) + " rad", "paper Sec. V (as a spec)",
                   "The tracking accuracy the paper claims for its hybrid (0.02 rad), used as the "
                   "design target before any simulation."),
            Choice("torque_scale", _fmt(r.torque_scale) + " N m", "ours",
                   "About the inertia torque J a of the unit sine reference (1.17 N m)."),
            Choice("torque_rate_scale", _fmt(r.torque_rate_scale) + " N m/s", "ours",
                   "torque_scale times the reference frequency 1 rad/s; without a torque-rate "
                   "penalty the optimal PD gains are unbounded (the disturbance is matched)."),
            Choice("disturbance_scale", _fmt(r.disturbance_scale) + " N m", "ours",
                   "Rounded-up size of d on the universe (at most 0.76 N m)."),
            Choice("pole_radius", _fmt(r.pole_radius) + " rad/s", "ours",
                   "The optimiser would push the controller's torque-lag pole to -infinity; 1 / "
                   "derivative_tau of the default 10 ms filter bounds it, since the design model "
                   "omits that filter."),
        ]
        if r.hinf_scale != 1.0:
            out.append(Choice("hinf_scale", _fmt(r.hinf_scale), "ours",
                              "Factor on the synthesised output (Fig. 6c analogue)."))
    return out


def _weight_and_damping_choices(r: Reading, pl: PlantParams) -> list[Choice]:
    """The neuro-fuzzy weights (eq. 20-22, Table 3) and the structural damping assumption."""
    out: list[Choice] = []
    out.append(Choice(
        "normalise_weights", _fmt(r.normalise_weights),
        "paper eq. 20-21" if not r.normalise_weights else "ours",
        "k_s = f_s, k_i = f_i as printed (their sum is not 1)." if not r.normalise_weights else
        "k_s + k_i = 1 makes tau a convex blend of the two laws, so it interpolates rather than "
        "adds their gains."))
    out.append(Choice("weights_rules", "Table 3 (omega_sf: BBBSBBB, omega_if: SSSBSSS)", "paper Table 3",
                      "Eq. 22's omega_sf = omega_if contradicts Table 3; Table 3's opposite rules are "
                      "the only way the two weights can differ."))
    if r.damping == "none":
        out.append(Choice("structural_damping", "zeta = 0", "paper eq. 8-10",
                          "The paper's Euler-Bernoulli link has no damping term; kept as printed."))
    else:
        out.append(Choice("structural_damping", damping_label(pl), "ours (plant.zeta)",
                          "A named assumption: the paper gives none, and with none no controller whose "
                          "rate gain rolls off can stabilise every mode of the anti-damped arm "
                          "(reports/README.md, truncation section); the default 0.5 % is the low end "
                          "of what lightly damped metal structures show."))
    return out
