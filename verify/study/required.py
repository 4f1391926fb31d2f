"""What the study claims for its recommended design: the required certificates.

Fixed here, before any result is seen, and read by both the certificates
stage (to mark rows) and the gate (to check them): the gate derives the set
from this definition, never from the table's ``required`` column.

The recommended design (named by the design stage in ``tables/design.json``,
:func:`design.registry.recommended`) must hold, over the
whole interval alpha in [alpha_min, alpha_max] and under the study's damping
assumption (``plant.zeta``):

* the four continuous-time certificates *for the link with all its modes*
  (:mod:`verify.certify.truncation`): robust stability, the bounded-real bound w -> e,
  QSR dissipativity w -> theta_dot with rho > 0, and the regional circle
  criterion for the exponential term;
* robust stability of the sampled loop the simulator runs
  (:mod:`verify.certify.sampled_certificate`: ZOH at ``simulation.sample_rate_hz``, the
  discrete derivative filter, the controller's exact one-sample map), on the kept
  modes and on the FE link with every one of its modes.
"""

from __future__ import annotations

from design.registry import RECOMMENDED

__all__ = ["COLUMNS", "KINDS", "REQUIRED_KINDS", "required_set"]

#: Columns of tables/certificates.csv, in order.
COLUMNS = ["kind", "certificate", "model", "controller", "reading", "alpha_range", "solver",
           "solver_status", "margin", "float_check", "exact_check", "holds", "required"]

#: Every certificate kind a row can have, with what it means.
KINDS = {
    "robust_stability": "continuous time, kept modes only",
    "bounded_real": "continuous time, kept modes only",
    "qsr_passivity": "continuous time, kept modes only",
    "circle_sector": "continuous time, kept modes only",
    "rigid_robust_stability": "continuous time, rigid link",
    "truncation_robust_stability": "continuous time, kept + every omitted mode",
    "truncation_bounded_real": "continuous time, kept + every omitted mode",
    "truncation_qsr_passivity": "continuous time, kept + every omitted mode",
    "truncation_circle_sector": "continuous time, kept + every omitted mode",
    "sampled_robust_stability": "the sampled loop the simulator runs (kept modes)",
    "sampled_truncation_robust_stability": "the sampled loop the simulator runs, every mode of the FE link",
    "paper_eq26": "the paper's eq. 23-26 argument",
    "paper_eq30": "the paper's eq. 19/30 argument",
}

#: Kinds required of the recommended design.
REQUIRED_KINDS = (
    "truncation_robust_stability",
    "truncation_bounded_real",
    "truncation_qsr_passivity",
    "truncation_circle_sector",
    "sampled_robust_stability",
    "sampled_truncation_robust_stability",
)


def required_set(recommended: str = RECOMMENDED) -> frozenset[tuple[str, str]]:
    """``{(kind, controller label)}`` that must be in the table and hold, for the recommended
    design ``recommended`` (a registry label)."""
    return frozenset((k, recommended) for k in REQUIRED_KINDS)
