"""What a certificate row says: its text, rendered from printed fields, one template per kind.

The certificates stage and :mod:`verify.certify.truncation` render every text of a row
that holds with :func:`render` from a dict of *fields* -- the printed bounds
(:mod:`verify.certify.bounds`, rounded outward) and a few words -- and store the fields in
the row's proof artefact (:mod:`verify.certify.proofs`). The gate renders them again and
compares with the table, then checks each bound field against the proof it
stands for; so an edited number in a table is a mismatch, and a number in a text
is either proved (``PROVED`` fields) or a labelled diagnostic.

Field values are strings; numbers are as printed (``"0.29312496"``).
"""

from __future__ import annotations

from collections.abc import Mapping

__all__ = ["KINDS", "render", "truncation_head", "SUB_INTERVAL_NAME", "NOT_HOLD"]

#: Separator of the reason a row does not hold.
NOT_HOLD = " -- does not hold: "

WHICH = {"quadratic_stability": "common quadratic Lyapunov function",
         "pdlf_stability": "parameter-dependent Lyapunov function P0 + alpha P1"}


def _robust(f: Mapping[str, str]) -> str:
    return f"robust stability for every alpha in the interval: {f['which']}, margin t = {f['t']}"


def _bounded(f: Mapping[str, str]) -> str:
    return (f"bounded-real lemma w -> e: ||T_we||_inf < gamma = {f['gamma']} for every alpha "
            f"(sup over {f['n_grid']} alphas of hinf_norm: {f['norm']})")


def _qsr(f: Mapping[str, str]) -> str:
    return (f"QSR dissipativity w -> theta_dot, supply theta_dot w - rho theta_dot^2 + nu w^2 "
            f"(output-feedback passivity index rho = {f['rho']}, nu = {f['nu']}): implies "
            f"finite L2 gain w -> theta_dot <= {f['gain']} and stability under any extra hub "
            f"anti-damping k with k + nu k^2 <= rho")


def _circle(f: Mapping[str, str]) -> str:
    level = (f", invariant ellipsoid z'Pz <= {f['level']} (z = T^-1 x)" if f.get("level") else "")
    return (f"circle criterion, REGIONAL (|theta_dot| <= {f['r']} rad/s, linearised "
            f"controller): phi = b (exp(-alpha theta_dot) - 1 + alpha theta_dot) in sector "
            f"[{f['k1']}, {f['k2']}] for every alpha{level}; largest certified symmetric sector "
            f"kappa = {f['kappa']}")


def truncation_head(kind: str, f: Mapping[str, str]) -> str:
    """``"truncation-robust <kind>: N = ... (residual passivity index >= delta = ...)"``."""
    return (f"truncation-robust {kind.replace('_', ' ')} (continuous-time idealisation: the "
            f"controller's continuous linearisation): N = {f['N']} kept modes + every other mode of "
            f"the FE link (residual passivity index proven >= {f.get('delta_proven', f['delta'])} N m s/rad, "
            f"every mode enclosed, posed at delta = {f['delta']}, {f['damping']})")


def _t_robust(f: Mapping[str, str]) -> str:
    return (f"the kept loop is dissipative w.r.t. v y_r + delta v^2, so V + E_residual "
            f"decreases: asymptotically stable for every alpha in [{f['lo']}, {f['hi']}] "
            f"(kept loop needs an index nu* = {f['nu_star']})")


def _t_bounded(f: Mapping[str, str]) -> str:
    return (f"||T_we||_inf < gamma = {f['gamma']} for every alpha (supply "
            f"gamma^2 w^2 - e^2 + lambda (v y_r + delta v^2))")


def _t_qsr(f: Mapping[str, str]) -> str:
    return (f"QSR dissipativity w -> theta_dot (total hub rate), supply theta_dot w - "
            f"rho theta_dot^2 + nu w^2 with rho = {f['rho']}, nu = {f['nu']}: L2 gain "
            f"w -> theta_dot <= {f['gain']}")


def _t_circle(f: Mapping[str, str]) -> str:
    level = f", invariant set z'Pz + lambda E_residual <= {f['level']}" if f.get("level") else ""
    return (f"circle criterion, REGIONAL (|theta_dot| <= {f['r']} rad/s): phi = b (exp(-alpha "
            f"theta_dot) - 1 + alpha theta_dot) in [{f['k1']}, {f['k2']}] for every alpha{level}")


_TRUNCATION = {"robust_stability": _t_robust, "bounded_real": _t_bounded,
               "qsr_passivity": _t_qsr, "circle_sector": _t_circle}
#: The bound a split truncation certificate reports as its worst over the sub-intervals.
SUB_INTERVAL_NAME = {"bounded_real": "gamma", "qsr_passivity": "rho", "robust_stability": "nu*",
                     "circle_sector": ""}


def _truncation(kind: str, f: Mapping[str, str]) -> str:
    head = truncation_head(kind, f)
    body = _TRUNCATION[kind](f)
    k = int(f.get("pieces", "1"))
    if k == 1:
        return f"{head}: {body}"
    name = SUB_INTERVAL_NAME[kind]
    text = (f"truncation-robust {kind.replace('_', ' ')}: on {k} sub-intervals of alpha, each with its "
            f"own storage (for every constant alpha in [{f['alpha_min']}, {f['alpha_max']}]); worst "
            f"over them: " + (f"{name} = {f['worst']}" if name else ""))
    if kind == "circle_sector":
        text += f" -- {head.split(': ', 1)[1]}: {body}"
    return text


def _sampled(f: Mapping[str, str]) -> str:
    return (f"sampled-data robust stability at {f['fs']} Hz (ZOH, discrete derivative filter, "
            f"the controller's exact one-sample map) of the kept-mode loop the simulator runs, "
            f"for every alpha in the interval: {f['cells']} alpha cells, each with its own Lyapunov "
            f"matrix, exactly checked at both ends with the one-sample map's curvature bounded in ball "
            f"arithmetic (largest spectral radius at a cell centre {f['spectral_radius']}, growth "
            f"rate {f['growth_rate']} 1/s)")


def _sampled_tail(f: Mapping[str, str]) -> str:
    return (f"sampled-data robust stability at {f['fs']} Hz (ZOH, discrete derivative filter, the "
            f"controller's exact one-sample map) on the FE link with every mode ({f['n_elements']} "
            f"elements, {f['n_modes']} flexible modes), for every alpha in the interval: modes 1.."
            f"{f['n_kept']} kept exactly (enclosed in ball arithmetic), the other {f['n_tail']} "
            f"(sum theta_i^2 <= {f['s_r']} 1/(kg m^2), omega >= {f['omega_m']} rad/s, zeta omega >= "
            f"{f['sigma_m']} 1/s) bounded in each cell by a small gain with proven constants; "
            f"{f['cells']} alpha cells, each exactly checked at both ends (largest spectral radius at a "
            f"cell centre {f['spectral_radius']}, growth rate {f['growth_rate']} 1/s)")


#: Row kinds that have a text template (and so a proof): kind -> renderer.
KINDS = {
    "robust_stability": _robust,
    "rigid_robust_stability": _robust,
    "bounded_real": _bounded,
    "qsr_passivity": _qsr,
    "circle_sector": _circle,
    **{f"truncation_{k}": (lambda f, k=k: _truncation(k, f)) for k in _TRUNCATION},
    "sampled_robust_stability": _sampled,
    "sampled_truncation_robust_stability": _sampled_tail,
}


def render(kind: str, fields: Mapping[str, str]) -> str:
    """The certificate text of a holding row of ``kind`` from its printed fields.

    Raises
    ------
    KeyError
        For a kind without a template or a missing field (the gate reports it).
    """
    if kind not in KINDS:
        raise KeyError(f"no certificate text for kind {kind!r}")
    return KINDS[kind](fields)
