"""The robustness margin's search: joint scaling, eigenvalue scan, destabilising case (issue 21).

What :func:`verify.api.robustness_margin` reports, in the manner of MATLAB's ``robstab``: the
uncertain ranges (:class:`UncertainRange`) scaled together by one k; the largest certified k
(bisection, :func:`bisect_margin`); the smallest k at which a scanned point of the scaled box
is not asymptotically stable, refined along its direction to the stability boundary, with the
crossing eigenvalue's frequency (:meth:`MarginSearch.refine`); and a range's physical limit
(:func:`search_limit`: zeta reaches 0 at k = 1 in the paper's study). The loop's stability
here is that of its linearisation (:func:`loop_stability`), continuous-time or, for a
controller without a continuous-time form and for the sampled kind, the sampled loop.
"""

from __future__ import annotations

import dataclasses
import html
import itertools
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from design.controllers import closed_loop_affine
from design.lti import LinearArm
from design.params import ConfigError, PlantParams, Study
from design.plant import FlexibleLink, build_model
from verify.certify.lmi.solver import bisect
from verify.certify.norms import STAB_TOL
from verify.certify.sampled import sampled_closed_loop
from verify.common.progress import bar

#: Levels per plant parameter of the default certificate grid, by the number of plant
#: parameters scaled (more: the box's corners and centre, 2^d + 1 points).
DEFAULT_LEVELS = {1: 5, 2: 3}

__all__ = ["UncertainRange", "Margin", "MarginSearch", "with_interval", "loop_stability", "crossing_frequency",
           "uncertain_ranges", "physical_limit", "search_limit", "check_arguments", "bisect_margin"]


# --------------------------------------------------------------------------- the loop
def with_interval(model: Any, lo: float, hi: float) -> Any:
    """The same arm with the alpha interval [lo, hi] (its disturbance's alpha range); for a
    single alpha (lo = hi) the arm's own range, widened to contain it."""
    d = model.disturbance
    if lo == hi:
        lo, hi = min(lo, d.alpha_min), max(hi, d.alpha_max)
    if (d.alpha_min, d.alpha_max) == (lo, hi):
        return model
    if isinstance(model, LinearArm):
        return LinearArm(model._family, lo, hi, disturbance=d, name=model.name)
    return dataclasses.replace(model, disturbance=dataclasses.replace(d, alpha_min=lo, alpha_max=hi))


def loop_stability(model: Any, ctrl: Any, alphas: Iterable[float], sim) -> tuple[float, float, complex, str]:
    """How far from asymptotic stability the linearised loop is at the worst of ``alphas``.

    Returns ``(measure, alpha, eigenvalue, domain)``: the continuous-time loop
    (:func:`design.controllers.closed_loop_affine`) when the controller has a continuous-time
    form, ``measure = max (Re lambda + STAB_TOL max(1, |lambda|))`` [1/s]; else the sampled
    loop (:func:`verify.certify.sampled.sampled_closed_loop`), ``measure = max |z| - 1 + STAB_TOL``.
    ``measure >= 0``: not asymptotically stable, to within the float tolerance
    (:data:`verify.certify.norms.STAB_TOL`; a mode left undamped by zeta = 0 sits on the axis, and
    rounding must not decide on which side). ``domain`` is ``"s"`` or ``"z"``.
    """
    alphas = [float(a) for a in alphas]
    m = with_interval(model, min(alphas), max(alphas))
    try:
        A0, A1 = closed_loop_affine(m, ctrl)
        evals = ((a, np.linalg.eigvals(A0 + a * A1)) for a in alphas)
        domain = "s"

        def key(lam):
            return np.real(lam) + STAB_TOL * np.maximum(1.0, np.abs(lam))
    except ValueError:  # no continuous-time form (a discrete K with a pole at z = 0)
        if not isinstance(m, FlexibleLink):
            raise
        evals = ((a, np.linalg.eigvals(sampled_closed_loop(m, ctrl, a, sim))) for a in alphas)
        domain = "z"

        def key(lam):
            return np.abs(lam) - 1.0 + STAB_TOL
    worst = (-math.inf, math.nan, complex(math.nan), domain)
    for a, lam in evals:
        if lam.size == 0:
            continue
        k = int(np.argmax(key(lam)))
        if float(key(lam[k])) > worst[0]:
            worst = (float(key(lam[k])), a, complex(lam[k]), domain)
    return worst


def crossing_frequency(eig: complex, domain: str, h: float) -> float:
    """[rad/s] of an eigenvalue on (or just past) the stability boundary."""
    if domain == "s":
        return abs(eig.imag)
    return abs(math.atan2(eig.imag, eig.real)) / h


# --------------------------------------------------------------------------- the margin
@dataclass(frozen=True)
class UncertainRange:
    """One uncertain parameter's unit range (scaling 1) about its nominal value.

    At scaling k the range is ``[nominal - k (nominal - lo), nominal + k (hi - nominal)]``.
    """

    name: str
    nominal: float
    lo: float
    hi: float

    def value(self, k: float, u: float) -> float:
        """The value at scaling ``k`` and normalised coordinate ``u`` in [-1, 1]."""
        return self.nominal + k * u * ((self.hi - self.nominal) if u >= 0 else (self.nominal - self.lo))

    def range_at(self, k: float) -> tuple[float, float]:
        """The range at scaling ``k``."""
        return self.value(k, -1.0), self.value(k, 1.0)


@dataclass(frozen=True)
class Margin:
    """The robustness margin of one certificate over several uncertain ranges scaled jointly
    (:func:`robustness_margin`), as MATLAB's ``robstab`` reports a stability margin.

    Attributes
    ----------
    kind : str
        The certificate.
    parameters : tuple of str
    lower : float
        The certificate holds with every range scaled by ``lower`` at once (k = 1: the study's
        ranges): a proof over alpha; over plant parameters a grid (:attr:`method`).
    upper : float
        The smallest scaling at which a *destabilising case was found*: the linearised loop
        is not asymptotically stable at :attr:`destabilising` (within ``tol`` / 8 of the
        crossing along that direction); ``inf`` if none was found up to :attr:`searched`.
    not_certified : float
        The smallest scaling tried at which the certificate does not hold (no destabilising
        case needed): the bisection's upper bracket, ``lower < not_certified <= lower + tol``;
        ``inf`` if it held up to the largest scaling allowed.
    ranges : tuple of UncertainRange
        The unit ranges.
    destabilising : dict or None
        Parameter -> value of the destabilising case at ``upper`` (``robstab``'s ``wcu``).
    critical_frequency : float or None
        Where its eigenvalue crosses the stability boundary [rad/s] (the imaginary axis, or
        the unit circle for the sampled kind: ``|angle z| f_s``); 0 for a real eigenvalue.
    limited_by : str
        Why the search stopped below ``max_scale``: a range reaches its parameter's
        physical bound (zeta's reaches 0 at k = 1 in the paper's study); when ``lower`` is
        that limit, it is not a stability limit. '' if nothing stopped it.
    searched : float
        The largest scaling searched (``max_scale`` or the physical limit).
    method, controller, model : str
    """

    kind: str
    parameters: tuple[str, ...]
    lower: float
    upper: float
    not_certified: float
    ranges: tuple[UncertainRange, ...]
    destabilising: dict | None
    critical_frequency: float | None
    limited_by: str
    searched: float
    method: str
    controller: str
    model: str

    def to_pandas(self) -> pd.DataFrame:
        """One row per parameter: its unit range, the range certified (at ``lower``) and its
        destabilising value, beside the joint margins."""
        rows = []
        for r in self.ranges:
            clo, chi = r.range_at(self.lower)
            rows.append({"parameter": r.name, "kind": self.kind, "lower": self.lower, "upper": self.upper,
                         "not_certified": self.not_certified, "nominal": r.nominal, "lo": r.lo, "hi": r.hi,
                         "certified_lo": clo, "certified_hi": chi,
                         "destabilising": (self.destabilising or {}).get(r.name, math.nan),
                         "critical_frequency": (math.nan if self.critical_frequency is None
                                                else self.critical_frequency),
                         "limited_by": self.limited_by, "method": self.method})
        return pd.DataFrame(rows)

    def summary(self) -> str:
        """robstab-style sentences."""

        def pct(k: float) -> str:
            return f"{100 * k:.4g}%"

        joint = ", ".join(self.parameters)
        out = [f"{self.kind} of {self.controller!r} on {self.model}; uncertain, scaled jointly about their "
               f"nominal values: {joint}."]
        if self.lower > 0:
            out.append(f"The certificate holds for up to {pct(self.lower)} of the modeled uncertainty "
                       f"(scaling {self.lower:.4g}).")
        else:
            out.append("The certificate does not hold even for a small fraction of the modeled uncertainty.")
        if self.limited_by and self.lower >= self.searched:
            out.append(f"That is a physical limit, not a stability limit: {self.limited_by}.")
        elif self.limited_by:
            out.append(f"The search stops at {pct(self.searched)}: {self.limited_by}.")
        if math.isfinite(self.upper) and self.destabilising:
            vals = ", ".join(f"{k} = {v:.5g}" for k, v in self.destabilising.items())
            boundary = "the unit circle" if self.kind == "sampled_robust_stability" else "the imaginary axis"
            out.append(f"There is a destabilising case at {pct(self.upper)} of the modeled uncertainty: "
                       f"{vals}; a pole reaches {boundary} at {self.critical_frequency:.4g} rad/s.")
        elif math.isfinite(self.not_certified):
            out.append(f"From {pct(self.not_certified)} on the certificate fails, but no destabilising case "
                       f"was found up to {pct(self.searched)} (the certificate's conservatism there, or an "
                       "instability between the points searched).")
        else:
            out.append(f"No destabilising case was found up to {pct(self.searched)}.")
        out.append(f"Method: {self.method}.")
        return "\n".join(out)

    def __repr__(self) -> str:
        return self.summary()

    def _repr_html_(self) -> str:
        body = "".join(f"<p>{html.escape(s)}</p>" for s in self.summary().split("\n"))
        return body + self.to_pandas().drop(columns=["method", "limited_by", "kind"]).to_html(index=False)


def unit_range(p: str, uncertain: Mapping, model: FlexibleLink) -> UncertainRange:
    u = uncertain[p]
    if u.distribution == "normal":  # unbounded: the 3-sigma range
        lo, hi = u.mean - 3 * u.std, u.mean + 3 * u.std
    else:
        lo, hi = u.support
    nom = float(getattr(model.plant, p))
    return UncertainRange(p, nom, min(lo, nom), max(hi, nom))


def physical_limit(plant: PlantParams, r: UncertainRange, max_scale: float) -> tuple[float, str]:
    """The largest scaling <= max_scale at which both ends of ``r`` are valid plant values,
    and why it stops there ('' if it does not)."""

    def why(k: float) -> str:
        try:
            for v in r.range_at(k):
                dataclasses.replace(plant, **{r.name: float(v)})
        except ConfigError as exc:
            return str(exc)
        return ""

    if not why(max_scale):
        return max_scale, ""
    k0 = r.nominal / (r.nominal - r.lo) if r.nominal > r.lo >= 0 else math.nan  # the low end reaches 0
    if math.isfinite(k0) and 0 < k0 < max_scale and not why(k0):
        good, bad = k0, min(max_scale, k0 * (1 + 1e-3))
    else:
        good, bad = bisect(lambda k: not why(k), 0.0, max_scale, max_iter=200,
                           stop=lambda g, b: b - g <= 1e-12 * max(1.0, b))
    reached = "reaches 0" if math.isfinite(k0) and abs(good - k0) <= 1e-9 * k0 else "leaves its valid range"
    extra = " (the damping reaches 0)" if r.name == "zeta" and reached == "reaches 0" else ""
    return good, (f"the range of {r.name} {reached} at scaling {good:.4g}{extra}; beyond it: {why(bad)}")


def check_arguments(max_scale: Any, tol: Any, n_grid: Any, n_scan: Any) -> None:
    """Raise ValueError naming the first bad argument of the search."""
    for nm, v in (("max_scale", max_scale), ("tol", tol)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
            raise ValueError(f"{nm} must be a finite number > 0, got {v!r}")
    if not tol < max_scale:
        raise ValueError(f"tol must be below max_scale = {max_scale!r}, got {tol!r}")
    if n_grid is not None and (isinstance(n_grid, bool) or not isinstance(n_grid, int) or n_grid < 2):
        raise ValueError(f"n_grid must be None (corners and centre) or an integer >= 2, got {n_grid!r}")
    if isinstance(n_scan, bool) or not isinstance(n_scan, int) or n_scan < 0:
        raise ValueError(f"n_scan must be an integer >= 0, got {n_scan!r}")


def uncertain_ranges(model: Any, study: Study, parameters: Sequence[str] | None) -> tuple[UncertainRange, ...]:
    """The unit ranges of ``parameters`` (default alpha and every plant field of
    ``study.montecarlo.uncertain``): alpha about its interval's centre, a plant parameter
    about the model's value (the range widened to contain it).

    Raises
    ------
    ValueError
        For repeated names, none, or a name without a range (or a plant parameter on a
        model that is not the study's flexible link).
    """
    uncertain = {p.name: p for p in study.montecarlo.uncertain if p.name != "alpha"}
    names = list(parameters) if parameters is not None else ["alpha", *uncertain]
    if not names or len(set(names)) != len(names):
        raise ValueError(f"parameters must be distinct names, at least one, got {names!r}")
    d = model.disturbance
    ranges = []
    for p in names:
        if p == "alpha":
            ranges.append(UncertainRange("alpha", 0.5 * (d.alpha_min + d.alpha_max), d.alpha_min, d.alpha_max))
        elif p in uncertain and isinstance(model, FlexibleLink):
            ranges.append(unit_range(p, uncertain, model))
        else:
            raise ValueError(f"parameter {p!r} has no range: use 'alpha' or one of "
                             f"{sorted(uncertain)} (montecarlo.uncertain) on the study's model")
    return tuple(ranges)


def search_limit(plant: PlantParams | None, ranges: Iterable[UncertainRange], max_scale: float
                 ) -> tuple[float, str]:
    """The largest scaling the search may try (``max_scale`` or the first physical limit) and why."""
    cap, why = float(max_scale), ""
    for r in ranges:
        k, reason = physical_limit(plant, r, float(max_scale))
        if k < cap:
            cap, why = k, reason
    return cap, why


def bisect_margin(search: MarginSearch, cap: float, tol: float, *, progress: bool | None
                  ) -> tuple[float, float]:
    """(lower, not_certified) by bisection on ``search.certified`` in [tol, cap]; then, if no
    destabilising case was met, a scan up to ``cap`` for one (recorded in ``search.hits``)."""
    n_steps = 2 + max(0, math.ceil(math.log2(max(cap - tol, tol) / tol)))
    with bar(n_steps, f"robustness margin ({search.kind})", progress=progress, unit="scaling") as pbar:
        def ok(k: float) -> bool:
            pbar.set_postfix_str(f"k = {k:.4g}")
            good = search.certified(k)
            pbar.update()
            return good

        if cap <= tol:
            lower, not_cert = 0.0, cap
        elif ok(cap):
            lower, not_cert = cap, math.inf
        elif not ok(tol):
            lower, not_cert = 0.0, tol
        else:
            lower, not_cert = bisect(ok, tol, cap, max_iter=200, stop=lambda g, b: b - g <= tol)
        if not search.hits and math.isfinite(not_cert):
            for k in not_cert * (cap / not_cert) ** np.linspace(0.0, 1.0, 6):
                if search.scan(float(k)) is not None:
                    break
    return float(lower), float(not_cert)


class MarginSearch:
    """The certificate and the eigenvalue scan at one scaling (:func:`verify.api.robustness_margin`).

    ``certify_at(model, alpha_lo, alpha_hi)`` says whether the certificate holds for one plant
    over one alpha interval.
    """

    def __init__(self, model: Any, ctrl: Any, study: Study, kind: str, ranges: tuple[UncertainRange, ...],
                 n_grid: int | None, n_scan: int, certify_at: Callable[[Any, float, float], bool]) -> None:
        self.model, self.ctrl, self.study, self.kind, self.ranges = model, ctrl, study, kind, ranges
        self.certify_at = certify_at
        self.plant_ranges = [r for r in ranges if r.name != "alpha"]
        self.alpha = next((r for r in ranges if r.name == "alpha"), None)
        self.sampled = kind == "sampled_robust_stability"
        self.h = 1.0 / float(study.simulation.sample_rate_hz)
        self._models: dict[tuple[float, ...], Any] = {}
        self.hits: list[tuple[float, np.ndarray]] = []  # (scaling, normalised direction) found unstable
        dim = len(ranges)
        corners = [np.array(c, float) for c in itertools.product((-1.0, 1.0), repeat=dim)] if dim <= 10 else []
        extra: list[np.ndarray] = []
        if n_scan:
            from scipy.stats import qmc

            m = math.ceil(math.log2(n_scan))
            extra = list(2.0 * qmc.Sobol(dim, scramble=True, seed=0).random_base2(m)[:n_scan] - 1.0)
        if dim == 1 and n_scan:
            extra = [np.array([u]) for u in np.linspace(-1.0, 1.0, n_scan)]
        self.scan_dirs = [np.zeros(dim), *corners, *extra]
        n_plant = len(self.plant_ranges)
        if n_grid is None:  # the default: 5 levels of one parameter, 3 of two, else corners and centre
            n_grid = DEFAULT_LEVELS.get(n_plant)
        self.n_grid = n_grid
        levels = [-1.0, 1.0] if n_grid is None else list(np.linspace(-1.0, 1.0, n_grid))
        grid = [np.array(c) for c in itertools.product(levels, repeat=n_plant)]
        if n_grid is None:
            grid = [np.zeros(n_plant), *grid] if self.plant_ranges else [np.zeros(0)]
        if len(grid) > 512:
            raise ValueError(f"the certificate grid has {len(grid)} points (n_grid = {n_grid} levels for "
                             f"{len(self.plant_ranges)} plant parameters); allowed at most 512: lower n_grid "
                             "or choose fewer parameters")
        self.grid = grid

    def method(self) -> str:
        parts = []
        if self.alpha is not None:
            parts.append("the certificate over the whole scaled alpha interval (a proof: the loop is affine "
                         "in alpha)")
        if self.plant_ranges:
            where = "its corners and centre" if self.n_grid is None else f"{self.n_grid} levels of each"
            where = where if len(self.plant_ranges) > 1 or self.n_grid is None else f"{self.n_grid} levels"
            parts.append(f"at {len(self.grid)} points of the scaled box of "
                         f"{', '.join(r.name for r in self.plant_ranges)} ({where}: a grid, not a proof between "
                         "its points)")
        parts.append(f"no loss of stability at {len(self.scan_dirs)} points scanned (eigenvalues of the "
                     f"{'sampled' if self.sampled else 'linearised'} loop)")
        return "; ".join(parts)

    def _arm(self, plant_values: tuple[float, ...]) -> Any:
        if not self.plant_ranges:
            return self.model
        key = tuple(round(v, 15) for v in plant_values)
        if key not in self._models:
            m = self.model
            disc = dataclasses.replace(self.study.discretisation, n_elements=m.n_elements,
                                       n_modes=m.n_modes, basis=m.basis)
            p = dataclasses.replace(m.plant, **{r.name: float(v) for r, v in
                                                zip(self.plant_ranges, plant_values, strict=True)})
            self._models[key] = build_model(p, m.disturbance, disc)
        return self._models[key]

    def _alpha_interval(self, k: float) -> tuple[float, float]:
        d = self.model.disturbance
        return self.alpha.range_at(k) if self.alpha is not None else (d.alpha_min, d.alpha_max)

    def _split(self, k: float, u: np.ndarray) -> tuple[tuple[float, ...], float | None]:
        vals = {r.name: r.value(k, float(x)) for r, x in zip(self.ranges, u, strict=True)}
        return tuple(vals[r.name] for r in self.plant_ranges), vals.get("alpha")

    def measure(self, k: float, u: np.ndarray) -> tuple[float, complex, str, float]:
        """``(measure, eigenvalue, domain, alpha)`` at scaling k in direction u (measure >= 0:
        not asymptotically stable): at the direction's alpha when alpha is scaled, else at
        5 points of the alpha interval. A plant the model cannot be built for is no evidence
        either way (measure -inf; the certificate grid refuses it)."""
        plant_values, a = self._split(k, u)
        try:
            m = self._arm(plant_values)
        except ConfigError:
            return -math.inf, complex(math.nan), "s", math.nan
        lo, hi = self._alpha_interval(k)
        alphas = [a] if a is not None else list(np.linspace(lo, hi, 5))
        m = with_interval(m, min(alphas + [lo]), max(alphas + [hi]))
        if not self.sampled:
            meas, a_w, eig, dom = loop_stability(m, self.ctrl, alphas, self.study.simulation)
            return meas, eig, dom, a_w
        worst = (-math.inf, complex(math.nan), "z", math.nan)
        for x in alphas:  # the sampled kind: the sampled loop itself
            lam = np.linalg.eigvals(sampled_closed_loop(m, self.ctrl, x, self.study.simulation))
            z = complex(lam[int(np.argmax(np.abs(lam)))])
            if abs(z) - 1.0 + STAB_TOL > worst[0]:
                worst = (abs(z) - 1.0 + STAB_TOL, z, "z", x)
        return worst

    def scan(self, k: float) -> np.ndarray | None:
        """The first scanned direction that is not asymptotically stable at scaling k (recorded)."""
        for u in self.scan_dirs:
            if self.measure(k, u)[0] >= 0:
                self.hits.append((k, u))
                return u
        return None

    def certified(self, k: float) -> bool:
        if self.scan(k) is not None:
            return False
        lo, hi = self._alpha_interval(k)
        for g in self.grid:
            vals = tuple(r.value(k, float(x)) for r, x in zip(self.plant_ranges, g, strict=True))
            try:
                m = self._arm(vals)
            except ConfigError:
                return False  # out of the parameter's valid range, or the mesh does not resolve the mode
            if not self.certify_at(m, lo, hi):
                return False
        return True

    def refine(self, tol: float) -> tuple[float, dict | None, float | None]:
        """(upper, destabilising values, critical frequency) from the smallest recorded hit."""
        if not self.hits:
            return math.inf, None, None
        k_bad, u = min(self.hits, key=lambda h: h[0])
        if self.measure(0.0, u)[0] >= 0:
            k_bad = 0.0
        else:
            _, k_bad = bisect(lambda k: self.measure(k, u)[0] < 0, 0.0, k_bad, max_iter=200,
                              stop=lambda g, b: b - g <= tol)
        meas, eig, dom, a = self.measure(k_bad, u)
        plant_values, _ = self._split(k_bad, u)
        # alpha always: the scaled one, or where in the (unscaled) interval the loop is unstable
        point = {"alpha": a, **{r.name: v for r, v in zip(self.plant_ranges, plant_values, strict=True)}}
        freq = crossing_frequency(eig, dom, self.h) if math.isfinite(eig.real) else None
        return float(k_bad), point, freq
