"""Parameters of the study as frozen, validated dataclasses.

Every default is the paper's value (Kharabian & Mirinejad, IEEE Access 2020,
eq. 27-31) unless its comment says the paper is silent and names our choice.
A whole study is a :class:`Study`; :func:`load_config` builds one from TOML,
rejecting unknown sections and keys.

All quantities are SI: kg, m, s, rad, N m.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "ConfigError",
    "PlantParams",
    "DisturbanceParams",
    "DiscretisationParams",
    "FuzzyParams",
    "WeightingParams",
    "ControllerParams",
    "SimulationParams",
    "SweepParams",
    "CertificateParams",
    "DesignParams",
    "UncertainParam",
    "MonteCarloParams",
    "ClusterParams",
    "DISTRIBUTIONS",
    "Study",
    "load_config",
    "study_from_dict",
]


class ConfigError(ValueError):
    """A parameter is missing, unknown, of the wrong type or out of range."""


#: Largest number of controller samples in one simulated run (memory guard).
MAX_SAMPLES = 2e6
#: Largest number of integration steps (samples times sub-steps) in one run:
#: a run of the default study takes 2e4; 1e8 would take hours (time guard).
MAX_STEPS = 2e7
#: Highest natural frequency of a kept flexible mode [rad/s]. The model holds
#: omega^2 beside the O(1) rigid-body terms in double precision: at 1e6 rad/s
#: (omega^2 = 1e12) only 4 of the rigid dynamics' 16 digits survive.
MAX_MODE_FREQUENCY = 1e6
#: Largest fuzzy design grid (grid_theta_dot * grid_alpha points). The fuzzy
#: stage needs about 7 kB and 0.2 ms per point (measured: 1.6 GB and 45 s for
#: 201 x 1001), so the limit is about 3.5 GB and 2 minutes.
MAX_GRID_POINTS = 5e5
#: Largest sweep (n_alpha * integration steps per run). The sweep costs about
#: 5 us per alpha value and step for all its controllers together (measured:
#: 36 values of 2000 steps in 0.37 s); the default is 201 * 2e4 = 4e6 steps,
#: the limit about 10 minutes.
MAX_SWEEP_STEPS = 1e8
#: Most flexible modes kept. Every mode adds two states to each LMI of the
#: certificates stage, whose time grows about like N^4 (measured on this
#: machine: 17 s at 4 modes, 40 s at 8, 570 s at 16).
MAX_MODES = 12
#: Largest tip-to-link mass ratio m / (rho L). The exact characteristic
#: equations that check the FE model (verify/certify/beam_exact.py) hold the ratio
#: beside O(1) terms: at 3e5 they still agree with the FE model to its own
#: 7e-5, at 1e6 the pinned one skips modes 3-5 (measured); 1e5 keeps a margin.
#: A tip 1e5 times heavier than its link is a massless spring anyway.
MAX_MASS_RATIO = 1e5
#: Smallest hub inertia over the link's (rho L^3 / 3 + m L^2, about the joint). The hub's
#: inertia enters the FE mass matrix beside the link's contribution to the hub's entry:
#: below 1e-12 of it fewer than 4 of its 16 digits survive, and the model is the
#: massless-hub limit whatever the value (measured: the pinned modes agree with the
#: exact characteristic equation to 5e-5 from I_h = 1e-8 down to 1e-320, and below 1e-10
#: move by less than 1e-7).
MIN_HUB_RATIO = 1e-12
#: Safety factor of the two feasibility bounds of :class:`Study` (the disturbance's
#: alpha-dependent anti-damping against the design's largest rate gain, the torque
#: noise against the rms limits): each is a necessary condition of the rigid loop, so a
#: configuration is refused only when it lies this many times beyond it.
FEASIBILITY_FACTOR = 10.0

# --------------------------------------------------------------------------- checks
def _finite(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{name} must be a real number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(f"{name} must be finite, got {value!r}")
    return v


def check_range(
    name: str,
    value: Any,
    lo: float = -math.inf,
    hi: float = math.inf,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    unit: str = "",
) -> float:
    """Return ``value`` as float, or raise :class:`ConfigError` naming the range.

    Parameters
    ----------
    name : str
        Dotted parameter name used in the message (``plant.I_h``).
    value : Any
        The value to check; bool, NaN and infinities are rejected.
    lo, hi : float
        Bounds of the allowed interval.
    lo_open, hi_open : bool
        Whether the corresponding bound is excluded.
    unit : str
        Unit printed after the range.
    """
    v = _finite(name, value)
    below = v <= lo if lo_open else v < lo
    above = v >= hi if hi_open else v > hi
    if below or above:
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        u = f" {unit}" if unit else ""
        raise ConfigError(f"{name} must be in {lb}{lo:g}, {hi:g}{rb}{u}, got {value!r}")
    return v


def check_sequence(name: str, value: Any, what: str) -> tuple:
    """Return ``value`` as a tuple if it is a list or tuple, else raise :class:`ConfigError`.

    ``what`` describes the expected value for the message (``"a list of 7 integers"``).
    """
    if isinstance(value, (list, tuple)):
        return tuple(value)
    raise ConfigError(f"{name} must be {what}, got {value!r}")


def check_int(name: str, value: Any, lo: int, hi: int | None = None) -> int:
    """Return ``value`` as int in ``[lo, hi]`` or raise :class:`ConfigError`."""
    if isinstance(value, bool) or not isinstance(value, int):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise ConfigError(f"{name} must be an integer, got {value!r}")
    if value < lo or (hi is not None and value > hi):
        rng = f"[{lo}, {hi}]" if hi is not None else f">= {lo}"
        raise ConfigError(f"{name} must be an integer in {rng}, got {value!r}")
    return int(value)


def check_choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    """Return ``value`` if it is one of ``choices``, else raise :class:`ConfigError`."""
    if value not in choices:
        raise ConfigError(f"{name} must be one of {', '.join(map(repr, choices))}, got {value!r}")
    return value


# --------------------------------------------------------------------------- sections
@dataclass(frozen=True)
class PlantParams:
    """Single-link flexible manipulator (paper eq. 27, Table 1).

    Attributes
    ----------
    I_h : float
        Hub inertia [kg m^2].
    EI : float
        Bending stiffness of the link [N m^2].
    rho : float
        Mass per unit length of the link [kg/m].
    m : float
        Tip (payload) mass [kg]; point mass, no rotary inertia.
    L : float
        Link length [m].
    zeta : float
        Structural damping ratio of the link's flexible modes [-] (the damping
        *assumption*; the paper gives none). With ``damping_model = "modal"``
        every flexible mode of the hub-beam system has damping ratio ``zeta``;
        with ``"kelvin_voigt"`` mode i has ``zeta * omega_i / omega_1`` (a
        strain-rate, stiffness-proportional damping). Which readings use it is
        fixed by :attr:`design.readings.Reading.damping`: the ``paper`` reading
        keeps the undamped beam as printed (zeta = 0).
        Default 0.005: the low end of the 0.5-2 % viscous damping ratio usually
        assumed for lightly damped metal structures (e.g. Gawronski, *Advanced
        Structural Dynamics and Active Control of Structures*, Springer 2004,
        Sec. 1; Adhikari, *J. Sound Vib.* 293, 2006), taken at its low end
        because the link is one monolithic piece with no bolted joints along it.
    damping_model : str
        ``"modal"`` (constant ratio, default) or ``"kelvin_voigt"``. Constant
        modal damping is the cautious choice for the truncation certificates:
        Kelvin-Voigt damping grows with frequency without bound (mode 10 of the
        paper's link would have 580 times the damping ratio of mode 1), which
        measured metal structures do not show, and would make the omitted modes
        look far better damped than they are.
    """

    I_h: float = 0.5
    EI: float = 2.0
    rho: float = 0.2
    m: float = 0.6
    L: float = 1.0
    zeta: float = 0.005
    damping_model: str = "modal"

    def __post_init__(self) -> None:
        check_range("plant.I_h", self.I_h, 0, lo_open=True, unit="kg m^2")
        EI = check_range("plant.EI", self.EI, 0, lo_open=True, unit="N m^2")
        rho = check_range("plant.rho", self.rho, 0, lo_open=True, unit="kg/m")
        m = check_range("plant.m", self.m, 0, unit="kg")
        # 1 km: far beyond any manipulator link (the Shuttle arm is 15 m), and
        # rho L^3, L^4 stay far from overflow
        L = check_range("plant.L", self.L, 0, 1e3, lo_open=True, unit="m")
        check_range("plant.zeta", self.zeta, 0, 1, hi_open=True)
        check_choice("plant.damping_model", self.damping_model, ("modal", "kelvin_voigt"))
        J_link = rho * L**3 / 3.0 + m * L**2
        if not self.I_h >= MIN_HUB_RATIO * J_link:
            raise ConfigError(
                f"plant.I_h = {self.I_h!r} kg m^2 must be >= {MIN_HUB_RATIO:.0e} times the link's inertia "
                f"about the joint (rho L^3 / 3 + m L^2 = {J_link:.4g} kg m^2), i.e. >= "
                f"{MIN_HUB_RATIO * J_link:.3g} kg m^2: below it the hub's inertia is lost in the rounding "
                "of the link's share of the hub's mass-matrix entry (the model is the massless-hub limit)"
            )
        mu = m / (rho * L)
        if not mu <= MAX_MASS_RATIO:
            raise ConfigError(
                f"plant.m / (plant.rho * plant.L) = {mu:.3g} (tip mass over link mass) must be <= "
                f"{MAX_MASS_RATIO:.0e}: beyond it the beam's characteristic equations lose their roots "
                f"in double precision (plant.m = {self.m!r} kg, plant.rho = {self.rho!r} kg/m, "
                f"plant.L = {self.L!r} m)"
            )
        # the first clamped mode lies at 3.516 times this scale without tip mass and
        # lower with one; the highest kept mode is bounded with n_modes in Study
        scale = math.sqrt(EI / rho) / L**2
        if not scale <= MAX_MODE_FREQUENCY:
            raise ConfigError(
                f"sqrt(plant.EI / plant.rho) / plant.L^2 = {scale:.3g} rad/s (the link's modal "
                f"frequency scale) must be <= {MAX_MODE_FREQUENCY:.0e} rad/s: the model holds omega^2 "
                "beside O(1) rigid-body terms, and above 1e6 rad/s fewer than 4 of their 16 digits survive "
                f"(plant.EI = {self.EI!r} N m^2, plant.rho = {self.rho!r} kg/m, plant.L = {self.L!r} m)"
            )

    def undamped(self) -> PlantParams:
        """The same link with no structural damping (zeta = 0)."""
        return replace(self, zeta=0.0)

    def mode_frequency_estimate(self, k: int) -> float:
        """Natural frequency of clamped flexible mode ``k`` >= 1 without tip mass [rad/s].

        ``x_k^2 sqrt(EI / (rho L^4))`` with ``x_k`` the k-th root of
        ``1 + cos x cosh x = 0``: 1.8751, 4.6941, 7.8548, then ``(2k - 1) pi / 2``
        (within 3e-6 relative from k = 4 on). A tip mass lowers every mode, so this is an upper
        estimate; it serves up-front bounds only (the model is design.plant).
        """
        roots = (1.875104068711961, 4.694091132974175, 7.854757438237613)
        x = roots[k - 1] if k <= len(roots) else (2 * k - 1) * math.pi / 2
        return x**2 * math.sqrt(self.EI / self.rho) / self.L**2

    @property
    def J_rigid(self) -> float:
        """Inertia of hub + rigid link + tip mass about the joint [kg m^2]."""
        return self.I_h + self.rho * self.L**3 / 3.0 + self.m * self.L**2


@dataclass(frozen=True)
class DisturbanceParams:
    """Disturbance torque d = a + b exp(-alpha theta_dot) + c theta_dot (eq. 4, 28).

    Attributes
    ----------
    a, b, c : float
        Positive constants: a [N m], b [N m], c [N m s/rad].
    alpha_min, alpha_max : float
        The uncertainty interval of alpha [s/rad]. Eq. 4 says [0, 1]; eq. 28,
        the numerical example, says [-1, 1], which is the default.
    """

    a: float = 0.2
    b: float = 0.2
    c: float = 0.02
    alpha_min: float = -1.0
    alpha_max: float = 1.0

    def __post_init__(self) -> None:
        check_range("disturbance.a", self.a, 0)
        check_range("disturbance.b", self.b, 0)
        check_range("disturbance.c", self.c, 0)
        lo = check_range("disturbance.alpha_min", self.alpha_min)
        check_range("disturbance.alpha_max", self.alpha_max, lo, lo_open=True)

    def check_alpha(self, alpha: Any, name: str = "alpha") -> float:
        """Return ``alpha`` if it lies in ``[alpha_min, alpha_max]``, else raise."""
        return check_range(name, alpha, self.alpha_min, self.alpha_max, unit="s/rad")

    # The disturbance and its linearisation are written here once; the plant, the simulator,
    # the fuzzy design, the tuning model, the stages and the benchmarks all call these. ``xp``
    # is the array namespace of ``exp`` (numpy by default; ``casadi`` for symbolic inputs):
    # the same formula for both, not a second copy.
    def torque(self, theta_dot: Any, alpha: Any, xp: Any = None) -> Any:
        """d(theta_dot; alpha) = a + b exp(-alpha theta_dot) + c theta_dot [N m] (eq. 4, 28).

        Parameters
        ----------
        theta_dot : float or array_like
            Hub rate [rad/s].
        alpha : float or array_like
            Uncertainty parameter [s/rad]; broadcast against ``theta_dot``.
        xp : module, optional
            Namespace providing ``exp`` (default numpy; e.g. ``casadi``).

        Examples
        --------
        >>> d = DisturbanceParams()
        >>> float(d.torque(0.0, 0.5))  # a + b at rest, whatever alpha
        0.4
        >>> round(float(d.torque(1.0, 0.0)), 12)  # a + b + c
        0.42
        """
        return self.held_forcing(0.0, theta_dot, alpha, xp) + self.c * theta_dot

    def held_forcing(self, tau: Any, theta_dot: Any, alpha: Any, xp: Any = None) -> Any:
        """``(tau + a) + b exp(-alpha theta_dot)`` [N m]: ``tau + d - c theta_dot``.

        The torque along the input column that remains once the alpha-free linear
        part ``c theta_dot`` of d is put into the state matrix (what the simulator's
        exponential integrator and the benchmarks' candidates integrate as forcing).
        With ``tau = 0`` it is ``d - c theta_dot`` (then ``tau + a`` is ``a`` exactly).
        """
        exp = (xp or np).exp
        return (tau + self.a) + self.b * exp(-alpha * theta_dot)

    def slope(self, alpha: Any) -> Any:
        """dd/dtheta_dot at theta_dot = 0: ``c - b alpha`` [N m s/rad] (eq. 18).

        Positive means the linearised disturbance feeds energy in (anti-damping).

        Examples
        --------
        >>> DisturbanceParams().slope(-1.0)  # the most anti-damping end: b + c
        0.22
        """
        return self.c - self.b * alpha

    def slope_affine(self) -> tuple[float, float]:
        """``(s0, s1)`` with ``slope(alpha) = s0 + alpha s1`` exactly: ``(c, -b)``."""
        return self.c, -self.b

    @property
    def offset(self) -> float:
        """d at theta_dot = 0, ``a + b`` [N m] (the constant of eq. 18; not an input)."""
        return self.a + self.b

    @property
    def alpha_antidamped(self) -> float:
        """alpha below which the linearised theta_dot coefficient c - b alpha is > 0."""
        return self.c / self.b if self.b > 0 else math.inf



@dataclass(frozen=True)
class DiscretisationParams:
    """Finite-element mesh and modal truncation of the link.

    Attributes
    ----------
    n_elements : int
        Hermite-cubic Euler-Bernoulli elements along the link (>= 1).
    n_modes : int
        Flexible modes kept in the reduced model (0 = rigid link).
    basis : str
        Assumed modes of the reduction. ``"pinned"`` (default): the flexible
        modes of the whole hub-beam system (hub free to rotate, inertia I_h), so
        the reduced model's poles are exactly the FE model's first N modes and
        what is left out is exactly the remaining modes -- the form the
        truncation certificate (:mod:`verify.certify.truncation`) needs. ``"clamped"``:
        the link's modes with the hub held, the classical assumed-modes model in
        the rotating frame (a Ritz approximation of the same system).
    """

    n_elements: int = 24
    n_modes: int = 4
    basis: str = "pinned"

    def __post_init__(self) -> None:
        n = check_int("discretisation.n_elements", self.n_elements, 1, 2000)
        check_int("discretisation.n_modes", self.n_modes, 0, 2 * n)
        check_choice("discretisation.basis", self.basis, ("pinned", "clamped"))


@dataclass(frozen=True)
class FuzzyParams:
    """Fuzzy disturbance estimator (eq. 11, 29; Table 2 is missing from the paper).

    Attributes
    ----------
    theta_dot_min, theta_dot_max : float
        Input universe [rad/s]; inputs outside it are clamped to it.
    n_sets : int
        Gaussian input sets NB..PB, centres evenly spread over the universe.
    variance : float
        The paper's "membership function variance" for theta_dot (0.02).
    variance_reading : str
        ``"sigma2"`` (variance = sigma^2, default) or ``"sigma"`` (the number is
        the standard deviation).
    d_min, d_max : float
        Output universe [N m]; ``n_out`` output centres spread evenly over it.
    n_out : int
        Number of output sets (3).
    output_variance : float
        The paper's output variance (0.1); it does not enter the centre-average
        defuzzifier and is kept only to draw Fig. 2b.
    rules : tuple of int
        Output-set index (0 = lowest) of each input set's rule, length ``n_sets``.
        Our reconstruction of the missing Table 2 (see design/fuzzy.py).
    grid_theta_dot, grid_alpha : int
        Points of the uniform design / evaluation grid theta_dot x alpha over the
        input universe x [alpha_min, alpha_max] on which the consequents are
        optimised and the errors tabulated. Our choice; the paper has no grid.
    sigma_bounds : tuple of float
        ``(lo, hi)`` bounds on the input standard deviations [rad/s] when the
        widths are optimised too. Our choice: 0.02 (the narrowest reading of
        the paper's 0.02) to 1.0 (half the default universe).
    """

    theta_dot_min: float = -1.0
    theta_dot_max: float = 1.0
    n_sets: int = 7
    variance: float = 0.02
    variance_reading: str = "sigma2"
    d_min: float = 0.3
    d_max: float = 0.7
    n_out: int = 3
    output_variance: float = 0.1
    rules: tuple[int, ...] = (2, 2, 1, 1, 1, 0, 0)
    grid_theta_dot: int = 201
    grid_alpha: int = 101
    sigma_bounds: tuple[float, float] = (0.02, 1.0)

    def __post_init__(self) -> None:
        lo = check_range("fuzzy.theta_dot_min", self.theta_dot_min, unit="rad/s")
        check_range("fuzzy.theta_dot_max", self.theta_dot_max, lo, lo_open=True, unit="rad/s")
        n = check_int("fuzzy.n_sets", self.n_sets, 1, 101)
        check_range("fuzzy.variance", self.variance, 0, lo_open=True)
        check_choice("fuzzy.variance_reading", self.variance_reading, ("sigma2", "sigma"))
        dlo = check_range("fuzzy.d_min", self.d_min)
        check_range("fuzzy.d_max", self.d_max, dlo)
        n_out = check_int("fuzzy.n_out", self.n_out, 1, 101)
        check_range("fuzzy.output_variance", self.output_variance, 0, lo_open=True)
        rules = check_sequence("fuzzy.rules", self.rules,
                               f"a list of {n} output-set indices in [0, {n_out - 1}], one per input set")
        if len(rules) != n:
            raise ConfigError(
                f"fuzzy.rules must have one entry per input set (n_sets = {n}), got {len(rules)}"
            )
        for i, r in enumerate(rules):
            check_int(f"fuzzy.rules[{i}]", r, 0, n_out - 1)
        object.__setattr__(self, "rules", tuple(int(r) for r in rules))
        g_td = check_int("fuzzy.grid_theta_dot", self.grid_theta_dot, 2, 100001)
        g_a = check_int("fuzzy.grid_alpha", self.grid_alpha, 2, 100001)
        if g_td * g_a > MAX_GRID_POINTS:
            # a memory estimate before anything is allocated
            raise ConfigError(
                f"fuzzy.grid_theta_dot * fuzzy.grid_alpha = {g_td} * {g_a} = {g_td * g_a:.3g} grid points; "
                f"allowed at most {MAX_GRID_POINTS:.0e}: the fuzzy stage needs about 7 kB per point "
                f"({g_td * g_a * 7e3 / 2**30:.3g} GiB here)"
            )
        bounds = check_sequence("fuzzy.sigma_bounds", self.sigma_bounds,
                                "a list [lo, hi] of standard deviations with 0 < lo < hi [rad/s]")
        if len(bounds) != 2:
            raise ConfigError(f"fuzzy.sigma_bounds must be (lo, hi), got {self.sigma_bounds!r}")
        s_lo = check_range("fuzzy.sigma_bounds[0]", bounds[0], 0, lo_open=True, unit="rad/s")
        s_hi = check_range("fuzzy.sigma_bounds[1]", bounds[1], s_lo, lo_open=True, unit="rad/s")
        object.__setattr__(self, "sigma_bounds", (s_lo, s_hi))


@dataclass(frozen=True)
class WeightingParams:
    """Neuro-fuzzy weighting of the two controllers (eq. 20-22, 31, Table 3).

    Attributes
    ----------
    variance : float
        Variance of the theta_dot memberships (0.02, read as ``variance_reading``).
    variance_reading : str
        ``"sigma2"`` or ``"sigma"``, as for the estimator.
    omega_min, omega_max : float
        Universe of the synaptic weights omega_sf, omega_if (0, 20).
    omega_variance : float
        Variance of the omega output sets (10); unused by the defuzzifier.
    rules_s, rules_i : str
        Table 3 rows for omega_sf and omega_if: one letter (S or B) per input set.
    normalise : bool
        False: the paper's k_s = f_s, k_i = f_i. True: k_s + k_i = 1.
    """

    variance: float = 0.02
    variance_reading: str = "sigma2"
    omega_min: float = 0.0
    omega_max: float = 20.0
    omega_variance: float = 10.0
    rules_s: str = "BBBSBBB"
    rules_i: str = "SSSBSSS"
    normalise: bool = False

    def __post_init__(self) -> None:
        check_range("weighting.variance", self.variance, 0, lo_open=True)
        check_choice("weighting.variance_reading", self.variance_reading, ("sigma2", "sigma"))
        lo = check_range("weighting.omega_min", self.omega_min)
        check_range("weighting.omega_max", self.omega_max, lo, lo_open=True)
        check_range("weighting.omega_variance", self.omega_variance, 0, lo_open=True)
        for name in ("rules_s", "rules_i"):
            v = getattr(self, name)
            if not isinstance(v, str) or not v or set(v) - {"S", "B"}:
                raise ConfigError(f"weighting.{name} must be a string of 'S'/'B' letters, got {v!r}")
        if len(self.rules_s) != len(self.rules_i):
            raise ConfigError(
                "weighting.rules_s and weighting.rules_i must have one letter per input set each, "
                f"got {len(self.rules_s)} and {len(self.rules_i)}"
            )
        if not isinstance(self.normalise, bool):
            raise ConfigError(f"weighting.normalise must be true or false, got {self.normalise!r}")


@dataclass(frozen=True)
class ControllerParams:
    """Sliding-mode, H-infinity and hybrid controllers (eq. 12-22, Section V).

    Attributes
    ----------
    lam : float
        Sliding-surface slope lambda [1/s] (20).
    k : float
        Switching gain k [N m] (k_min = 0.4).
    boundary_layer : float
        Width phi of sat(S / phi) [rad/s]; the paper writes sat(S): phi = 1.
    K_hinf : float
        The paper's "H-infinity gain" ||K|| (0.22; 2 for Fig. 6c).
    K_multiplies : str
        What K multiplies in tau_inf: ``"e"`` (default), ``"-theta"``, ``"S"``, ``"e_dot"``.
    """

    lam: float = 20.0
    k: float = 0.4
    boundary_layer: float = 1.0
    K_hinf: float = 0.22
    K_multiplies: str = "e"

    def __post_init__(self) -> None:
        # S = e_dot + lam e puts a closed-loop pole at -lam: faster than 1e6 1/s is
        # beyond every sample rate allowed here (<= 1e6 Hz), and lam^2 would swamp
        # every other term of the linearised loop
        check_range("controller.lam", self.lam, 0, 1e6, lo_open=True, unit="1/s")
        check_range("controller.k", self.k, 0)
        check_range("controller.boundary_layer", self.boundary_layer, 0, lo_open=True)
        check_range("controller.K_hinf", self.K_hinf)
        check_choice("controller.K_multiplies", self.K_multiplies, ("e", "-theta", "S", "e_dot"))


@dataclass(frozen=True)
class SimulationParams:
    """Closed-loop simulation settings; the paper states none of them.

    Attributes
    ----------
    sample_rate_hz : float
        Controller sampling rate with zero-order hold [Hz].
    horizon_s : float
        Simulated time [s]; 20 s is one period of the 0.05 Hz square pulse.
    noise_power : float
        "White noise with the power of 0.001", as Simulink's band-limited white
        noise block: variance = power / noise_sample_time.
    noise_sample_time : float
        Sample time of the noise [s]; 0.1 s is the default of Simulink's
        band-limited white noise block, so variance = 0.001 / 0.1 = 0.01 rad^2.
    noise_on : str
        ``"theta"`` (measured angle, default) or ``"torque"``.
    torque_noise_power : float, optional
        Power of the noise when it is read as a hub torque [N^2 m^2 s]; default (None):
        ``noise_power``, the paper's one number for both readings. A plant with another
        torque scale (configs/quanser_rfl.toml) scales it by its inertia ratio squared.
    derivative_tau : float
        Time constant of the filtered derivative giving theta_dot [s].
    seed : int
        Seed of the noise generator.
    max_step_s : float
        Largest integration step between samples [s]; a sample period longer
        than this is split into equal sub-steps (design/simulate.py).
    theta_max : float
        A run counts as diverged once |theta| exceeds this [rad].
    theta_dot_max : float
        A run counts as diverged once |theta_dot| exceeds this [rad/s].
    metric_start_s : float or None
        Start of the window of the study's tracking metric, the mean |e| over the samples
        t in [metric_start_s, horizon_s] of a run from rest (e = theta_d - theta) [s]: every
        design, sweep, limit and Monte Carlo number uses it (the first seconds are the start
        from rest, which no controller can avoid). Default (None): a tenth of the horizon, 2 s
        of the default 20 s (:attr:`metric_start`).
    """

    sample_rate_hz: float = 1000.0
    horizon_s: float = 20.0
    noise_power: float = 0.001
    noise_sample_time: float = 0.1
    noise_on: str = "theta"
    torque_noise_power: float | None = None
    derivative_tau: float = 0.01
    seed: int = 0
    max_step_s: float = 1e-3
    theta_max: float = 1e4
    theta_dot_max: float = 1e3
    metric_start_s: float | None = None

    def __post_init__(self) -> None:
        check_range("simulation.sample_rate_hz", self.sample_rate_hz, 0, 1e6, lo_open=True, unit="Hz")
        check_range("simulation.horizon_s", self.horizon_s, 0, 1e4, lo_open=True, unit="s")
        check_range("simulation.noise_power", self.noise_power, 0)
        check_range("simulation.noise_sample_time", self.noise_sample_time, 0, lo_open=True, unit="s")
        check_choice("simulation.noise_on", self.noise_on, ("theta", "torque"))
        if self.torque_noise_power is not None:
            check_range("simulation.torque_noise_power", self.torque_noise_power, 0, unit="N^2 m^2 s")
        check_range("simulation.derivative_tau", self.derivative_tau, 0, unit="s")
        check_int("simulation.seed", self.seed, 0)
        check_range("simulation.max_step_s", self.max_step_s, 0, 1, lo_open=True, unit="s")
        check_range("simulation.theta_max", self.theta_max, 0, lo_open=True, unit="rad")
        check_range("simulation.theta_dot_max", self.theta_dot_max, 0, lo_open=True, unit="rad/s")
        if self.noise_sample_time < (1.0 - 1e-9) / self.sample_rate_hz:
            # the band-limited noise is held for noise_sample_time; a controller that samples it
            # less often than that skips noise samples (design/simulate.py refuses to run it)
            raise ConfigError(
                f"simulation.sample_rate_hz = {self.sample_rate_hz!r} Hz is too low for the noise model: "
                f"the noise is held for simulation.noise_sample_time = {self.noise_sample_time!r} s, and "
                f"the controller must sample it at least once per hold: sample_rate_hz must be >= "
                f"1 / noise_sample_time = {1.0 / self.noise_sample_time:.6g} Hz (or noise_sample_time >= "
                f"{1.0 / self.sample_rate_hz:.6g} s)"
            )
        if self.metric_start_s is not None:
            check_range("simulation.metric_start_s", self.metric_start_s, 0, self.horizon_s, hi_open=True,
                        unit="s")
        n = self.horizon_s * self.sample_rate_hz
        if n > MAX_SAMPLES:
            # every run records a few arrays per sample: bound the memory up front
            raise ConfigError(
                f"simulation.horizon_s * simulation.sample_rate_hz = {n:.3g} samples per run; "
                f"allowed at most {MAX_SAMPLES:.0e} (lower the rate or the horizon)"
            )
        steps = self.steps_per_run
        if steps > MAX_STEPS:
            # the integrator takes ceil(h / max_step_s) sub-steps per sample: bound the time up front
            raise ConfigError(
                f"simulation.max_step_s = {self.max_step_s!r} s gives {steps:.3g} integration steps per "
                f"run (horizon_s {self.horizon_s!r} s at sample_rate_hz {self.sample_rate_hz!r} Hz); "
                f"allowed at most {MAX_STEPS:.0e}: max_step_s must be >= "
                f"{self.horizon_s / MAX_STEPS:.3g} s"
            )

    def power_of(self, reading: str) -> float:
        """Noise power of ``reading`` (``"theta"`` [rad^2 s] or ``"torque"`` [N^2 m^2 s])."""
        check_choice("noise reading", reading, ("theta", "torque"))
        if reading == "torque" and self.torque_noise_power is not None:
            return float(self.torque_noise_power)
        return float(self.noise_power)

    @property
    def metric_start(self) -> float:
        """Start of the metric window [s]: :attr:`metric_start_s`, or a tenth of the horizon."""
        return float(self.metric_start_s) if self.metric_start_s is not None else 0.1 * float(self.horizon_s)

    @property
    def metric_start_index(self) -> int:
        """First sample of the metric window (:attr:`metric_start` on the sample grid)."""
        return int(round(self.metric_start * self.sample_rate_hz))

    @property
    def steps_per_run(self) -> float:
        """Integration steps of one run: samples times ``ceil(h / max_step_s)`` sub-steps."""
        h = 1.0 / self.sample_rate_hz
        return self.horizon_s * self.sample_rate_hz * max(1.0, math.ceil(h / self.max_step_s - 1e-9))


@dataclass(frozen=True)
class SweepParams:
    """The alpha sweep: ``n_alpha`` evenly spaced values over [alpha_min, alpha_max].

    ``noise_seeds`` noise seeds per alpha for the tuned designs under noise: the recommended
    design at every alpha, the others (and the limit stage) at every ``noise_step``-th alpha
    and the last (:meth:`coarse_grid`).
    """

    n_alpha: int = 201
    alpha_min: float = -1.0
    alpha_max: float = 1.0
    noise_seeds: int = 20
    noise_step: int = 10

    def __post_init__(self) -> None:
        check_int("sweep.n_alpha", self.n_alpha, 1, 100000)
        check_int("sweep.noise_seeds", self.noise_seeds, 1, 10000)
        check_int("sweep.noise_step", self.noise_step, 1, 100000)
        lo = check_range("sweep.alpha_min", self.alpha_min)
        check_range("sweep.alpha_max", self.alpha_max, lo, lo_open=True)

    def coarse_grid(self) -> Any:
        """Every ``noise_step``-th alpha of :meth:`grid` and its last [s/rad]."""
        import numpy as np

        g = self.grid()
        c = g[:: self.noise_step]
        return c if c[-1] == g[-1] else np.append(c, g[-1])

    def grid(self) -> Any:
        """The sweep's alpha values (numpy array, endpoints included) [s/rad]."""
        import numpy as np

        if self.n_alpha == 1:
            return np.array([self.alpha_min])
        return np.linspace(self.alpha_min, self.alpha_max, self.n_alpha)


@dataclass(frozen=True)
class CertificateParams:
    """Margins and regions of the stability, gain and dissipativity certificates.

    Attributes
    ----------
    eps : float
        Strictness margin of every LMI: P >= eps I, LMI <= -eps I.
    theta_dot_region : float
        Half-width of the theta_dot interval [rad/s] on which the sector
        (circle-criterion) certificate for the exponential term is regional.
    qsr_nu : float
        Input shortage nu of the passivity-type supply theta_dot w - rho theta_dot^2
        + nu w^2 [rad/s per N m]. The strict KYP LMI needs nu > 0 when the
        closed loop has no feedthrough. 0.02: a rate observer (the optimised designs)
        lags the hub's response to a torque, so Re T_w->theta_dot dips below zero near
        the observer bandwidth (by 0.008-0.015 rad/s per N m for the designs here);
        the implied L2 gain (1 + sqrt(1 + 4 rho nu)) / (2 rho) stays within 2 % of 1/rho
        for rho < 1.
    truncation_max_modes : int
        The truncation study (stage ``truncation``) keeps from
        ``discretisation.n_modes`` up to this many flexible modes.
    proposition_modes : int
        Flexible modes kept for the growth-rate-by-mode computation of Proposition 1.
    """

    eps: float = 1e-6
    theta_dot_region: float = 1.0
    qsr_nu: float = 0.02
    truncation_max_modes: int = 12
    proposition_modes: int = 20

    def __post_init__(self) -> None:
        check_range("certificates.eps", self.eps, 0, 1, lo_open=True)
        check_range("certificates.theta_dot_region", self.theta_dot_region, 0, 100, lo_open=True,
                    unit="rad/s")
        check_range("certificates.qsr_nu", self.qsr_nu, 0, 1e6, lo_open=True, unit="rad/s per N m")
        check_int("certificates.truncation_max_modes", self.truncation_max_modes, 1, 24)
        check_int("certificates.proposition_modes", self.proposition_modes, 2, 40)


_DESIGN_VARIABLES = ("lam", "k_ratio", "gain", "observer_bandwidth", "hinf_scale")
_DESIGN_UNITS = {"lam": "1/s", "k_ratio": "-", "gain": "N m s/rad", "observer_bandwidth": "rad/s",
                 "hinf_scale": "-"}


_DESIGN_DEFAULTS = {
    "bounds": {"lam": (0.2, 50.0), "k_ratio": (1.0, 100.0), "gain": (0.05, 1000.0),
               "observer_bandwidth": (0.5, 200.0), "hinf_scale": (0.01, 30.0)},
    "start": {"lam": 3.0, "k_ratio": 1.0, "gain": 10.0, "observer_bandwidth": 10.0, "hinf_scale": 0.1},
}


def _pairs(name: str, value: Any, *, pair: bool) -> tuple:
    """A TOML table {var: x} or {var: [lo, hi]} as a sorted tuple (hashable, canonical).

    Variables the table does not name keep their defaults.
    """
    if isinstance(value, tuple) and all(isinstance(v, tuple) for v in value):
        items = {v[0]: (tuple(v[1:]) if pair else v[1]) for v in value}
    elif isinstance(value, dict):
        items = dict(value)
    else:
        raise ConfigError(f"{name} must be a table of design variables, got {value!r}")
    unknown = sorted(set(items) - set(_DESIGN_VARIABLES))
    if unknown:
        raise ConfigError(f"unknown design variable(s) {unknown} in {name}; known: "
                          f"{', '.join(_DESIGN_VARIABLES)}")
    items = {**_DESIGN_DEFAULTS[name.split(".")[-1]], **items}
    out = []
    for k in _DESIGN_VARIABLES:
        v = items[k]
        if pair:
            v = tuple(v) if isinstance(v, (list, tuple)) else v
            if not (isinstance(v, tuple) and len(v) == 2):
                raise ConfigError(f"{name}.{k} must be [lo, hi], got {items[k]!r}")
            lo_ = check_range(f"{name}.{k}[0]", v[0], 0, lo_open=True, unit=_DESIGN_UNITS[k])
            hi_ = check_range(f"{name}.{k}[1]", v[1], lo_, lo_open=True, unit=_DESIGN_UNITS[k])
            out.append((k, lo_, hi_))
        else:
            out.append((k, check_range(f"{name}.{k}", v, 0, lo_open=True, unit=_DESIGN_UNITS[k])))
    return tuple(out)


#: Whether the design problem imposes the QSR condition on each linear family by default. The LQG
#: family's three weights cannot meet it (IPOPT from the committed optimum: Infeasible_Problem_Detected
#: after 346 s, the floor violated by 586 % of nu at the best point): its Kalman filter lags near
#: crossover, where the hub's anti-damping at alpha < c/b needs phase lead. With a hub-rate weight
#: in the LQR (tried, not kept) feasible points exist but the baseline's solve did not converge
#: (966 iterations, 676 s). So the LQG is designed without it, its floor is reported, and the
#: design stage's certificate screen refuses it.
FAMILY_QSR: dict[str, bool] = {"pid": True, "lqg": False, "mixsyn": True}

#: Variables, units, default bounds and starts of the linear families (design/families.py).
FAMILY_VARIABLES: dict[str, dict[str, tuple[str, tuple[float, float], float]]] = {
    "pid": {"kp": ("N m/rad", (0.05, 1000.0), 5.0), "ki": ("N m/(rad s)", (1e-3, 1000.0), 1.0),
            "kd": ("N m s/rad", (0.01, 100.0), 3.0), "T": ("s", (2e-3, 1.0), 0.02),
            "zeta": ("-", (0.3, 3.0), 0.7)},
    "lqg": {"q_i": ("1/s^2", (1e-4, 1e4), 1.0), "rho": ("rad^2/(N m)^2", (1e-6, 1e3), 0.01),
            "w": ("N^2 m^2 s", (1e-6, 1e3), 0.01)},
    "mixsyn": {"w_b": ("rad/s", (0.05, 50.0), 1.0), "w_u": ("rad/(N m)", (1e-3, 10.0), 0.1),
               "w_t": ("rad/s", (1.0, 1000.0), 30.0)},
}


@dataclass(frozen=True)
class FamilyParams:
    """Bounds and start of one linear family's design variables (``[design.<family>]``).

    Attributes
    ----------
    family : str
        ``"pid"``, ``"lqg"`` or ``"mixsyn"`` (:mod:`design.families`).
    bounds : table
        ``variable = [lo, hi]`` (positive; the optimiser works in log scale).
    start : table
        ``variable = value``, inside the bounds; must stabilise the loop at every alpha.
    qsr : bool or None
        Whether the design problem imposes the QSR condition (``design.qsr_rho_min``;
        :mod:`design.passivity`) on this family; None: :data:`FAMILY_QSR`'s default. Its floor is
        reported either way (tables/design.csv).
    """

    family: str
    bounds: tuple = ()
    start: tuple = ()
    qsr: bool | None = None

    def __post_init__(self) -> None:
        check_choice("design family", self.family, tuple(FAMILY_VARIABLES))
        spec = FAMILY_VARIABLES[self.family]
        key = f"design.{self.family}"
        b = dict(self.bounds) if not isinstance(self.bounds, dict) else dict(self.bounds)
        st = dict(self.start) if not isinstance(self.start, dict) else dict(self.start)
        for name, tab in (("bounds", b), ("start", st)):
            unknown = sorted(set(tab) - set(spec))
            if unknown:
                raise ConfigError(f"unknown variable(s) {unknown} in {key}.{name}; known: {', '.join(spec)}")
        bounds, start = [], []
        for var, (unit, (lo0, hi0), x0) in spec.items():
            v = b.get(var, (lo0, hi0))
            v = tuple(v) if isinstance(v, (list, tuple)) else v
            if not (isinstance(v, tuple) and len(v) == 2):
                raise ConfigError(f"{key}.bounds.{var} must be [lo, hi], got {v!r}")
            lo_ = check_range(f"{key}.bounds.{var}[0]", v[0], 0, lo_open=True, unit=unit)
            hi_ = check_range(f"{key}.bounds.{var}[1]", v[1], lo_, lo_open=True, unit=unit)
            x = check_range(f"{key}.start.{var}", st.get(var, min(max(x0, lo_), hi_)), lo_, hi_, unit=unit)
            bounds.append((var, lo_, hi_))
            start.append((var, x))
        object.__setattr__(self, "bounds", tuple(bounds))
        object.__setattr__(self, "start", tuple(start))
        q = FAMILY_QSR[self.family] if self.qsr is None else self.qsr
        if not isinstance(q, bool):
            raise ConfigError(f"{key}.qsr must be true or false, got {self.qsr!r}")
        object.__setattr__(self, "qsr", q)

    @property
    def bounds_map(self) -> dict[str, tuple[float, float]]:
        return {k: (lo_, hi_) for k, lo_, hi_ in self.bounds}

    @property
    def start_map(self) -> dict[str, float]:
        return dict(self.start)


@dataclass(frozen=True)
class AdaptiveParams:
    """The design that learns alpha (:mod:`design.adaptive`, ``[design.adaptive]``).

    Attributes
    ----------
    feedback : tuple of str
        Linear families whose feedback is combined with the estimated feedforward (each is
        tuned for the feedforward of the true alpha, the estimate's limit).
    model_power : float
        Intensity of the hub torque standing for the estimator's unmodelled dynamics [N^2 m^2 s].
    alpha_drift : float
        Random-walk intensity of alpha in the estimator [(s/rad)^2 / s].
    """

    feedback: tuple = ("pid", "lqg")
    model_power: float = 1e-3
    alpha_drift: float = 1e-4

    def __post_init__(self) -> None:
        fb = tuple(self.feedback)
        for f in fb:
            check_choice("design.adaptive.feedback", f, ("pid", "lqg"))
        if len(set(fb)) != len(fb):
            raise ConfigError(f"design.adaptive.feedback must list distinct families, got {list(fb)}")
        object.__setattr__(self, "feedback", fb)
        check_range("design.adaptive.model_power", self.model_power, 0, 1e6, unit="N^2 m^2 s")
        check_range("design.adaptive.alpha_drift", self.alpha_drift, 0, 1e3, unit="1/s")


def _sub_table(cls, name: str, value: Any, **extra):
    if isinstance(value, cls):
        return value
    if value is None or value == ():
        return cls(**extra)
    if not isinstance(value, dict):
        raise ConfigError(f"design.{name} must be a table, got {value!r}")
    allowed = {f.name for f in fields(cls)} - set(extra)
    unknown = sorted(set(value) - allowed)
    if unknown:
        raise ConfigError(f"unknown key(s) {', '.join(f'design.{name}.{k}' for k in unknown)}; "
                          f"allowed: {', '.join(sorted(allowed))}")
    return cls(**extra, **{k: (tuple(v) if isinstance(v, list) else v) for k, v in value.items()})


@dataclass(frozen=True)
class DesignParams:
    """The optimisation-based design (:mod:`design.optimise`; the paper's structure: :mod:`design.tune`).

    Attributes
    ----------
    n_alpha : int
        alpha values of the objective (evenly spaced, ends included).
    n_alpha_constraint : int
        alpha values at which every closed-loop pole must satisfy the decay margin.
    weight_sine, weight_square : float
        Weights of the two references' mean-square errors in the objective.
    noise_readings : tuple of str
        Readings of "a white noise applied to the manipulator system" the objective
        averages over: ``"theta"`` (measured angle) and/or ``"torque"`` (hub torque).
    torque_rms_max : float
        Bound on the rms torque the noise causes, under each reading [N m].
    torque_peak_max : float
        Bound on the peak torque of the linear loop's response to a unit reference step
        (the square pulse's edge) [N m]: an actuator limit.
    rate_peak_max : float
        Bound on the peak hub rate of that response [rad/s]: d grows like exp(|theta_dot|)
        (eq. 4 at alpha = -1), and beyond ~2 rad/s it outgrows the torque budget.
    rate_rms_max : float
        Bound on the rms hub rate the noise causes [rad/s]: the same exponential turns
        rate noise into a disturbance that grows like exp(3 sigma) in its tails.
    qsr_rho_min : float
        The QSR certificate's output-feedback passivity index w -> theta_dot must reach
        this (frequency-domain condition Re T - rho |T|^2 + nu >= 0 on a frequency grid,
        nu = ``certificates.qsr_nu``) [rad/s per N m ... 1/(N m s/rad)]: the required
        certificate asks rho > 0 (tolerance of extra hub anti-damping).
    decay_margin : float
        Every closed-loop pole has Re <= -decay_margin [1/s] (continuous time, kept modes).
    bounds : table
        ``variable = [lo, hi]`` for lam [1/s], k_ratio [-] (k over eq. 17's minimum; lo >= 1
        keeps eq. 17), gain [N m s/rad], observer_bandwidth [rad/s], hinf_scale [-].
    start : table
        ``variable = value``: the starting point (must be stabilising).
    max_iter : int
        IPOPT iterations.
    tol : float
        IPOPT tolerance.
    sobol_points : int
        Points of the scrambled Sobol sample (fixed seed) of the log-scaled box from which
        the extra starts are drawn.
    extra_starts : int
        IPOPT runs besides the one from ``start``: from the best stable Sobol points.
    check_seeds : int
        Fresh noise seeds per alpha of the simulation re-check (default 64: the rms noise rate's
        relative standard error is then about 1.3 %, so that a 5 % model error is resolved).
    check_alphas : int
        alpha values of the re-check.
    pid, lqg, mixsyn : FamilyParams
        ``[design.pid]``, ... : bounds and start of each linear family (:mod:`design.families`).
    adaptive : AdaptiveParams
        ``[design.adaptive]``: the design that learns alpha.
    exchange_alphas : int
        alpha values on which the linear families' optimum is checked; an alpha where a
        constraint or a metric is worse than on the objective's grid joins it
        (:mod:`design.optimise`).
    designs : tuple of str
        The tuned designs of the study (registry labels ``optimised/<kind>``,
        ``baseline/<family>``, ``adaptive/<family>``); empty: every one.
    feedforward_model : str
        The reference feedforward of the linear designs (baseline and adaptive alike):
        ``"inverse"`` (default), the kept-mode link inverted along theta_d'' (the clamped
        link's zero dynamics, :mod:`design.inverse`); ``"rigid"``, ``J theta_d''``.
    start_blend_s : float
        Duration of the start-up trajectory of the linear designs (baseline and adaptive alike,
        :mod:`design.startup`): they track and feed forward a trajectory that leaves the hub's
        rest and is theta_d from this time on [s]; 0 (the default): theta_d from t = 0. At most
        the metric's start (``simulation.metric_start_s``). Off by default: measured, it does not
        help the study's designs (the note of issue 18; the EKF's rigid model misreads the beam
        the start-up excites).
    jump_blend_s : float
        Duration of the blend of the reference's jumps (the square pulse's edges) of the linear
        designs (:mod:`design.startup`, "Jumps"): at a jump they track a trajectory from where
        their reference was onto theta_d over this time [s], fed forward, instead of feeding the
        jump to the feedback as a step; 0 (the default): off. Needs the start-up
        (``start_blend_s > 0``), whose block it rides on.
    """

    n_alpha: int = 3
    n_alpha_constraint: int = 5
    weight_sine: float = 1.0
    weight_square: float = 1.0
    noise_readings: tuple[str, ...] = ("theta", "torque")
    torque_rms_max: float = 2.0
    torque_peak_max: float = 10.0
    rate_peak_max: float = 2.0
    rate_rms_max: float = 0.35
    qsr_rho_min: float = 0.01
    decay_margin: float = 0.02
    bounds: tuple = ()
    start: tuple = ()
    max_iter: int = 40
    tol: float = 1e-6
    sobol_points: int = 16
    extra_starts: int = 1
    check_seeds: int = 64
    check_alphas: int = 3
    pid: Any = None
    lqg: Any = None
    mixsyn: Any = None
    adaptive: Any = None
    exchange_alphas: int = 11
    designs: tuple = ()
    feedforward_model: str = "inverse"
    start_blend_s: float = 0.0
    jump_blend_s: float = 0.0

    def __post_init__(self) -> None:
        check_choice("design.feedforward_model", self.feedforward_model, ("rigid", "inverse"))
        check_range("design.start_blend_s", self.start_blend_s, 0, 1000, unit="s")
        check_range("design.jump_blend_s", self.jump_blend_s, 0, 1000, unit="s")
        if self.jump_blend_s > 0 and not self.start_blend_s > 0:
            raise ConfigError(f"design.jump_blend_s = {self.jump_blend_s:g} s needs design.start_blend_s > 0 "
                              "(the jumps' blend is part of the start-up's block, design/startup.py); got "
                              f"start_blend_s = {self.start_blend_s:g} s")
        for fam in ("pid", "lqg", "mixsyn"):
            object.__setattr__(self, fam, _sub_table(FamilyParams, fam, getattr(self, fam), family=fam))
        object.__setattr__(self, "adaptive", _sub_table(AdaptiveParams, "adaptive", self.adaptive))
        check_int("design.exchange_alphas", self.exchange_alphas, 2, 201)
        known = ("optimised/smc", "optimised/hybrid", "baseline/pid", "baseline/lqg", "baseline/mixsyn",
                 "adaptive/pid", "adaptive/lqg")
        ds = tuple(self.designs)
        for lab in ds:
            check_choice("design.designs", lab, known)
        if len(set(ds)) != len(ds):
            raise ConfigError(f"design.designs must list distinct designs, got {list(ds)}")
        object.__setattr__(self, "designs", ds)
        check_int("design.n_alpha", self.n_alpha, 2, 201)
        check_int("design.n_alpha_constraint", self.n_alpha_constraint, 2, 2001)
        check_range("design.weight_sine", self.weight_sine, 0)
        check_range("design.weight_square", self.weight_square, 0)
        if self.weight_sine + self.weight_square <= 0:
            raise ConfigError("design.weight_sine + design.weight_square must be > 0")
        nr = tuple(self.noise_readings)
        if not nr or any(r not in ("theta", "torque") for r in nr) or len(set(nr)) != len(nr):
            raise ConfigError(f"design.noise_readings must be a non-empty list of distinct 'theta'/"
                              f"'torque', got {self.noise_readings!r}")
        object.__setattr__(self, "noise_readings", nr)
        check_range("design.torque_rms_max", self.torque_rms_max, 0, lo_open=True, unit="N m")
        check_range("design.torque_peak_max", self.torque_peak_max, 0, lo_open=True, unit="N m")
        check_range("design.rate_peak_max", self.rate_peak_max, 0, lo_open=True, unit="rad/s")
        check_range("design.rate_rms_max", self.rate_rms_max, 0, lo_open=True, unit="rad/s")
        check_range("design.qsr_rho_min", self.qsr_rho_min, 0, 1e3)
        check_range("design.decay_margin", self.decay_margin, 0, 100, unit="1/s")
        b = _pairs("design.bounds", self.bounds, pair=True)
        st = _pairs("design.start", self.start, pair=False)
        for (k, lo_, hi_), (_, x) in zip(b, st, strict=True):
            if not lo_ <= x <= hi_:
                raise ConfigError(f"design.start.{k} = {x!r} must lie in design.bounds.{k} = "
                                  f"[{lo_:g}, {hi_:g}] {_DESIGN_UNITS[k]}")
        object.__setattr__(self, "bounds", b)
        object.__setattr__(self, "start", st)
        check_int("design.max_iter", self.max_iter, 1, 10000)
        check_range("design.tol", self.tol, 0, 1, lo_open=True)
        check_int("design.sobol_points", self.sobol_points, 1, 4096)
        check_int("design.extra_starts", self.extra_starts, 0, self.sobol_points)
        check_int("design.check_seeds", self.check_seeds, 1, 1000)
        check_int("design.check_alphas", self.check_alphas, 1, 201)

    @property
    def bounds_map(self) -> dict[str, tuple[float, float]]:
        """variable -> (lo, hi)."""
        return {k: (lo_, hi_) for k, lo_, hi_ in self.bounds}

    @property
    def start_map(self) -> dict[str, float]:
        """variable -> start value."""
        return dict(self.start)


#: Distributions of an uncertain parameter and the keys each one takes.
DISTRIBUTIONS: dict[str, tuple[str, ...]] = {
    "uniform": ("low", "high"),
    "normal": ("mean", "std"),
    "truncnormal": ("mean", "std", "low", "high"),
}
#: Uncertain parameters other than the plant's fields (which are all allowed).
_MC_EXTRA = ("alpha",)


@dataclass(frozen=True)
class UncertainParam:
    """One uncertain parameter of the Monte Carlo study and its distribution.

    Attributes
    ----------
    name : str
        ``"alpha"`` (the disturbance parameter, s/rad) or a field of
        :class:`PlantParams` (``EI``, ``rho``, ``m``, ``I_h``, ``L``, ``zeta``, ...),
        in that field's unit.
    distribution : str
        One of :data:`DISTRIBUTIONS`: ``"uniform"`` on [low, high];
        ``"normal"`` (mean, std), unbounded, so a draw can leave the
        parameter's valid range (checked on the drawn samples before any run);
        ``"truncnormal"``: the normal restricted to [low, high].
    low, high, mean, std : float or None
        The keys the distribution takes (None for the others).
    """

    name: str
    distribution: str
    low: float | None = None
    high: float | None = None
    mean: float | None = None
    std: float | None = None

    def __post_init__(self) -> None:
        key = f"montecarlo.uncertain.{self.name}"
        check_choice(f"{key}.distribution", self.distribution, tuple(DISTRIBUTIONS))
        need = DISTRIBUTIONS[self.distribution]
        for k in ("low", "high", "mean", "std"):
            v = getattr(self, k)
            given = v is not None
            if k in need and not given:
                raise ConfigError(f"{key}: a {self.distribution} distribution needs "
                                  f"{', '.join(need)}; {k} is missing")
            if k not in need and given:
                raise ConfigError(f"{key}: a {self.distribution} distribution takes only "
                                  f"{', '.join(need)}, got {k} = {v!r}")
            if k in need:
                object.__setattr__(self, k, _finite(f"{key}.{k}", v))
        if "low" in need:
            check_range(f"{key}.high", self.high, self.low, lo_open=True)  # empty or inverted range
        if "std" in need:
            check_range(f"{key}.std", self.std, 0, lo_open=True)
        if self.distribution == "truncnormal":
            check_range(f"{key}.mean", self.mean, self.low, self.high)

    @property
    def support(self) -> tuple[float, float]:
        """Smallest interval holding every draw (infinite for a normal)."""
        if self.distribution == "normal":
            return (-math.inf, math.inf)
        return (self.low, self.high)

    @property
    def centre(self) -> float:
        """The nominal value the distribution is centred on (its mean or mid-range)."""
        return self.mean if "mean" in DISTRIBUTIONS[self.distribution] else 0.5 * (self.low + self.high)


def _uncertain_from(raw: Any) -> tuple[UncertainParam, ...]:
    if isinstance(raw, tuple) and all(isinstance(u, UncertainParam) for u in raw):
        items = list(raw)
    elif isinstance(raw, dict):
        items = []
        for name, spec in raw.items():
            if isinstance(spec, UncertainParam):
                items.append(spec)
                continue
            if not isinstance(spec, dict):
                raise ConfigError(f"montecarlo.uncertain.{name} must be a table such as "
                                  f"{{distribution = \"uniform\", low = ..., high = ...}}, got {spec!r}")
            allowed = {"distribution", "low", "high", "mean", "std"}
            unknown = sorted(set(spec) - allowed)
            if unknown:
                raise ConfigError(f"unknown key(s) {', '.join(f'montecarlo.uncertain.{name}.{k}' for k in unknown)}"
                                  f"; allowed: {', '.join(sorted(allowed))}")
            if "distribution" not in spec:
                raise ConfigError(f"montecarlo.uncertain.{name}.distribution is missing; one of "
                                  f"{', '.join(map(repr, DISTRIBUTIONS))}")
            items.append(UncertainParam(name=name, **spec))
    else:
        raise ConfigError(f"montecarlo.uncertain must be a table of parameters, got {raw!r}")
    allowed_names = _MC_EXTRA + tuple(f.name for f in fields(PlantParams))
    names = [u.name for u in items]
    for u in items:
        if u.name not in allowed_names:
            raise ConfigError(f"montecarlo.uncertain.{u.name} is not an uncertain parameter; allowed: "
                              f"{', '.join(allowed_names)}")
    if len(set(names)) != len(names):
        raise ConfigError(f"montecarlo.uncertain names a parameter twice: {names}")
    # bounded supports are checked against the parameter's own valid range now;
    # unbounded (normal) draws are checked on the samples, before any run
    for u in items:
        if u.name == "alpha" or u.distribution == "normal":
            continue
        for v in u.support:
            try:
                replace(PlantParams(), **{u.name: v})
            except ConfigError as exc:
                raise ConfigError(f"montecarlo.uncertain.{u.name} = {u.distribution}"
                                  f"[{u.low:g}, {u.high:g}] reaches {v:g}, an invalid plant: {exc}") from None
    order = {n: i for i, n in enumerate(allowed_names)}
    return tuple(sorted(items, key=lambda u: order[u.name]))


def _default_uncertain() -> tuple[UncertainParam, ...]:
    return _uncertain_from({
        "alpha": {"distribution": "uniform", "low": -1.0, "high": 1.0},
        "I_h": {"distribution": "uniform", "low": 0.45, "high": 0.55},
        "EI": {"distribution": "uniform", "low": 1.7, "high": 2.3},
        "rho": {"distribution": "uniform", "low": 0.18, "high": 0.22},
        "m": {"distribution": "uniform", "low": 0.48, "high": 0.72},
        "zeta": {"distribution": "uniform", "low": 0.0, "high": 0.02},
    })


@dataclass(frozen=True)
class MonteCarloParams:
    """The Monte Carlo robustness study (stage ``montecarlo``): what is uncertain and how much.

    Every run ``i`` draws its uncertain parameters and its noise seed from
    ``np.random.SeedSequence(seed, spawn_key=(i, ...))`` alone, so a run does
    not depend on which worker runs it, nor on ``n_samples``.

    Attributes
    ----------
    n_samples : int
        Sampled plants (each with its own alpha and noise seed); every
        controller runs on each, so the study has ``n_samples x controllers`` runs.
    seed : int
        Study seed of the samples and of the noise.
    uncertain : tuple of UncertainParam
        The uncertainty set, from the TOML table ``[montecarlo.uncertain]``,
        e.g. ``EI = {distribution = "uniform", low = 1.7, high = 2.3}``.
        Plant fields not named keep their ``[plant]`` value; alpha, if not
        named, is the midpoint of ``[disturbance]``'s alpha range.
    reference : str
        Reference trajectory (``"sine"``, ``"square"``, ...; design/simulate.py).
    noise : bool
        Inject the measurement noise of ``[simulation]`` (its own stream per sample).
    horizon_s : float
        Simulated time per run [s]; the sample rate is ``simulation.sample_rate_hz``.
    record_every : int
        Metrics are computed on every ``record_every``-th controller sample
        (10: 100 Hz at 1 kHz); divergence is checked at every sample.
    samples_per_task : int
        Samples per task (each task simulates them for every controller in one
        batched call). Fixes the partition of the work, so results do not depend
        on the number of workers.
    worst_runs : int
        Rows of the worst-runs table, and starting points of the worst-case search.
    """

    n_samples: int = 600
    seed: int = 20201
    uncertain: tuple[UncertainParam, ...] = field(default_factory=_default_uncertain)
    reference: str = "sine"
    noise: bool = True
    horizon_s: float = 20.0
    record_every: int = 10
    samples_per_task: int = 300
    worst_runs: int = 5

    def __post_init__(self) -> None:
        check_int("montecarlo.n_samples", self.n_samples, 1, 10**8)
        check_int("montecarlo.seed", self.seed, 0)
        object.__setattr__(self, "uncertain", _uncertain_from(self.uncertain))
        check_choice("montecarlo.reference", self.reference, ("sine", "square", "square_wave", "step", "zero"))
        if not isinstance(self.noise, bool):
            raise ConfigError(f"montecarlo.noise must be true or false, got {self.noise!r}")
        check_range("montecarlo.horizon_s", self.horizon_s, 0, 1e4, lo_open=True, unit="s")
        check_int("montecarlo.record_every", self.record_every, 1, 10**6)
        check_int("montecarlo.samples_per_task", self.samples_per_task, 1, 10**5)
        check_int("montecarlo.worst_runs", self.worst_runs, 1, 1000)

    def param(self, name: str) -> UncertainParam | None:
        """The uncertain parameter called ``name``, or None if it is not uncertain."""
        return next((u for u in self.uncertain if u.name == name), None)


@dataclass(frozen=True)
class ClusterParams:
    """Where the Monte Carlo runs execute. Not part of any stage's cache key: it cannot change a result.

    Attributes
    ----------
    scheduler : str
        ``""``: a local Dask cluster (``n_workers`` processes, one thread each);
        ``"serial"``: in this process, no Dask; ``"tcp://host:port"``: an
        existing Dask scheduler. The ``--scheduler`` option and the environment
        variable ``FLEXSTUDY_SCHEDULER`` take precedence, in that order.
    n_workers : int
        Local worker processes; 0 = one per core.
    connect_timeout_s : float
        How long to try to reach an existing scheduler [s].
    """

    scheduler: str = ""
    n_workers: int = 0
    connect_timeout_s: float = 5.0

    def __post_init__(self) -> None:
        if not isinstance(self.scheduler, str) or not (
                self.scheduler in ("", "serial") or "://" in self.scheduler):
            raise ConfigError(f"cluster.scheduler must be '', 'serial' or an address such as "
                              f"'tcp://host:8786', got {self.scheduler!r}")
        check_int("cluster.n_workers", self.n_workers, 0, 4096)
        check_range("cluster.connect_timeout_s", self.connect_timeout_s, 0, 600, lo_open=True, unit="s")


@dataclass(frozen=True)
class Study:
    """A whole study: one section per stage family; each defaults to the paper."""

    plant: PlantParams = field(default_factory=PlantParams)
    disturbance: DisturbanceParams = field(default_factory=DisturbanceParams)
    discretisation: DiscretisationParams = field(default_factory=DiscretisationParams)
    fuzzy: FuzzyParams = field(default_factory=FuzzyParams)
    weighting: WeightingParams = field(default_factory=WeightingParams)
    controller: ControllerParams = field(default_factory=ControllerParams)
    simulation: SimulationParams = field(default_factory=SimulationParams)
    sweep: SweepParams = field(default_factory=SweepParams)
    certificates: CertificateParams = field(default_factory=CertificateParams)
    design: DesignParams = field(default_factory=DesignParams)
    montecarlo: MonteCarloParams = field(default_factory=MonteCarloParams)
    cluster: ClusterParams = field(default_factory=ClusterParams)
    name: str = "paper"

    def __post_init__(self) -> None:
        d, s = self.disturbance, self.sweep
        if s.alpha_min < d.alpha_min or s.alpha_max > d.alpha_max:
            raise ConfigError(
                f"sweep alpha range [{s.alpha_min:g}, {s.alpha_max:g}] must lie inside "
                f"disturbance alpha range [{d.alpha_min:g}, {d.alpha_max:g}]"
            )
        steps = self.sweep.n_alpha * self.simulation.steps_per_run
        if steps > MAX_SWEEP_STEPS:
            # a run-time estimate before the loop starts
            raise ConfigError(
                f"sweep.n_alpha * integration steps per run = {self.sweep.n_alpha} * "
                f"{self.simulation.steps_per_run:.3g} = {steps:.3g}; allowed at most {MAX_SWEEP_STEPS:.0e} "
                f"(about 5 us per alpha value and step: this sweep would take about "
                f"{steps * 5e-6 / 3600:.2g} h); lower sweep.n_alpha to at most "
                f"{int(MAX_SWEEP_STEPS // self.simulation.steps_per_run)}"
            )
        n = self.discretisation.n_modes
        if n > MAX_MODES:
            # a study-level bound: internal models (the truncation study) keep more modes
            raise ConfigError(_n_modes_message(n))
        if n > 0:
            w = self.plant.mode_frequency_estimate(n)
            if not w <= MAX_MODE_FREQUENCY:
                raise ConfigError(
                    f"flexible mode {n} (discretisation.n_modes = {n}) lies near {w:.3g} rad/s "
                    f"(clamped, no tip mass); allowed at most {MAX_MODE_FREQUENCY:.0e} "
                    "rad/s, above which fewer than 4 digits of the rigid dynamics survive beside omega^2: "
                    "keep fewer modes or a softer link"
                )
        self._check_feasible()
        if self.design.start_blend_s > self.simulation.metric_start:
            raise ConfigError(
                f"design.start_blend_s = {self.design.start_blend_s:g} s must be at most the metric's start "
                f"simulation.metric_start_s = {self.simulation.metric_start:g} s (the start-up is not measured: "
                "it must be over when the metric begins)")
        if self.simulation.metric_start_s is not None and \
                not self.montecarlo.horizon_s > self.simulation.metric_start_s:
            raise ConfigError(
                f"montecarlo.horizon_s = {self.montecarlo.horizon_s:g} s must exceed simulation.metric_start_s "
                f"= {self.simulation.metric_start_s:g} s: the tracking metric is the mean |e| after that start"
            )
        a = self.montecarlo.param("alpha")
        if a is not None and a.distribution != "normal" and (
                a.low < d.alpha_min or a.high > d.alpha_max):
            raise ConfigError(
                f"montecarlo.uncertain.alpha range [{a.low:g}, {a.high:g}] must lie inside "
                f"disturbance alpha range [{d.alpha_min:g}, {d.alpha_max:g}]"
            )

    def _check_feasible(self) -> None:
        """Refuse a study whose design is impossible, before any stage runs (issue 22).

        Two necessary conditions of the rigid loop ``J theta'' = tau + d(theta_dot)``, each
        refused only :data:`FEASIBILITY_FACTOR` times beyond it:

        * the slope of eq. 18, ``c - b alpha``, varies by ``b (alpha_max - alpha_min)``
          over the interval; an alpha-independent feedback (the controller, and the fuzzy
          estimator fitted over the whole interval, which takes out the slope's mean) leaves
          half of it as anti-damping at one end, which only the rate gain can overcome: it
          must be within ``design.bounds.gain[1]``, the largest rate gain k / phi the design
          may use;
        * under a white torque noise of power P (the ``"torque"`` reading of
          ``design.noise_readings``), any controller has
          ``rms(theta_dot) rms(tau) >= E[theta_dot tau] = P / (2 J)`` (Cauchy-Schwarz; in
          steady state the controller absorbs the power the noise puts in, ``P / (2 J)``
          with ``J`` the rigid inertia, and more with the hub's own ``1 / I_h``), so
          ``design.rate_rms_max * design.torque_rms_max`` must be at least that.
        """
        d, spec, sim = self.disturbance, self.design, self.simulation
        k = FEASIBILITY_FACTOR
        g_hi = spec.bounds_map["gain"][1]
        need = d.b * (d.alpha_max - d.alpha_min) / 2.0
        if need > k * g_hi:
            raise ConfigError(
                f"disturbance.b = {d.b!r} N m: the disturbance's slope c - b alpha (eq. 18) varies by "
                f"{2 * need:.3g} N m s/rad over alpha in [{d.alpha_min:g}, {d.alpha_max:g}], and half of "
                f"that ({need:.3g}) is anti-damping that only the rate gain can overcome, but "
                f"design.bounds.gain[1] = {g_hi:g} N m s/rad: no design can stabilise the loop. "
                f"disturbance.b must be <= {k * 2 * g_hi / (d.alpha_max - d.alpha_min):.3g} N m "
                f"({k:g} times the bound; or raise design.bounds.gain)"
            )
        if "torque" in spec.noise_readings:
            P = sim.power_of("torque")
            J = self.plant.J_rigid
            have = spec.rate_rms_max * spec.torque_rms_max
            key = ("simulation.torque_noise_power" if sim.torque_noise_power is not None
                   else "simulation.noise_power")
            if P / (2.0 * J) > k * have:
                raise ConfigError(
                    f"{key} = {P!r} N^2 m^2 s, read as a hub torque (design.noise_readings), is too large "
                    f"for the design's limits: any controller has rms(theta_dot) * rms(tau) >= P / (2 J) = "
                    f"{P / (2 * J):.3g} (J = {J:.4g} kg m^2), but design.rate_rms_max * "
                    f"design.torque_rms_max = {have:.3g}: {key} must be <= {k * 2 * J * have:.3g} "
                    f"N^2 m^2 s ({k:g} times the bound), or those limits raised, or 'torque' dropped from "
                    "design.noise_readings"
                )

    def section(self, name: str) -> Any:
        """Return the section called ``name`` (``"plant"``, ``"fuzzy"``, ...)."""
        if name not in _SECTIONS:
            raise ConfigError(f"unknown section {name!r}; known: {', '.join(_SECTIONS)}")
        return getattr(self, name)

    def replace(self, **sections: Any) -> Study:
        """Copy with some sections replaced (each a dataclass instance)."""
        return replace(self, **sections)


def _n_modes_message(n: Any) -> str:
    return (f"discretisation.n_modes must be an integer in [0, {MAX_MODES}], got {n!r}: "
            "the certificates' LMIs grow with every mode, their time about like n_modes^4 "
            "(measured: 17 s at 4 modes, 40 s at 8, 570 s at 16)")


_SECTIONS: dict[str, type] = {
    "plant": PlantParams,
    "disturbance": DisturbanceParams,
    "discretisation": DiscretisationParams,
    "fuzzy": FuzzyParams,
    "weighting": WeightingParams,
    "controller": ControllerParams,
    "simulation": SimulationParams,
    "sweep": SweepParams,
    "certificates": CertificateParams,
    "design": DesignParams,
    "montecarlo": MonteCarloParams,
    "cluster": ClusterParams,
}


def _section_from_dict(name: str, cls: type, raw: Any) -> Any:
    if not isinstance(raw, dict):
        raise ConfigError(f"[{name}] must be a table of keys, got {raw!r}")
    allowed = {f.name for f in fields(cls)}
    unknown = sorted(set(raw) - allowed)
    if unknown:
        raise ConfigError(
            f"unknown key(s) {', '.join(f'{name}.{k}' for k in unknown)}; "
            f"allowed in [{name}]: {', '.join(sorted(allowed))}"
        )
    kwargs = {k: (tuple(v) if isinstance(v, list) else v) for k, v in raw.items()}
    try:
        return cls(**kwargs)
    except TypeError as exc:  # e.g. a table where a number belongs
        raise ConfigError(f"[{name}]: {exc}") from None


def study_from_dict(raw: dict[str, Any]) -> Study:
    """Build a :class:`Study` from a nested dict (a parsed TOML document).

    Raises
    ------
    ConfigError
        On an unknown section or key, a wrong type or an out-of-range value.
    """
    if not isinstance(raw, dict):
        raise ConfigError(f"config must be a table, got {type(raw).__name__}")
    unknown = sorted(set(raw) - set(_SECTIONS) - {"name"})
    if unknown:
        raise ConfigError(
            f"unknown section(s) {', '.join(map(repr, unknown))}; known: {', '.join(_SECTIONS)}"
        )
    disc = raw.get("discretisation")
    if isinstance(disc, dict) and isinstance(disc.get("n_modes"), int) and not isinstance(
            disc.get("n_modes"), bool) and disc["n_modes"] > MAX_MODES:
        # a study-level limit, below the mesh's 2 n_elements (DiscretisationParams): name the real one
        raise ConfigError(_n_modes_message(disc["n_modes"]))
    name = raw.get("name", "study")
    if not isinstance(name, str) or not name:
        raise ConfigError(f"name must be a non-empty string, got {name!r}")
    kwargs = {
        key: _section_from_dict(key, cls, raw[key]) for key, cls in _SECTIONS.items() if key in raw
    }
    return Study(name=name, **kwargs)


def load_config(path: str | Path) -> Study:
    """Load a study configuration from a TOML file.

    Parameters
    ----------
    path : str or Path
        TOML file with optional sections ``[plant]``, ``[disturbance]``, ...;
        a missing section or key takes the paper's default.

    Raises
    ------
    ConfigError
        If the file cannot be read or parsed, or a key is unknown or invalid.
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"cannot read config {str(p)!r}: {exc.strerror}") from exc
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"config {p.name!r} is not UTF-8 text (TOML must be): found byte 0x{data[exc.start]:02x} "
            f"at offset {exc.start}"
        ) from exc
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config {p.name!r} is not valid TOML: {exc}") from exc
    except RecursionError:
        # tomllib parses nested arrays and inline tables recursively
        raise ConfigError(f"config {p.name!r} nests arrays or tables too deeply to parse (no key of a "
                          "study nests more than two levels)") from None
    try:
        return study_from_dict(raw)
    except ConfigError:
        raise
    except (RecursionError, TypeError, ValueError, OverflowError, AttributeError) as exc:
        # a value of a shape no check expected (e.g. an array of tables where a number belongs)
        raise ConfigError(f"config {p.name!r}: {type(exc).__name__}: {exc}".splitlines()[0]) from None
