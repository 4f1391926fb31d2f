"""The design model: the sampled loop the simulator runs, linearised, in casadi (issue 18).

What the optimiser (:mod:`design.optimise`) predicts is what :mod:`design.simulate` measures, up
to the linearisation alone:

Plant
    The kept-mode link linearised about theta_dot = 0 (eq. 18), ``x' = A(alpha) x + G u``,
    sampled exactly: the torque is held over each period h (ZOH, ``Ad, Bd``), and the part of
    the disturbance that varies within a period along the reference (below) is integrated
    exactly, ``int_0^h exp(A (h - s)) G f(t_k + s) ds``.
Controller
    The discrete controller exactly as run, on ``y_k = theta_m,k - theta_d,k``:
    ``z_k+1 = Ak z_k + Bk y_k``, ``tau_k = Ck z_k + Dk y_k + tau_ff,k`` (no computation delay:
    the simulator applies tau_k from t_k on).
Feedforward
    ``tau_ff = J theta_d'' - d_ff(theta_d')`` (or the model inverse of the link in place of
    ``J theta_d''``: :mod:`design.inverse`, its start from rest as a sum of its poles' powers,
    carried exactly like the harmonics): ``"midrange"`` uses the midrange of d over the
    alpha interval (what a controller that does not know alpha can do best in the worst case),
    ``"known"`` uses d(theta_d'; alpha) itself (the limit of an estimate that has converged:
    :mod:`design.adaptive`).
Disturbance along the reference
    ``d(theta'; alpha) = d(theta_d'; alpha) + (c - b alpha)(theta' - theta_d') + O(delta^2)``:
    the loop's A(alpha) carries the second term, so the sine drives the plant with the known
    periodic torque ``d(theta_d'; alpha) - (c - b alpha) theta_d'`` (harmonics 0..8 of 1 rad/s,
    exact integrals over each period) besides tau_ff.
Start-up (:mod:`design.startup`)
    A controller with a start-up trajectory sees ``r = theta_d - delta`` on [0, T] in place of
    theta_d, r' and r'' included: its feedforward's inertia term (``J`` or the model inverse) acts
    on r'' and its d_ff on r', and the plant meets d along r' (the hub follows r, not theta_d). By
    superposition the deterministic e is that of theta_d plus the loop's response to the
    differences ``(-delta, -delta', dq)`` entering as the reference, its rate and a held torque,
    with ``dq = inertia(-delta'') + tau_ff(r') - tau_ff(theta_d') + d_lin(r') - d_lin(theta_d')``
    (d_lin the part of d the loop's A does not carry; within a
    period at its midpoint: an O(h^2) quadrature, the only one). From T on they vanish but for
    the model inverse's response to -delta'', which rings on (its lightly damped clamped modes:
    up to 3.4-5.1 N m after T for T = 1 s, 2.9-4.3 N m in a 20 s run's last second), a sum of its
    poles' powers carried in
    closed form; so from sample K the response is ``c_e A^(k - K) xi_K`` plus that ringing's,
    xi_K the state the inputs leave at K (exact, in blocks of :data:`START_BLOCK` samples).
    A jump blend (the square pulse's edge, :mod:`design.startup` "Jumps") is the same
    superposition later in the run: its differences (its own model-inverse ringing included,
    filtered from rest) are a tail of the three inputs from K on, carried from each metric
    point to the next (exact). The unit-step peak constraints stay those of the unblended step
    (the feedback's torque): a bound on the feedback, not the torque the blended square takes.
Learning alpha (:func:`design.adaptive.learning_torque`)
    An adaptive design's feedforward uses the estimate alpha_hat, not alpha: while the estimator
    learns, the "known" feedforward is off by ``d(r'; alpha) - d(r'; alpha_hat)``. With a start-up
    that torque error, alpha_hat from the estimator run along the start-up's trajectory, enters as
    one more held torque: on [0, K) with the start-up's inputs, from K on (the sine: alpha_hat
    still converging) as a tail whose response is carried from each metric point to the next
    (exact, one block per gap). The estimate's own noise is not modelled.
Noise
    Simulink's band-limited white noise as the simulator draws it: one Gaussian value of
    variance P / Ts held over Ts = M h (M = 100 samples at the defaults), on theta_m or added to
    the held torque. Its covariance through the loop is exact: at the hold boundaries the
    lifted system ``xi_(j+1)M = A^M xi_jM + Gamma nu_j`` has the stationary covariance of a
    discrete Lyapunov equation; within a hold, offset i adds ``A^i`` and ``Gamma_i``; from rest
    the covariance at block j is ``S - Phi^j S Phi'^j`` (the transient). The rms noise torque and
    rate are means over the metric window's holds of that covariance from rest, as measured.
    The loop the noise meets is linearised about the hub's motion: at rest for the square pulse
    (the hub rests between its edges), and for the sine with d's slope averaged along it,
    ``mean over t of d'(cos t) = c - b alpha I_0(alpha)`` (the loop's A with that slope): d's
    slope varies by a factor e^2 over the sine's period at |alpha| = 1, and the slope at rest
    misstates the rms noise rate there by up to 20 % (an LQG under the torque noise at alpha = -1,
    64 seeds; tests/unit/test_sampled_loop.py); the averaged slope halves that (-9 %): the slope's
    variation within the period is not modelled. The decay margin holds for both loops. What is
    averaged is the slope only; the sine's deterministic response keeps the exact periodic
    forcing above.
Metric (:data:`METRIC`)
    The study's tracking metric, the mean of |e| over the samples t in [start, horizon]
    (defaults 2 s and 20 s) of a run from rest, e = theta_d - theta. The linear loop makes e_k
    Gaussian with the deterministic mean m_k (steady state plus the transient from rest, both
    exact) and the variance s_k^2 above; E|e_k| is the folded-normal mean
    ``s sqrt(2/pi) exp(-m^2 / 2 s^2) + m erf(m / (s sqrt 2))``, averaged over a grid of every
    ``grid_step``-th sample of the window.

Every quantity is a casadi expression of the controller matrices, so the design NLP has exact
derivatives. :func:`predict` evaluates one controller numerically (the design stage's table
of predictions beside the simulation's measurements).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np
import scipy.linalg

from design.casadi_linalg import dlyap, matrix_power, spectral_radius
from design.params import DisturbanceParams, SimulationParams
from design.plant import FlexibleLink
from design.sensor import noise_index

__all__ = ["METRIC", "LoopGrid", "PlantSampling", "Forcing", "plant_sampling", "feedforward_torque",
           "LoopPrediction", "loop_prediction", "FEEDFORWARDS", "REFERENCE_HARMONICS"]

#: The study's tracking metric, in words (every table that reports it says so).
METRIC = "mean |e| over t in [{start:g}, {end:g}] s of a run from rest (e = theta_d - theta)"
#: Feedforward readings of :func:`feedforward_torque`.
FEEDFORWARDS = ("midrange", "known", "fuzzy", "none")
#: Samples per block of the start-up's input sum (:func:`_start_response`).
START_BLOCK = 25
#: Harmonics of the sine's 1 rad/s kept in the periodic forcing (the disturbance along
#: cos t has harmonic k of size b I_k(alpha) ~ b / (2^k k!): 8 leave < 1e-7 N m).
REFERENCE_HARMONICS = 8


@dataclass(frozen=True)
class LoopGrid:
    """Sampling of the design model and the quadrature of the metric.

    Attributes
    ----------
    h : float
        Sample period [s].
    hold : int
        Samples per held noise value (Ts / h).
    start, end : int
        First and last sample of the metric window.
    step : int
        Spacing of the metric's quadrature points [samples]; after a jump of the reference
        they are every sample for ``fine`` samples, then every ``medium_step`` up to ``medium``.
    """

    h: float
    hold: int
    start: int
    end: int
    step: int = 40
    fine: int = 50
    medium: int = 400
    medium_step: int = 5

    @classmethod
    def from_simulation(cls, sim: SimulationParams, start_s: float, **kw) -> LoopGrid:
        """The grid of the simulator's sampling (``sim``) and a metric window from ``start_s``."""
        h = 1.0 / float(sim.sample_rate_hz)
        n = int(round(sim.horizon_s * sim.sample_rate_hz))
        idx = noise_index(2 * max(1, int(round(sim.noise_sample_time / h))), sim.sample_rate_hz,
                          sim.noise_sample_time)
        hold = int(np.argmax(idx > 0)) or 1
        if not np.array_equal(idx, np.arange(idx.size) // hold):
            raise ValueError(f"simulation.noise_sample_time = {sim.noise_sample_time!r} s must be a whole "
                             f"number of sample periods ({h!r} s) for the design model")
        start = int(round(start_s * sim.sample_rate_hz))
        if not 0 <= start < n:
            raise ValueError(f"the metric start {start_s!r} s must lie in [0, {sim.horizon_s!r}) s")
        return cls(h=h, hold=hold, start=start, end=n, **kw)

    @property
    def n_samples(self) -> int:
        """Samples in the metric window."""
        return self.end - self.start + 1

    def points(self, edges: tuple[int, ...] = ()) -> tuple[np.ndarray, np.ndarray]:
        """Quadrature of the sample mean over the window: points k and weights w with
        ``mean_k f_k ~ sum w f(k)`` (sum w = 1).

        The window is split at the reference's jumps ``edges`` (the first sample of each new
        value); on each piece the sum over samples is the trapezoidal rule plus half of each
        end value (Euler-Maclaurin), exact for piecewise-linear f; points are refined after
        each jump, where e changes fastest.
        """
        cuts = sorted({self.start, *[e for e in edges if self.start < e <= self.end]})
        ks, ws = [], []
        for a, b in zip(cuts, [*cuts[1:], self.end + 1], strict=True):
            b -= 1  # the piece [a, b] of samples
            if a > b:
                continue
            pts = [a]
            jump = a in edges
            k = a
            while k < b:
                if jump and k - a < self.fine:
                    k += 1
                elif jump and k - a < self.medium:
                    k += self.medium_step
                else:
                    k += self.step
                pts.append(min(k, b))
            p = np.unique(np.array(pts))
            w = np.zeros(p.size)
            if p.size > 1:
                d = np.diff(p).astype(float)
                w[:-1] += d / 2.0
                w[1:] += d / 2.0
            w[0] += 0.5
            w[-1] += 0.5
            ks.append(p)
            ws.append(w)
        k, w = np.concatenate(ks), np.concatenate(ws)
        return k, w / self.n_samples


@dataclass(frozen=True)
class Forcing:
    """The sine's periodic inputs of one plant and feedforward, as harmonics of 1 rad/s.

    ``v(t) = sum_m V_m exp(j m t)``, m = -K..K, stored for m = 0..K (``V_-m = conj V_m``).

    Attributes
    ----------
    ref : ndarray, complex (K+1,)
        theta_d = sin t.
    ref_rate : ndarray, complex (K+1,)
        theta_d' = cos t (what the controller is given as the reference rate).
    torque : ndarray, complex (K+1,)
        tau_ff at the samples (held) [N m].
    plant : ndarray, complex (K+1, n)
        The within-period disturbance along the reference, integrated over one period from
        t_k: the plant state increment per unit exp(j m t_k).
    poles, residues : ndarray, complex (n_w,)
        The start from rest of a model-inverse feedforward's filter (:mod:`design.inverse`):
        the held torque has ``sum_i residues_i poles_i^k`` besides its harmonics.
    """

    ref: np.ndarray
    ref_rate: np.ndarray
    torque: np.ndarray
    plant: np.ndarray
    poles: np.ndarray = field(default_factory=lambda: np.zeros(0, complex))
    residues: np.ndarray = field(default_factory=lambda: np.zeros(0, complex))


@dataclass(frozen=True)
class PlantSampling:
    """The sampled plant at one alpha (numbers; the controller is the only unknown).

    Attributes
    ----------
    alpha : float
    Ad, Bd : ndarray
        ZOH of A(alpha), G over h.
    c_theta, c_rate, c_tip : ndarray, (n,)
        Output rows.
    forcing : dict of Forcing
        Per feedforward reading.
    square_offset : dict of float
        Per feedforward reading: tau_ff(0, 0) + d(0; alpha), the constant torque the square
        pulse leaves on the plant [N m].
    startup : dict
        Per feedforward reading and reference: the start-up's inputs (3, K) -- the reference's,
        its rate's and the held torque's differences (module docstring); empty without one.
    Ad_sine, Bd_sine : ndarray or None
        The ZOH of the loop the noise meets along the sine (d's slope averaged along it; module
        docstring); None: that at rest.
    """

    alpha: float
    Ad: np.ndarray
    Bd: np.ndarray
    c_theta: np.ndarray
    c_rate: np.ndarray
    c_tip: np.ndarray
    forcing: dict
    square_offset: dict
    startup: dict = field(default_factory=dict)
    Ad_sine: np.ndarray | None = None
    Bd_sine: np.ndarray | None = None


@dataclass(frozen=True)
class StartInputs:
    """What the start-up adds to the loop's inputs (module docstring).

    Attributes
    ----------
    u : ndarray, (3, K)
        Differences of the reference, its rate and the held torque on samples 0..K-1.
    poles, amplitudes : ndarray, complex (n_w,)
        From sample K on, the model inverse's filter still rings: the held torque has
        ``sum_l amplitudes_l poles_l^(k - K)`` (real in sum); empty without the filter.
    tail : ndarray, (3, n_t)
        More of the three inputs on samples K, K + 1, ...: the held torque of the estimate of alpha
        still learning (module docstring), and a jump blend's reference, rate and torque
        (:mod:`design.startup`, "Jumps"; its model inverse's ringing included); n_t = 0 for none.
    """

    u: np.ndarray
    poles: np.ndarray
    amplitudes: np.ndarray
    tail: np.ndarray = field(default_factory=lambda: np.zeros((3, 0)))


#: (the filter's numbers, the input's shape and bytes, final_state) -> output: the inverse's runs
#: along the start-up, which depend on the reference alone, not on alpha or the feedforward
#: reading (a plant sampling asks for the same few runs at every alpha, and every design of a
#: process for the same ones; each is a Python loop over the run). Per process; at most
#: _INVERSE_RUNS_MAX entries (~300 kB each at the paper study's 20 001 samples).
_INVERSE_RUNS: dict = {}
_INVERSE_RUNS_MAX = 32
_INVERSE_RUNS_LOCK = threading.Lock()


def _inverse_run(inverse, r_ddot: np.ndarray, final_state: bool):
    """``inverse.run(r_ddot, final_state=...)``, remembered: the same numbers, since the run is a
    pure function of the filter's matrices and its input, and both are in the key (by value: a
    filter changed in place, or a new filter with another's id, is a new key). The outputs are
    read-only, so no caller can change a shared one."""
    x = np.ascontiguousarray(r_ddot, dtype=float)
    key = (type(inverse).__qualname__,
           *(np.ascontiguousarray(m, dtype=float).tobytes() for m in (inverse.Ad, inverse.Bd, inverse.C)),
           np.shape(inverse.Ad), float(inverse.D), float(inverse.h), x.shape, x.tobytes(), bool(final_state))
    with _INVERSE_RUNS_LOCK:
        hit = _INVERSE_RUNS.get(key)
    if hit is not None:
        return hit
    out = inverse.run(x, final_state=final_state)
    for a in (out if final_state else (out,)):
        a.flags.writeable = False
    with _INVERSE_RUNS_LOCK:
        while len(_INVERSE_RUNS) >= _INVERSE_RUNS_MAX:
            _INVERSE_RUNS.pop(next(iter(_INVERSE_RUNS)))
        _INVERSE_RUNS[key] = out
    return out


def _start_inputs(startup, kind: str, ref: str, J_ff: float, dist: DisturbanceParams, alpha: float,
                  slope: float, estimator=None, inverse=None, learning=None, n: int | None = None) -> StartInputs:
    """:class:`StartInputs` of ``ref`` for the feedforward reading ``kind``; ``learning`` the torque
    error of learning alpha on samples 0, 1, ... (module docstring), or None; ``n`` the run's
    samples (needed with a jump blend, whose inputs come later in the run: the tail)."""
    from design.simulate import reference

    h = startup.h
    ref0 = reference(ref, 0.0)
    K = int(math.ceil(startup.T / h))  # the first sample where delta is 0 (its own arithmetic says)
    while any(np.any(np.asarray(x) != 0) for x in startup.delta(K * h, ref0.r, ref0.r_dot)):
        K += 1
    jumps = startup.jump_T > 0
    if jumps and n is None:
        raise ValueError("a start-up with a jump blend needs the run's sample count n")
    N = max(K, int(n)) if jumps else K
    t = np.arange(N) * h
    rs = reference(ref, t)
    rd = np.asarray(rs.r_dot, float)
    d0, d1, d2 = startup.offsets(rs.r, rd)
    _, d1m, _ = startup.offsets(rs.r, rd, mid=True)
    rdm = np.asarray(reference(ref, t + 0.5 * h).r_dot, float)

    def ff(w):
        return np.asarray(feedforward_torque(kind, 0.0, dist, alpha, np.zeros_like(w), w, estimator=estimator),
                          float)

    def lin(w):
        return dist.torque(w, alpha) - slope * w

    poles = amps = np.zeros(0, complex)
    if inverse is None:
        inertia = -J_ff * d2
    else:
        # the start-up's part [0, K) rings on from K in closed form; the rest (a jump's blend) is
        # filtered from rest at K and joins the tail (superposition: the filter is linear)
        head, w = _inverse_run(inverse, -d2[:K], True)
        rest = -d2[K:]
        inertia = np.concatenate([head, _inverse_run(inverse, rest, False) if np.any(rest) else np.zeros(rest.size)])
        if inverse.n_states:
            poles, V = np.linalg.eig(inverse.Ad)
            amps = (np.asarray(inverse.C, float) @ V) * np.linalg.solve(V, w)
    dq = inertia + (ff(rd - d1) - ff(rd)) + (lin(rdm - d1m) - lin(rdm))
    u = np.stack([-d0, -d1, dq])
    tail = u[:, K:].copy()
    if learning is not None:
        learning = np.asarray(learning, dtype=float)
        u[2, :K] = u[2, :K] + learning[:K]
        extra = learning[K:]
        if extra.size > tail.shape[1]:
            tail = np.concatenate([tail, np.zeros((3, extra.size - tail.shape[1]))], axis=1)
        tail[2, :extra.size] = tail[2, :extra.size] + extra
    nz = np.flatnonzero(np.any(tail != 0, axis=0))
    tail = tail[:, :nz[-1] + 1] if nz.size else np.zeros((3, 0))
    return StartInputs(u[:, :K], poles, amps, tail)


def feedforward_torque(kind: str, J: float, dist: DisturbanceParams, alpha: float | None,
                       r_ddot, r_dot, xp=np, estimator=None):
    """tau_ff = J theta_d'' - d_ff(theta_d') [N m].

    Parameters
    ----------
    kind : str
        ``"midrange"``: d_ff = a + c theta_d' + b (exp(-alpha_min theta_d') +
        exp(-alpha_max theta_d')) / 2, the midrange of d over the alpha interval (d is monotone in
        alpha at fixed theta_d'); ``"known"``: d_ff = d(theta_d'; alpha); ``"none"``: no
        feedforward (0).
    alpha : float or array_like or None
        The alpha of ``"known"`` (an estimate alpha_hat in :mod:`design.adaptive`).
    """
    if kind == "none":
        return 0.0 * r_dot
    if kind == "known":
        d = dist.torque(r_dot, alpha, xp) if xp is not np else dist.torque(r_dot, alpha)
    elif kind == "fuzzy":
        if estimator is None:
            raise ValueError("the 'fuzzy' feedforward needs its estimator")
        d = estimator(np.asarray(r_dot, dtype=float))
    elif kind == "midrange":
        e = xp.exp
        d = dist.a + dist.c * r_dot + 0.5 * dist.b * (e(-dist.alpha_min * r_dot) + e(-dist.alpha_max * r_dot))
    else:
        raise ValueError(f"feedforward must be one of {FEEDFORWARDS}, got {kind!r}")
    return J * r_ddot - d


def _harmonics(f, K: int, n: int = 512) -> np.ndarray:
    """V_m, m = 0..K, of a real 2 pi-periodic function (FFT of n samples)."""
    t = np.arange(n) * (2 * np.pi / n)
    return np.fft.rfft(f(t))[: K + 1] / n


def _within_period(A: np.ndarray, G: np.ndarray, h: float, m: int) -> np.ndarray:
    """int_0^h exp(A (h - s)) G exp(j m s) ds: the top-right block of expm([[A, G], [0, j m]] h)."""
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1), dtype=complex)
    M[:n, :n], M[:n, n] = A * h, G * h
    M[n, n] = 1j * m * h
    return scipy.linalg.expm(M)[:n, n]


def _zoh(A: np.ndarray, G: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(Ad, Bd) of x' = A x + G u with u held over h."""
    n = A.shape[0]
    E = scipy.linalg.expm(np.block([[A * h, G[:, None] * h], [np.zeros((1, n + 1))]]))
    return E[:n, :n], E[:n, n]


def plant_sampling(model: FlexibleLink, alpha: float, h: float, J_ff: float,
                   feedforwards: tuple[str, ...] = ("midrange", "known"), estimator=None,
                   inverse=None, startup=None, learning: dict | None = None,
                   n_samples: int | None = None) -> PlantSampling:
    """:class:`PlantSampling` of ``model`` at ``alpha`` with sample period ``h`` [s].

    ``J_ff`` [kg m^2] is the feedforward's inertia; with ``inverse`` (a
    :class:`design.inverse.InverseFeedforward`, period ``h``) the feedforward's ``J theta_d''``
    is that filter instead (``J_ff`` unused), its start from rest included. ``startup`` (a
    :class:`design.startup.StartUp`, period ``h``): the controller's start-up trajectory.
    ``learning`` (reference -> torque error on samples 0, 1, ..., with a start-up only): the
    "known" feedforward's error while alpha is learnt (module docstring). ``n_samples``: the run's
    sample count, needed with a start-up that blends jumps.
    """
    if learning is not None and startup is None:
        raise ValueError("the learning model needs a start-up trajectory (module docstring)")
    if startup is not None and not math.isclose(startup.h, h, rel_tol=1e-12):
        raise ValueError(f"the start-up's h = {startup.h!r} s differs from h = {h!r} s")
    if inverse is not None and not math.isclose(inverse.h, h, rel_tol=1e-12):
        raise ValueError(f"the inverse feedforward's h = {inverse.h!r} s differs from h = {h!r} s")
    A = model.A(float(alpha))
    G = model.G
    Ad, Bd = _zoh(A, G, h)
    dist = model.disturbance
    a_ = float(alpha)
    mean_slope = float(_harmonics(lambda t: dist.c - dist.b * a_ * np.exp(-a_ * np.cos(t)), 0)[0].real)
    A_s = A.copy()
    A_s[:, model.theta_dot_index] += G * (mean_slope - dist.slope(a_))
    Ad_s, Bd_s = _zoh(A_s, G, h)
    K = REFERENCE_HARMONICS
    ref = _harmonics(np.sin, K)
    ref_rate = _harmonics(np.cos, K)
    slope = dist.slope(float(alpha))
    cont = _harmonics(lambda t: dist.torque(np.cos(t), float(alpha)) - slope * np.cos(t), K)
    plant = np.array([cont[m] * _within_period(A, G, h, m) for m in range(K + 1)])
    forcing, offset = {}, {}
    J_direct = J_ff if inverse is None else 0.0
    if inverse is None:
        inv_tq, poles, residues = np.zeros(K + 1, complex), np.zeros(0, complex), np.zeros(0, complex)
    else:
        inv_tq, poles, residues = inverse.response(_harmonics(lambda t: -np.sin(t), K))
    for kind in feedforwards:
        offset[kind] = float(np.ravel(feedforward_torque(kind, J_ff, dist, float(alpha), 0.0, np.zeros(1),
                                                         estimator=estimator))[0]
                             + dist.torque(0.0, float(alpha)))
        tq = _harmonics(lambda t, kind=kind: feedforward_torque(kind, J_direct, dist, float(alpha),
                                                                -np.sin(t), np.cos(t), estimator=estimator), K)
        forcing[kind] = Forcing(ref=ref, ref_rate=ref_rate, torque=tq + inv_tq, plant=plant, poles=poles,
                                residues=residues)
    start = {}
    if startup is not None:
        start = {kind: {r: _start_inputs(startup, kind, r, J_ff, dist, float(alpha), slope, estimator, inverse,
                                         (learning or {}).get(r) if kind == "known" else None, n_samples)
                        for r in ("sine", "square")} for kind in feedforwards}
    C = model.C
    return PlantSampling(float(alpha), Ad, Bd, C[0].copy(), C[1].copy(), C[2].copy(), forcing, offset, start,
                         Ad_s, Bd_s)


# --------------------------------------------------------------------------- the closed loop
@dataclass
class _Loop:
    """The sampled closed loop xi = [x; y_f; s; z] (casadi): plant, the simulator's derivative
    filter (its last output y_f and last measured angle s; absent when tau_f = 0) and the
    controller, with its input columns and output rows."""

    A: ca.MX
    b_noise: dict  # reading -> input column of the held noise value
    d_noise: dict  # reading -> (e, tau, rate) feedthrough of the noise value
    b_ref: ca.MX  # theta_d
    b_refdot: ca.MX  # theta_d'
    b_torque: ca.MX  # a held torque (tau_ff)
    b_plant: ca.DM  # a plant-state increment (n x n_cl selector)
    c_e: ca.MX  # e = theta_d - theta: e = c_e xi + 1 * theta_d
    c_tau: ca.MX  # applied torque tau = c_tau xi + d_tau_ref theta_d + d_tau_refdot theta_d' + tau_ff
    d_tau_ref: ca.MX
    d_tau_refdot: ca.MX
    c_rate: ca.MX
    n: int


def _sym(v):
    return v if isinstance(v, ca.MX) else ca.MX(ca.DM(np.atleast_2d(np.asarray(v, float))))


def _loop(ps: PlantSampling, Ak, Bk, Ck, Dk, derivative_tau: float, h: float) -> _Loop:
    """The closed loop of the plant sampling ``ps`` and the discrete controller (Ak, Bk, Ck, Dk)
    on ``u = [theta_m - theta_d, theta_dot_m - theta_d']`` (``Bk``, ``Dk`` with 1 or 2 columns;
    one column: theta_m only). ``theta_dot_m`` is the simulator's filtered derivative
    (:func:`design.sensor.derivative_filter_coefficients`) or, with ``derivative_tau = 0``,
    the true rate."""
    from design.sensor import derivative_filter_coefficients

    Ak, Bk, Ck, Dk = (_sym(v) for v in (Ak, Bk, Ck, Dk))
    if Bk.shape[1] == 1:
        Bk = ca.horzcat(Bk, ca.MX.zeros(Bk.shape[0], 1))
        Dk = ca.horzcat(Dk, ca.MX.zeros(1, 1))
    npl, nk = ps.Ad.shape[0], int(Ak.shape[0])
    filt = derivative_tau > 0
    nf = 2 if filt else 0
    n = npl + nf + nk
    ct = np.asarray(ps.c_theta, float)
    Mx = np.zeros((2, n))  # u = Mx xi + m_n n + m_r theta_d + m_rd theta_d'
    Mx[0, :npl] = ct
    if filt:
        af, bf = derivative_filter_coefficients(h, derivative_tau)
        Mx[1, :npl] = bf * ct
        Mx[1, npl] = af
        Mx[1, npl + 1] = -bf
        m_n = np.array([[1.0], [bf]])
    else:
        Mx[1, :npl] = ps.c_rate
        m_n = np.array([[1.0], [0.0]])
    m_r = np.array([[-1.0], [0.0]])
    m_rd = np.array([[0.0], [-1.0]])
    Mx, m_n, m_r, m_rd = (ca.DM(v) for v in (Mx, m_n, m_r, m_rd))
    Ez = ca.DM.zeros(nk, n)  # z = Ez xi
    Ez[:, npl + nf:] = ca.DM.eye(nk)
    Ex = ca.DM.zeros(npl, n)
    Ex[:, :npl] = ca.DM.eye(npl)
    c_tau = ca.mtimes(Ck, Ez) + ca.mtimes(Dk, Mx)  # tau = c_tau xi + Dk (m_n n + ...)
    Ad, Bd = ca.DM(ps.Ad), ca.DM(ps.Bd)
    rows = [ca.mtimes(Ad, Ex) + ca.mtimes(Bd, c_tau)]
    if filt:
        rows += [Mx[1, :], Mx[0, :]]  # y_f' = theta_dot_m = u2 + theta_d'; s' = theta_m = u1 + theta_d
    rows.append(ca.mtimes(Ak, Ez) + ca.mtimes(Bk, Mx))
    A = ca.vertcat(*rows)

    def col(m_vec, filt_part):
        parts = [ca.mtimes(Bd, ca.mtimes(Dk, m_vec))]
        if filt:
            parts.append(ca.DM(filt_part))
        parts.append(ca.mtimes(Bk, m_vec))
        return ca.vertcat(*parts)

    b_n = col(m_n, [[bf], [1.0]] if filt else [[0.0], [0.0]])
    b_r = col(m_r, [[0.0], [0.0]])
    b_rd = col(m_rd, [[0.0], [0.0]])
    b_tq = ca.vertcat(Bd, ca.DM.zeros(nf + nk, 1))
    sel = ca.DM.zeros(n, npl)
    sel[:npl, :npl] = ca.DM.eye(npl)
    c_e = ca.horzcat(ca.DM(-ct).T, ca.DM.zeros(1, nf + nk))
    c_rate = ca.horzcat(ca.DM(ps.c_rate).T, ca.DM.zeros(1, nf + nk))
    zero = ca.MX(0.0)
    d_tau_n = ca.mtimes(Dk, m_n)
    return _Loop(
        A=A,
        b_noise={"theta": b_n, "torque": b_tq},
        d_noise={"theta": (zero, d_tau_n, zero), "torque": (zero, ca.MX(1.0), zero)},
        b_ref=b_r, b_refdot=b_rd, b_torque=b_tq, b_plant=sel, c_e=c_e, c_tau=c_tau,
        d_tau_ref=ca.mtimes(Dk, m_r), d_tau_refdot=ca.mtimes(Dk, m_rd), c_rate=c_rate, n=n,
    )


def _lifted(A, b, hold: int):
    """(A^M, Gamma_M = sum_{i<M} A^i b) by binary powering."""
    P, G = ca.DM.eye(A.shape[0]), ca.DM.zeros(A.shape[0], b.shape[1])  # (A^s, Gamma_s) so far
    Pk, Gk = A, b  # (A^(2^j), Gamma_(2^j))
    k = int(hold)
    while k:
        if k & 1:
            G = G + ca.mtimes(P, Gk)  # Gamma_(s+q) = Gamma_s + A^s Gamma_q
            P = ca.mtimes(P, Pk)
        k >>= 1
        if k:
            Gk = Gk + ca.mtimes(Pk, Gk)
            Pk = ca.mtimes(Pk, Pk)
    return P, G


def _power_sum(A, Q, count: int):
    """sum_{i < count} A^i Q A'^i by binary powering (exact for any count, no convergence)."""
    n = A.shape[0]
    Z, P = ca.DM.zeros(n, n), ca.DM.eye(n)
    Zk, Pk = Q, A  # the sum of 2^j terms and A^(2^j)
    k = int(count)
    while k:
        if k & 1:
            Z = Z + ca.mtimes([P, Zk, P.T])
            P = ca.mtimes(P, Pk)
        k >>= 1
        if k:
            Zk = Zk + ca.mtimes([Pk, Zk, Pk.T])
            Pk = ca.mtimes(Pk, Pk)
    return Z


def _power_rows(R, A, count: int):
    """[R; R A; R A^2; ...; R A^(count-1)] (count blocks of R's rows) by doubling: log2(count)
    products of growing height, O(count n^2) work in few nodes."""
    out, P, k, nr = R, A, 1, int(R.shape[0])  # out holds k blocks, P = A^k
    while k < count:
        take = min(k, count - k)
        out = ca.vertcat(out, ca.mtimes(out[: take * nr, :], P))
        k += take
        if k < count:  # take was the old k: the new k is twice it
            P = ca.mtimes(P, P)
    return out


def _rows_at(R, A, ks: np.ndarray):
    """[R A^k for k in ks] stacked (len(ks) blocks of R's rows), for sorted distinct ks >= 0:
    each run of equally spaced ks by :func:`_power_rows` with A^stride."""
    ks = np.asarray(ks, dtype=int)
    if ks.size == 0 or np.any(np.diff(ks) <= 0) or ks[0] < 0:
        raise ValueError("ks must be a non-empty increasing sequence of integers >= 0")
    nr = int(R.shape[0])
    out, prev_k, prev = [], 0, R
    i = 0
    while i < ks.size:
        j = i
        if i + 1 < ks.size:
            stride = int(ks[i + 1] - ks[i])
            j = i + 1
            while j + 1 < ks.size and ks[j + 1] - ks[j] == stride:
                j += 1
        else:
            stride = 1
        count = j - i + 1
        start = ca.mtimes(prev, matrix_power(A, int(ks[i] - prev_k)))
        rows = _power_rows(start, matrix_power(A, stride), count)
        out.append(rows)
        prev_k, prev = int(ks[j]), rows[(count - 1) * nr:, :]
        i = j + 1
    return ca.vertcat(*out)


@dataclass
class _NoiseStats:
    """Per reading: the time-averaged noise variances, and what :func:`_noise_var_at` needs."""

    rms_e: ca.MX
    rms_tau: ca.MX
    rms_rate: ca.MX
    stat_e: ca.MX  # (hold,) stationary variance of e at each offset within a hold
    S: ca.MX  # state covariance at the hold boundaries
    Phi: ca.MX  # A^hold
    V: ca.MX  # (hold, n): c_e A^i
    extra: dict  # name -> rms of an extra output row (controller states) under the noise


def _noise(loop: _Loop, reading: str, sigma2: float, grid: LoopGrid, doublings: int,
           extra_rows: dict | None = None) -> _NoiseStats:
    M, n = grid.hold, loop.n
    A, b = loop.A, loop.b_noise[reading]
    d_e, d_tau, d_rate = loop.d_noise[reading]
    Phi, Gam = _lifted(A, b, M)
    S = dlyap(Phi, sigma2 * ca.mtimes(Gam, Gam.T), doublings)
    # time average over the offsets i of a hold: sum_i [c A^i S A'^i c' + sigma2 (c Gamma_i + d)^2]
    Z = _power_sum(A, S, M)
    At = ca.vertcat(ca.horzcat(A, b), ca.horzcat(ca.DM.zeros(1, n), ca.DM.ones(1, 1)))
    e_last = ca.DM.zeros(n + 1, 1)
    e_last[n] = 1.0
    Zt = _power_sum(At, ca.mtimes(e_last, e_last.T), M)  # sum_i [Gamma_i; 1][Gamma_i; 1]'

    # the window's whole holds j0 <= j < j1, from rest: the state covariance at hold j is
    # S - Phi^j S Phi'^j; summed over the window's holds and their offsets, the part lost to the
    # start from rest is sum_i A^i W A'^i with W = Phi^j0 (sum_{m < L} Phi^m S Phi'^m) Phi'^j0
    j0 = -(-grid.start // M)
    j1 = max(j0 + 1, (grid.end + 1) // M)
    P0 = matrix_power(Phi, j0)
    W = ca.mtimes([P0, _power_sum(Phi, S, j1 - j0), P0.T])
    Zlost = _power_sum(A, W, M) / (j1 - j0)

    def mean_var(c, d):
        """Mean over the window's samples of the variance of c x + d nu (a run from rest)."""
        cd = ca.horzcat(c, ca.MX(d) if not isinstance(d, ca.MX) else d)
        return (ca.mtimes([c, Z - Zlost, c.T]) + sigma2 * ca.mtimes([cd, Zt, cd.T])) / M

    # every offset i of a hold: c_e A^i S A'^i c_e' + sigma2 (c_e Gamma_i + d_e)^2
    V = _power_rows(loop.c_e, A, M)
    g = ca.cumsum(ca.vertcat(ca.DM.zeros(1, 1), ca.mtimes(V[:-1, :], b))) + d_e
    stat = ca.sum2(ca.mtimes(V, S) * V) + sigma2 * g**2
    extra = {}
    for name, row in (extra_rows or {}).items():
        c = ca.horzcat(ca.DM.zeros(1, n - int(row.shape[1])), row)  # the controller's states are last
        extra[name] = ca.sqrt(mean_var(c, 0.0))
    return _NoiseStats(ca.sqrt(mean_var(loop.c_e, d_e)), ca.sqrt(mean_var(loop.c_tau, d_tau)),
                       ca.sqrt(mean_var(loop.c_rate, d_rate)), stat, S, Phi, V, extra)


#: Offsets within a hold at which the start-from-rest part of the noise variance is computed
#: exactly; between them it is taken from the offset below (it decays with the loop, so it is a
#: small, smooth correction; at the defaults it is below 1e-3 of the variance after 2 s for
#: loops whose slowest noise-carrying mode decays faster than 1/s).
TRANSIENT_OFFSET_STEP = 20


def _noise_var_at(ns: _NoiseStats, grid: LoopGrid, ks: np.ndarray) -> ca.MX:
    """Variance of e at the samples ``ks`` of a run from rest: the stationary variance at each
    offset minus ``c_e A^i Phi^j S Phi'^j A'^i c_e'`` for sample ``k = j hold + i`` (the state
    covariance at block j from rest is S - Phi^j S Phi'^j)."""
    M = grid.hold
    q = math.gcd(TRANSIENT_OFFSET_STEP, M)
    offs, blocks = ks % M, ks // M
    base = (offs // q) * q
    bases = np.unique(base)
    Vb = ns.V[bases.tolist(), :]
    jset = np.unique(blocks)
    U = _rows_at(Vb, ns.Phi, jset)  # row (position of j) * n_bases + (position of base)
    lost = ca.sum2(ca.mtimes(U, ns.S) * U)
    pos_b = np.searchsorted(bases, base)
    pos_j = np.searchsorted(jset, blocks)
    return ns.stat_e[offs.tolist()] - lost[(pos_j * bases.size + pos_b).tolist()]


def _folded_mean(m, s2):
    """E|X| for X ~ N(m, s2), elementwise (s2 > 0)."""
    s = ca.sqrt(s2)
    return s * math.sqrt(2.0 / math.pi) * ca.exp(-m**2 / (2.0 * s2)) + m * ca.erf(m / (s * math.sqrt(2.0)))


def _sine_mean(loop: _Loop, fc: Forcing, ks: np.ndarray, h: float):
    """Deterministic e at the samples ``ks`` for the sine from rest: the periodic steady state
    minus the homogeneous response ``c_e A^k xi_ss(0)`` that starts it from xi = 0."""
    n = loop.n
    A = loop.A
    eye = ca.DM.eye(n)
    t = ks * h
    coef, basis = [], []
    xi0 = ca.DM.zeros(n, 1)
    for m in range(REFERENCE_HARMONICS + 1):
        br = loop.b_ref * fc.ref[m].real + loop.b_refdot * fc.ref_rate[m].real \
            + loop.b_torque * fc.torque[m].real + ca.mtimes(loop.b_plant, ca.DM(fc.plant[m].real))
        bi = loop.b_ref * fc.ref[m].imag + loop.b_refdot * fc.ref_rate[m].imag \
            + loop.b_torque * fc.torque[m].imag + ca.mtimes(loop.b_plant, ca.DM(fc.plant[m].imag))
        c, s = math.cos(m * h), math.sin(m * h)
        big = ca.vertcat(ca.horzcat(c * eye - A, -s * eye), ca.horzcat(s * eye, c * eye - A))
        X = ca.solve(big, ca.vertcat(br, bi))
        Xr, Xi = X[:n], X[n:]
        w = 1.0 if m == 0 else 2.0
        coef += [ca.mtimes(loop.c_e, Xr) + fc.ref[m].real, ca.mtimes(loop.c_e, Xi) + fc.ref[m].imag]
        basis += [w * np.cos(m * t), -w * np.sin(m * t)]
        xi0 = xi0 + w * Xr
    for lam, g in zip(fc.poles.tolist(), fc.residues.tolist(), strict=True):
        # the feedforward filter's start from rest, g lam^k: forced response X lam^k (real in sum)
        Xr, cf, bs = _geometric_torque(loop, lam, g, ks)
        coef += cf
        basis += bs
        xi0 = xi0 + Xr
    m_ss = ca.mtimes(ca.DM(np.stack(basis, axis=1)), ca.vertcat(*coef))
    return m_ss - ca.mtimes(_rows_at(loop.c_e, A, ks), xi0)


def _geometric_torque(loop: _Loop, lam: complex, g: complex, ks: np.ndarray):
    """The forced response to the held torque ``g lam^k`` (real part in a conjugate sum):
    (Re X, the output coefficients [c_e Re X, c_e Im X], their basis [Re lam^k, -Im lam^k] at
    ``ks``), ``X = (lam I - A)^-1 b g``."""
    n = loop.n
    eye = ca.DM.eye(n)
    c, s = lam.real, lam.imag
    big = ca.vertcat(ca.horzcat(c * eye - loop.A, -s * eye), ca.horzcat(s * eye, c * eye - loop.A))
    X = ca.solve(big, ca.vertcat(loop.b_torque * g.real, loop.b_torque * g.imag))
    Xr, Xi = X[:n], X[n:]
    lk = np.power(complex(lam), np.asarray(ks).astype(float))
    return Xr, [ca.mtimes(loop.c_e, Xr), ca.mtimes(loop.c_e, Xi)], [lk.real, -lk.imag]


def _start_response(loop: _Loop, si: StartInputs, ks: np.ndarray):
    """c_e xi_k at the samples ``ks`` (all >= K) of the loop driven from rest by the start-up's
    inputs ``si``: ``xi_K = sum_k A^(K-1-k) B u_k`` in blocks of L samples, ``W = [B, A B, ...,
    A^(L-1) B] U`` (one product for every block), then ``xi <- A^L xi + W_j`` over the blocks;
    from K on the filter's ringing ``g lam^j`` adds the forced ``X lam^j``, ``X = (lam - A)^-1 b g``,
    and ``xi_(K+j) = A^j (xi_K - sum X) + sum X lam^j``."""
    A = loop.A
    L = START_BLOCK
    K = int(si.u.shape[1])
    if np.any(ks < K):
        raise ValueError(f"the metric's samples must follow the start-up's {K} samples")
    q = -(-K // L)
    u = np.zeros((q * L, 3))
    u[q * L - K:] = np.asarray(si.u, float).T  # zeros in front: no input before the run
    B = ca.horzcat(loop.b_ref, loop.b_refdot, loop.b_torque)
    pw = [B]
    for _ in range(L - 1):
        pw.append(ca.mtimes(A, pw[-1]))
    U = u.reshape(q, L, 3)[:, ::-1, :].reshape(q, 3 * L).T  # block j: u of its samples, last first
    W = ca.mtimes(ca.horzcat(*pw), ca.DM(U))
    AL = matrix_power(A, L)
    xi = W[:, 0]
    for j in range(1, q):
        xi = ca.mtimes(AL, xi) + W[:, j]
    lags = ks - K
    coef, basis = [], []
    for lam, g in zip(si.poles.tolist(), si.amplitudes.tolist(), strict=True):
        Xr, cf, bs = _geometric_torque(loop, lam, g, lags)
        coef += cf
        basis += bs
        xi = xi - Xr
    out = ca.mtimes(_rows_at(loop.c_e, A, lags), xi)
    if coef:
        out = out + ca.mtimes(ca.DM(np.stack(basis, axis=1)), ca.vertcat(*coef))
    if si.tail.shape[1]:
        out = out + _tail_response(loop, si.tail, K, ks)
    return out


def _tail_response(loop: _Loop, tail: np.ndarray, K: int, ks: np.ndarray):
    """c_e xi_k at the samples ``ks`` (sorted, all >= K) of the loop at rest at K driven by the
    inputs ``tail[:, j]`` (reference, its rate, held torque; 0 past its end) on sample K + j: from
    one point to the next, xi <- A^g xi + [B, A B, ..., A^(g-1) B] u over the gap's g inputs, last
    first (one product per gap length), B the columns of the inputs that are ever nonzero."""
    A = loop.A
    used = [i for i in range(3) if np.any(tail[i] != 0)]
    B = ca.horzcat(*[(loop.b_ref, loop.b_refdot, loop.b_torque)[i] for i in used])
    tail = tail[used]
    powers: dict[int, tuple] = {}
    xi = ca.DM.zeros(loop.n, 1)
    out, prev, live = [], K, False
    for k in np.asarray(ks, dtype=int).tolist():
        g = k - prev
        if g > 0:
            u = np.zeros((len(used), g))
            seg = tail[:, prev - K:k - K]
            u[:, :seg.shape[1]] = seg
            if g not in powers:
                cols = [B]
                for _ in range(g - 1):
                    cols.append(ca.mtimes(A, cols[-1]))
                powers[g] = (matrix_power(A, g), ca.horzcat(*cols))
            Ag, Pg = powers[g]
            # columns of Pg: A^m B for m = 0..g-1, each of len(used) inputs; input g-1-m meets A^m
            if np.any(seg):
                xi = ca.mtimes(Ag, xi) + ca.mtimes(Pg, ca.DM(u[:, ::-1].T.reshape(-1)))
                live = True
            elif live:  # no input over the gap: the state only evolves (before any input it is 0)
                xi = ca.mtimes(Ag, xi)
            prev = k
        out.append(ca.mtimes(loop.c_e, xi))
    return ca.vertcat(*out)


def _step_parts(loop: _Loop, b, C, lags: np.ndarray):
    """C x_r for the response to a unit step of input column b from rest, at the lags r:
    ``x_r = x_inf - A^r x_inf`` with ``x_inf = (I - A)^-1 b`` (the loop is Schur-stable)."""
    x_inf = ca.solve(ca.DM.eye(loop.n) - loop.A, b)
    y_inf = ca.mtimes(C, x_inf)
    return ca.repmat(y_inf, lags.size, 1) - ca.mtimes(_rows_at(C, loop.A, lags), x_inf)


def square_edges(fs: float, n_end: int) -> tuple[np.ndarray, np.ndarray]:
    """(samples where the square pulse jumps, the jump) on samples 0..n_end; sample 0 counts as
    a jump from 0 (the run starts at rest)."""
    from design.simulate import reference

    r = np.asarray(reference("square", np.arange(n_end + 1) / fs).r)
    d = np.diff(np.concatenate([[0.0], r]))
    k = np.flatnonzero(d != 0)
    return k, d[k]


def _square_mean(loop: _Loop, ks: np.ndarray, fs: float, offset: float, edges, jumps):
    """Deterministic e at the samples ``ks`` for the square pulse from rest: theta_d plus the
    loop's step responses to each jump of theta_d and to the constant torque ``offset`` =
    tau_ff(0, 0) + d(0) it leaves on the plant (0 when the feedforward cancels d(0))."""
    from design.simulate import reference

    r = np.asarray(reference("square", ks / fs).r)
    e = ca.DM(r)
    for k_e, dj in zip(edges.tolist(), jumps.tolist(), strict=True):
        sel = np.flatnonzero(ks >= k_e)
        if sel.size == 0:
            continue
        part = _step_parts(loop, loop.b_ref, loop.c_e, ks[sel] - k_e) * dj
        e = e + ca.vertcat(ca.DM.zeros(int(sel[0]), 1), part)
    if offset != 0.0:
        e = e + _step_parts(loop, loop.b_torque, loop.c_e, ks) * float(offset)
    return e


#: The unit step's response is checked at every sample for the first PEAK_FINE samples, then at
#: every PEAK_STEP-th sample until PEAK_END [s].
PEAK_FINE, PEAK_STEP, PEAK_END = 50, 10, 3.0


def _step_peaks(loop: _Loop, fs: float):
    """tau_fb and theta_dot along the unit step of theta_d from rest (the feedback torque: the
    feedforward holds d(0) only), at every sample of the first :data:`PEAK_FINE`, then every
    :data:`PEAK_STEP`-th until :data:`PEAK_END`."""
    lags = np.concatenate([np.arange(PEAK_FINE), np.arange(PEAK_FINE, int(PEAK_END * fs), PEAK_STEP)])
    tau = _step_parts(loop, loop.b_ref, loop.c_tau, lags) + loop.d_tau_ref
    rate = _step_parts(loop, loop.b_ref, loop.c_rate, lags)
    return tau, rate


@dataclass
class LoopPrediction:
    """What the design model predicts for one controller at one alpha (casadi expressions).

    Attributes
    ----------
    radius : MX
        Spectral radius of the sampled closed loop.
    metric : dict
        (reference, reading) -> expected metric [rad] (:data:`METRIC`).
    noise : dict
        reading -> dict(rms_e, rms_tau, rms_rate) of the noise alone, time-averaged [rad, N m, rad/s],
        in the loop at rest (the square pulse's).
    noise_sine : dict
        The same in the loop along the sine (module docstring); empty without the sine.
    clean : dict
        reference -> mean |m_k| of the deterministic error alone over the window [rad].
    peak_tau, peak_rate : MX
        Vectors |.| to bound along the unit step [N m, rad/s].
    """

    radius: ca.MX
    metric: dict
    noise: dict
    clean: dict
    peak_tau: ca.MX
    peak_rate: ca.MX
    noise_sine: dict = field(default_factory=dict)


def loop_prediction(ps: PlantSampling, controller, grid: LoopGrid, sim: SimulationParams,
                    feedforward: str, readings: tuple[str, ...] = ("theta", "torque"),
                    references: tuple[str, ...] = ("sine", "square"), peaks: bool = True,
                    doublings: int = 16, extra_rows: dict | None = None) -> LoopPrediction:
    """The design model's predictions (module docstring) for ``controller = (Ak, Bk, Ck, Dk)``
    (casadi or numbers; discrete, on ``u = [theta_m - theta_d, theta_dot_m - theta_d']`` or on
    its first entry alone) at the plant sampling ``ps``. ``extra_rows`` (name -> row on the
    controller's states) adds the rms of those outputs under each noise reading."""
    Ak, Bk, Ck, Dk = controller
    loop = _loop(ps, Ak, Bk, Ck, Dk, float(sim.derivative_tau), grid.h)
    radius = spectral_radius(loop.A)
    fs = 1.0 / grid.h
    det = {}
    if "sine" in references:
        ks, w = grid.points()
        det["sine"] = (ks, w, _sine_mean(loop, ps.forcing[feedforward], ks, grid.h))
    if "square" in references:
        edges, jumps = square_edges(fs, grid.end)
        ks, w = grid.points(tuple(edges.tolist()))
        det["square"] = (ks, w, _square_mean(loop, ks, fs, ps.square_offset[feedforward], edges, jumps))
    for ref, (ks, w, m) in list(det.items()):
        if ps.startup:
            det[ref] = (ks, w, m + _start_response(loop, ps.startup[feedforward][ref], ks))
    loop_sine = None
    if "sine" in references and ps.Ad_sine is not None:
        loop_sine = _loop(replace(ps, Ad=ps.Ad_sine, Bd=ps.Bd_sine), Ak, Bk, Ck, Dk, float(sim.derivative_tau),
                          grid.h)
    if loop_sine is not None:
        # the decay margin holds for both linearisations (the noise covariance along the sine
        # exists only where its loop is stable)
        radius = ca.fmax(radius, spectral_radius(loop_sine.A))
    metric, noise, noise_sine = {}, {}, {}
    for reading in readings:
        s2 = sim.power_of(reading) / float(sim.noise_sample_time)
        ns = _noise(loop, reading, s2, grid, doublings, extra_rows)
        noise[reading] = {"rms_e": ns.rms_e, "rms_tau": ns.rms_tau, "rms_rate": ns.rms_rate, **ns.extra}
        by_ref = {ref: ns for ref in det}
        if loop_sine is not None:
            nss = _noise(loop_sine, reading, s2, grid, doublings, None)
            noise_sine[reading] = {"rms_e": nss.rms_e, "rms_tau": nss.rms_tau, "rms_rate": nss.rms_rate}
            by_ref["sine"] = nss
        for ref, (ks, w, m) in det.items():
            var = ca.fmax(_noise_var_at(by_ref[ref], grid, ks), 1e-30)
            metric[(ref, reading)] = ca.dot(ca.DM(w), _folded_mean(m, var))
    clean = {ref: ca.dot(ca.DM(w), ca.fabs(m)) for ref, (ks, w, m) in det.items()}
    if peaks:
        pt, pr = _step_peaks(loop, fs)
    else:
        pt = pr = ca.MX.zeros(0, 1)
    return LoopPrediction(radius, metric, noise, clean, pt, pr, noise_sine)
