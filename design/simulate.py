"""Batched closed-loop simulation of the flexible link under a sampled controller (issue 4).

One call simulates a batch of ``nb`` runs (different alpha, controller
parameters inside the policy, noise seeds) of

    x_dot = F x + G (tau_k + d(theta_dot; alpha)),   t in [t_k, t_k+1),

the model of :mod:`design.plant` with the controller's torque ``tau_k`` held
(zero-order hold) between the samples ``t_k = k / f_s``, ``k = 0..K``,
``K = horizon f_s``. The paper states no solver, rate, noise model,
differentiator or initial state; our choices, each a parameter of
:class:`~design.params.SimulationParams`:

Sensor
    ``theta_m = theta + n_k`` with band-limited white noise ``n`` (held over
    ``noise_sample_time``, variance ``noise_power / noise_sample_time``) when
    ``noise=True`` and ``noise_on == "theta"``; with ``noise_on == "torque"`` the
    noise is added to the held torque instead. ``theta_dot_m`` is the filtered
    derivative ``s / (tau_f s + 1)`` of ``theta_m`` (:mod:`design.sensor`), the
    same sensor with and without noise, so switching the noise on changes
    nothing else; ``derivative_tau = 0`` measures the true theta_dot. The
    filter starts at the true initial theta_dot (as if it had been running).
Integrator
    ETDRK4 (:mod:`design.expint`) on ``L = F + c G e_td^T``, the part of the
    dynamics that is linear and the same for every alpha, with the scalar
    forcing ``tau_k + a + b exp(-alpha theta_dot)``; one step per sample
    period (sub-steps if the period exceeds ``max_step_s``). It agrees with
    DOP853 at rtol = atol = 1e-12 to ~1e-11 in the 20 s final state, N = 4,
    alpha in {-1, 0.1, 1} (tests/unit/test_simulate.py, with a PD law; measured
    1e-12 to 2e-11 with the paper's hybrid and sliding-mode controllers too).
Divergence
    ``d`` can make theta_dot escape in finite time for alpha < 0. A run is
    *diverged* at the first sample where a state is not finite (or the
    states sum beyond 1e100), ``|theta| > theta_max`` or ``|theta_dot| > theta_dot_max``, or at which the
    policy returns a non-finite torque for it. From then on the run is parked
    at the zero state with zero torque (so it can neither overflow nor warn),
    its recorded samples are NaN, ``t_diverged`` holds the sample time and
    ``x_final`` its last state that passed the check. For a finite-time
    escape ``t_diverged`` is up to two samples after the true escape time: the
    step that contains the blow-up can still return a finite (meaningless)
    state. Runs are columns of one matrix product, so a diverged run cannot
    change the others.
Several policies
    :func:`simulate_blocks` runs batches with different policies side by side
    in one loop (each block bit for bit its own :func:`simulate` call); for
    small batches most of a step's cost is per-call overhead, paid once then.
Several plants
    :func:`simulate_plants` gives every run its own plant (a Monte Carlo over
    EI, rho, tip mass, ...): the same loop, with the step's matrix products
    replaced by stacked per-plant products (:class:`design.expint.Etdrk4Stack`);
    a run agrees with :func:`simulate` on its own plant to rounding.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from design.expint import Etdrk4, Etdrk4Stack
from design.params import MAX_STEPS, DisturbanceParams, SimulationParams
from design.plant import FlexibleLink
from design.sensor import band_limited_white_noise, derivative_filter_coefficients, noise_index

__all__ = [
    "Policy",
    "RefSample",
    "SimResult",
    "REFERENCES",
    "SQUARE_FREQUENCY_HZ",
    "reference",
    "custom_reference",
    "simulate",
    "simulate_blocks",
    "simulate_plants",
    "closed_loop_integrator",
    "check_policy_timing",
]

#: Names accepted by :func:`reference`.
REFERENCES = ("sine", "square", "square_wave", "step", "zero")
#: Frequency of the square references [Hz] (paper Section V: 0.05 1/s).
SQUARE_FREQUENCY_HZ = 0.05


@runtime_checkable
class Policy(Protocol):
    """Batched discrete-time controller, called once per sample (ZOH between samples).

    Attributes
    ----------
    n_states : int
        Internal controller states per run (may be 0).
    """

    n_states: int

    def initial_state(self, nb: int) -> np.ndarray:
        """Controller states at t = 0, shape (nb, n_states)."""
        ...

    def __call__(
        self, t: float, theta_m: np.ndarray, theta_dot_m: np.ndarray, ref: RefSample,
        z: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Torque (nb,) [N m] to hold until the next sample, and the next state (nb, n_states).

        ``theta_m`` [rad] and ``theta_dot_m`` [rad/s] (nb,) are read-only.
        """
        ...


@dataclass(frozen=True, slots=True)
class RefSample:
    """Reference theta_d and its derivatives at one time (floats) or many (arrays).

    Attributes
    ----------
    r : float or ndarray
        theta_d [rad].
    r_dot : float or ndarray
        d theta_d / dt [rad/s].
    r_ddot : float or ndarray
        d^2 theta_d / dt^2 [rad/s^2].
    """

    r: float
    r_dot: float
    r_ddot: float


def reference(name: str, t: ArrayLike) -> RefSample:
    """Reference trajectory of Section V at time(s) ``t`` [s].

    Parameters
    ----------
    name : str
        ``"sine"``: ``sin t`` (amplitude 1 rad, 1 rad/s; Fig. 6b-d, 7).
        ``"square"``: square pulse of amplitude 1 rad at 0.05 Hz, read as
        Simulink's Pulse Generator (the block a "square pulse" names): 1 on
        ``[0, 10) s`` and 0 on ``[10, 20) s`` of each 20 s period. It starts
        high because the block's phase delay defaults to 0 and a pulse that
        started low would leave the first half-period with nothing to track.
        ``"square_wave"``: the symmetric alternative, +1 then -1 rad.
        ``"step"``: 1 rad for t >= 0. ``"zero"``: 0.
        Square and step references have ``r_dot = r_ddot = 0`` (their jumps are
        not differentiated).
    t : float or array_like
        Time(s) [s], finite.

    Returns
    -------
    RefSample
        Floats for scalar ``t``, arrays of ``t``'s shape otherwise.

    Raises
    ------
    ValueError
        For an unknown name or a non-finite time.
    """
    if not isinstance(name, str) or name not in REFERENCES:
        raise ValueError(f"reference must be one of {', '.join(map(repr, REFERENCES))}, got {name!r}")
    tt = np.asarray(t, dtype=float)
    if not np.all(np.isfinite(tt)):
        raise ValueError(f"reference time t must be finite, got {t!r}")
    if name == "sine":
        r, rd, rdd = np.sin(tt), np.cos(tt), -np.sin(tt)
    else:
        zero = np.zeros_like(tt)
        if name in ("square", "square_wave"):
            high = np.mod(tt * SQUARE_FREQUENCY_HZ, 1.0) < 0.5
            r = np.where(high, 1.0, 0.0 if name == "square" else -1.0)
        elif name == "step":
            r = np.where(tt >= 0.0, 1.0, 0.0)
        else:
            r = zero
        rd, rdd = zero, zero
    if tt.ndim == 0:
        return RefSample(float(r), float(rd), float(rdd))
    return RefSample(r, rd, rdd)


_reference = reference  # simulate() has a parameter of the same name


def _reference_samples(name: str | Callable | ArrayLike, n_steps: int, fs: float
                       ) -> tuple[RefSample, tuple[RefSample, ...]]:
    """The reference on the sample grid ``k / fs``, ``k = 0..n_steps``: arrays, and one
    :class:`RefSample` per sample (what the policy is given). A named one is cached: a study
    simulates the same few references on the same grid many times. A callable or an array is
    a custom reference (:func:`custom_reference`)."""
    if not isinstance(name, str):
        ref = custom_reference(name, n_steps, fs)
        return ref, tuple(map(RefSample, ref.r.tolist(), ref.r_dot.tolist(), ref.r_ddot.tolist()))
    if name not in REFERENCES:
        reference(name, 0.0)  # raises the documented ValueError
    return _reference_samples_cached(name, int(n_steps), float(fs))


def custom_reference(ref: Callable | ArrayLike | RefSample, n_steps: int, fs: float) -> RefSample:
    """A reference of the user's on the sample grid ``t_k = k / fs``, ``k = 0..n_steps``.

    Parameters
    ----------
    ref : callable, array_like or RefSample
        ``ref(t)`` of the grid (an array [s]) returning theta_d [rad] or a
        :class:`RefSample`; a non-vectorised function of one time is called per sample.
        Or theta_d sampled on the grid (``n_steps + 1`` values), or a :class:`RefSample`
        of such arrays. Without derivatives given, r_dot and r_ddot are central
        differences of theta_d (one-sided at the ends; ``numpy.gradient``).

    Raises
    ------
    ValueError
        For a reference of the wrong length or a non-finite value.

    Examples
    --------
    >>> r = custom_reference(lambda t: t**2, 4, 10.0)
    >>> r.r.round(12).tolist(), r.r_dot[1:-1].round(12).tolist()
    ([0.0, 0.01, 0.04, 0.09, 0.16], [0.2, 0.4, 0.6])
    """
    t = np.arange(int(n_steps) + 1) / float(fs)
    val = ref
    if callable(ref):
        try:
            val = ref(t)
        except (TypeError, ValueError):
            val = None
        if not isinstance(val, RefSample) and np.shape(val) != t.shape:
            val = np.array([float(ref(float(tk))) for tk in t])
    if isinstance(val, RefSample):
        parts = [np.broadcast_to(np.asarray(v, dtype=float), t.shape).copy() for v in (val.r, val.r_dot, val.r_ddot)]
    else:
        r = np.asarray(val, dtype=float)
        if r.shape != t.shape:
            raise ValueError(f"a sampled reference needs {t.size} values (t = k / f_s, k = 0..{n_steps}), "
                             f"got shape {r.shape}")
        h = 1.0 / float(fs)
        rd = np.gradient(r, h) if r.size > 1 else np.zeros_like(r)
        rdd = np.gradient(rd, h) if r.size > 1 else np.zeros_like(r)
        parts = [r.copy(), rd, rdd]
    for nm, v in zip(("theta_d", "its rate", "its acceleration"), parts, strict=True):
        if not np.all(np.isfinite(v)):
            raise ValueError(f"the reference's {nm} must be finite; it is not at t = {t[~np.isfinite(v)][0]:g} s")
    return RefSample(*parts)


@functools.lru_cache(maxsize=4)
def _reference_samples_cached(name: str, n_steps: int, fs: float
                              ) -> tuple[RefSample, tuple[RefSample, ...]]:
    ref = reference(name, np.arange(n_steps + 1) / fs)
    for a in (ref.r, ref.r_dot, ref.r_ddot):
        a.flags.writeable = False
    samples = tuple(map(RefSample, ref.r.tolist(), ref.r_dot.tolist(), ref.r_ddot.tolist()))
    return ref, samples


@dataclass(frozen=True)
class SimResult:
    """Recorded closed-loop runs; row ``i`` of every (nb, nt) array is run ``i``.

    Samples at and after a run's divergence are NaN in every recorded array.

    The names of python-control's ``TimeResponseData`` work too: :attr:`time`,
    :attr:`outputs` (``(n_outputs, n_runs, n_times)``, the runs as its traces, named by
    :attr:`output_labels` like the outputs of the linearised closed loop,
    :func:`design.controllers.closed_loop_linear`), :attr:`inputs` and :attr:`states`;
    :meth:`to_timeresponse` gives the ``TimeResponseData`` itself.

    Error convention: :attr:`error` (the ``error`` column, the output ``e``) is the
    tracking error ``theta_d - theta`` [rad], python-control's ``r - y`` and the output the
    bounded-real certificate bounds. The controller acts on the opposite sign,
    :attr:`controller_input` = ``theta_m - theta_d`` (measurement minus reference, with the
    noise): ``tau = K [theta_m - theta_d, theta_dot_m - theta_d_dot]``.

    Attributes
    ----------
    t : ndarray, (nt,)
        Sample times [s]: ``k / f_s`` for ``k = 0, m, 2m, ...`` (``m = record_every``);
        also :attr:`time`.
    theta : ndarray, (nb, nt)
        True hub angle [rad].
    theta_ref : ndarray, (nt,)
        Reference theta_d [rad].
    theta_m : ndarray, (nb, nt)
        Measured (noisy) hub angle given to the policy [rad]; without angle
        noise this is the very array ``theta``.
    tau : ndarray, (nb, nt)
        Applied torque held from this sample to the next [N m] (with torque
        noise when ``noise_on == "torque"``).
    tip : ndarray, (nb, nt)
        Tip deflection w(L, t) [m].
    diverged : ndarray, (nb,) of bool
    t_diverged : ndarray, (nb,)
        First sample time at which the run failed the divergence check [s];
        NaN if it never did.
    x_final : ndarray, (nb, n_states)
        Plant state at the end; for a diverged run its last state that passed
        the check.
    theta_dot : ndarray, (nb, nt)
        True hub rate [rad/s].
    theta_dot_m : ndarray, (nb, nt)
        Measured hub rate given to the policy [rad/s].
    noise : ndarray, (nb, nt)
        Injected noise sample [rad or N m]; zero without noise.
    alpha : ndarray, (nb,)
        Disturbance parameter of each run [s/rad].
    notes : tuple of str
        What the caller found about the runs (e.g. :func:`verify.api.simulate`'s sign check).
    """

    t: np.ndarray
    theta: np.ndarray
    theta_ref: np.ndarray
    theta_m: np.ndarray
    tau: np.ndarray
    tip: np.ndarray
    diverged: np.ndarray
    t_diverged: np.ndarray
    x_final: np.ndarray
    theta_dot: np.ndarray | None = None
    theta_dot_m: np.ndarray | None = None
    noise: np.ndarray | None = None
    alpha: np.ndarray | None = None
    notes: tuple[str, ...] = ()

    #: Recorded signals of :meth:`to_pandas`, in order (those of shape (nb, nt)).
    SIGNALS = ("theta", "theta_m", "theta_dot", "theta_dot_m", "tau", "tip", "noise")
    #: Names of :attr:`outputs` (those of the linearised closed loop, design.controllers.CL_OUTPUTS).
    OUTPUT_LABELS = ("e", "tau", "theta", "theta_dot", "tip_deflection")
    #: Names of :attr:`inputs`: the reference and the injected noise.
    INPUT_LABELS = ("theta_d", "noise")
    #: What :meth:`plot` can draw: signal -> (axis label, unit).
    PLOTTABLE = {"theta": "hub angle theta [rad]", "error": "error theta_d - theta [rad]",
                 "tau": "torque [N m]", "theta_dot": "hub rate theta_dot [rad/s]",
                 "tip": "tip deflection [m]", "theta_m": "measured angle theta_m [rad]",
                 "theta_dot_m": "measured rate theta_dot_m [rad/s]",
                 "controller_input": "controller input theta_m - theta_d [rad]", "noise": "noise"}

    # ------------------------------------------------------------------ python-control's names
    @property
    def time(self) -> np.ndarray:
        """Sample times [s] (``t``), as ``TimeResponseData.time``."""
        return self.t

    @property
    def error(self) -> np.ndarray:
        """Tracking error ``theta_d - theta`` [rad], (nb, nt) (class docstring)."""
        return self.theta_ref[None, :] - self.theta

    @property
    def controller_input(self) -> np.ndarray:
        """What the controller's angle input saw, ``theta_m - theta_d`` [rad], (nb, nt)."""
        return self.theta_m - self.theta_ref[None, :]

    @property
    def ntraces(self) -> int:
        """Number of runs."""
        return int(self.theta.shape[0])

    @property
    def trace_labels(self) -> list[str]:
        """``"alpha = 0.5"`` per run (``"run i"`` without alphas)."""
        if self.alpha is None:
            return [f"run {i}" for i in range(self.ntraces)]
        return [f"alpha = {a:g}" for a in self.alpha]

    @property
    def output_labels(self) -> tuple[str, ...]:
        """Names of :attr:`outputs`."""
        return self.OUTPUT_LABELS

    @property
    def outputs(self) -> np.ndarray:
        """``(5, n_runs, n_times)``: e = theta_d - theta [rad], tau [N m], theta [rad],
        theta_dot [rad/s], tip deflection [m] (:attr:`output_labels`; NaN where not recorded)."""
        nan = np.full_like(self.theta, np.nan)
        td = self.theta_dot if self.theta_dot is not None else nan
        return np.stack([self.error, self.tau, self.theta, td, self.tip])

    @property
    def input_labels(self) -> tuple[str, ...]:
        """Names of :attr:`inputs`."""
        return self.INPUT_LABELS

    @property
    def inputs(self) -> np.ndarray:
        """``(2, n_runs, n_times)``: the reference theta_d [rad] and the injected noise [rad or N m]."""
        ref = np.broadcast_to(self.theta_ref, self.theta.shape)
        noise = self.noise if self.noise is not None else np.zeros_like(self.theta)
        return np.stack([ref, noise])

    @property
    def states(self) -> None:
        """None: the plant's states are not recorded along the run (``x_final`` is its last
        state), as ``TimeResponseData.states`` without ``return_x``."""
        return None

    def to_timeresponse(self):
        """The runs as a python-control ``TimeResponseData`` (multi-trace, one trace per run),
        for ``control.time_response_plot`` and the rest of python-control."""
        import control

        return control.TimeResponseData(self.t, self.outputs, inputs=self.inputs,
                                        output_labels=list(self.OUTPUT_LABELS),
                                        input_labels=list(self.INPUT_LABELS), multi_trace=True,
                                        trace_labels=self.trace_labels, title="flexible link, closed loop",
                                        sysname="closed loop")

    # ------------------------------------------------------------------ metrics
    def step_info(self, *, settling_threshold: float = 0.02, rise_limits: tuple[float, float] = (0.1, 0.9)):
        """python-control's ``step_info`` of theta for every run (one row per run).

        The window is from t = 0 to the reference's first change (the first half-period of a
        square reference, the whole run for a step); the reference must be constant and
        nonzero there, and theta is taken relative to its value at t = 0.

        Returns
        -------
        pandas.DataFrame
            ``run, alpha``, then ``RiseTime, SettlingTime, SettlingMin, SettlingMax, Overshoot,
            Undershoot, Peak, PeakTime, SteadyStateValue`` ([s], [rad], [%]); NaN for a run
            that diverged inside the window.

        Raises
        ------
        ValueError
            If the reference is not a step from t = 0 (e.g. the sine).
        """
        import control
        import pandas as pd

        r = np.asarray(self.theta_ref, dtype=float)
        change = np.flatnonzero(r != r[0])
        end = int(change[0]) if change.size else r.size
        if end < 3 or r[0] == 0.0:
            raise ValueError("step_info needs a reference that is a nonzero constant from t = 0 for at least "
                             f"3 samples (a step or square reference); this one is {r[0]:g} rad and changes "
                             f"after {end} sample(s)")
        keys = ("RiseTime", "SettlingTime", "SettlingMin", "SettlingMax", "Overshoot", "Undershoot",
                "Peak", "PeakTime", "SteadyStateValue")
        rows = []
        for i in range(self.ntraces):
            y = self.theta[i, :end] - self.theta[i, 0]
            row = {"run": i, "alpha": np.nan if self.alpha is None else float(self.alpha[i])}
            if np.all(np.isfinite(y)):
                info = control.step_info(y, timepts=self.t[:end] - self.t[0], final_output=r[0] - self.theta[i, 0],
                                         SettlingTimeThreshold=settling_threshold, RiseTimeLimits=rise_limits)
                row.update({k: float(info[k]) for k in keys})
            else:
                row.update(dict.fromkeys(keys, np.nan))
            rows.append(row)
        return pd.DataFrame(rows, columns=["run", "alpha", *keys])

    def tracking_info(self):
        """Per run: rms and largest |theta_d - theta| [rad], rms and peak |tau| [N m], and when
        it diverged [s] (NaN: it did not); the errors over the recorded samples before any
        divergence."""
        import pandas as pd

        e, tau = self.error, self.tau
        rows = []
        for i in range(self.ntraces):
            ok = np.isfinite(e[i]) & np.isfinite(tau[i])
            row = {"run": i, "alpha": np.nan if self.alpha is None else float(self.alpha[i])}
            if ok.any():
                ei, ti = e[i][ok], tau[i][ok]
                row.update(rms_error=float(np.sqrt(np.mean(ei**2))), max_abs_error=float(np.max(np.abs(ei))),
                           rms_torque=float(np.sqrt(np.mean(ti**2))), peak_torque=float(np.max(np.abs(ti))))
            else:
                row.update(dict.fromkeys(("rms_error", "max_abs_error", "rms_torque", "peak_torque"), np.nan))
            rows.append({**row, "t_diverged": float(self.t_diverged[i])})
        return pd.DataFrame(rows)

    # ------------------------------------------------------------------ display
    def _summary(self) -> list[str]:
        nb, nt = self.theta.shape
        dt = float(self.t[1] - self.t[0]) if nt > 1 else math.nan
        head = (f"SimResult: {nb} run(s) of {float(self.t[-1]):g} s, {nt} samples each"
                + (f" every {dt:g} s" if math.isfinite(dt) else ""))
        if self.alpha is not None:
            shown = ", ".join(f"{a:g}" for a in self.alpha[:8]) + (", ..." if nb > 8 else "")
            head += f", alpha = {shown}"
        lines = [head]
        n_div = int(np.count_nonzero(self.diverged))
        if n_div:
            which = [f"{lab} at {self.t_diverged[i]:g} s" for i, lab in enumerate(self.trace_labels)
                     if self.diverged[i]][:4]
            lines.append(f"  {n_div} diverged: {'; '.join(which)}{' ...' if n_div > 4 else ''}")
        ok = ~self.diverged
        if ok.any():
            e = self.error[ok]
            lines.append(f"  tracking error theta_d - theta of the {int(ok.sum())} run(s) that did not diverge: "
                         f"rms {np.sqrt(np.nanmean(e ** 2)):.4g} rad, largest {np.nanmax(np.abs(e)):.4g} rad; "
                         f"peak torque {np.nanmax(np.abs(self.tau[ok])):.4g} N m")
        lines += [f"  note: {n}" for n in self.notes]
        return lines

    def __repr__(self) -> str:
        return "\n".join(self._summary())

    def _repr_html_(self) -> str:
        import html

        lines = self._summary()
        return ("<p>" + "<br>".join(html.escape(s) for s in lines) + "</p>"
                + self.tracking_info().to_html(index=False, float_format=lambda x: f"{x:.4g}"))

    def to_pandas(self):
        """The recorded samples as a long ``pandas.DataFrame``, one row per run and sample.

        Columns ``run, alpha, time, theta, theta_ref, error`` (theta_ref - theta, i.e.
        theta_d - theta: class docstring) and the rest of :data:`SIGNALS` that were recorded,
        like python-control's ``TimeResponseData.to_pandas`` with a ``run`` index for the
        batch; NaN after a run's divergence.
        """
        import pandas as pd

        nb, nt = self.theta.shape
        cols = {"run": np.repeat(np.arange(nb), nt),
                "alpha": np.repeat(self.alpha if self.alpha is not None else np.full(nb, np.nan), nt),
                "time": np.tile(self.t, nb), "theta": self.theta.ravel(),
                "theta_ref": np.tile(self.theta_ref, nb),
                "error": self.error.ravel()}
        for name in self.SIGNALS[1:]:
            v = getattr(self, name)
            if v is not None:
                cols[name] = v.ravel()
        return pd.DataFrame(cols)

    def plot(self, signals: Sequence[str] = ("theta", "error", "tau"), *, runs=None, fig=None):
        """The chosen signals against time, one axis each, one line per run.

        Parameters
        ----------
        signals : sequence of str
            Keys of :data:`PLOTTABLE`: ``"theta"`` (with the reference dashed), ``"error"``
            (theta_d - theta), ``"tau"``, ``"theta_dot"``, ``"tip"`` (tip deflection),
            ``"theta_m"``, ``"theta_dot_m"``, ``"controller_input"``, ``"noise"``.
        runs : sequence of int, optional
            Which runs (default all).
        fig : matplotlib.figure.Figure, optional
            Drawn into (one axis per signal is added); default a new figure.

        Returns
        -------
        matplotlib.figure.Figure

        Raises
        ------
        ValueError
            For an unknown or unrecorded signal.
        """
        import matplotlib.pyplot as plt

        signals = list(signals)
        for s in signals:
            if s not in self.PLOTTABLE:
                raise ValueError(f"signal {s!r} cannot be plotted; choose from {', '.join(self.PLOTTABLE)}")
            if getattr(self, s) is None:
                raise ValueError(f"signal {s!r} was not recorded in this result")
        if not signals:
            raise ValueError("signals must name at least one signal")
        fig = fig or plt.figure(figsize=(7.0, 2.0 + 1.6 * len(signals)))
        axes = np.atleast_1d(fig.subplots(len(signals), 1, sharex=True))
        idx = range(self.theta.shape[0]) if runs is None else runs
        labels = self.trace_labels
        for ax, s in zip(axes, signals, strict=True):
            data = getattr(self, s)
            if s == "theta":
                ax.plot(self.t, self.theta_ref, "k--", lw=1.0, label="reference")
            for i in idx:
                lab = labels[i] + (f" (diverged at {self.t_diverged[i]:g} s)" if self.diverged[i] else "")
                ax.plot(self.t, data[i], lw=1.0, label=lab)
            ax.set_ylabel(self.PLOTTABLE[s])
            ax.grid(True, alpha=0.3)
        axes[0].legend(fontsize="small")
        axes[-1].set_xlabel("time [s]")
        return fig


# --------------------------------------------------------------------------- validation
def check_policy_timing(policy: Policy, sim: SimulationParams) -> None:
    """Refuse a policy built for another sample period or derivative filter than ``sim``'s.

    The sample period and the filter constant tau_f have one owner, the simulation section:
    a policy that was built from one (such as :class:`design.controllers.Controller`, which
    discretises its states with the period and is linearised with tau_f) declares them as
    ``sample_period`` [s] and ``derivative_tau`` [s], and the simulator and the sampled-data
    map (:func:`verify.certify.sampled.sampled_closed_loop`) check them here. A policy without these
    attributes is taken as built for ``sim``.

    Raises
    ------
    ValueError
        If a declared value differs from ``sim``'s (relative 1e-12); the message names both.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> sim = SimulationParams()  # 1 kHz, tau_f = 0.01 s
    >>> check_policy_timing(SimpleNamespace(sample_period=1e-3, derivative_tau=0.01), sim)
    >>> check_policy_timing(SimpleNamespace(sample_period=1e-2), sim)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: the policy was built for a sample period of 0.01 s, but ... gives 0.001 s: ...
    """
    h = 1.0 / float(sim.sample_rate_hz)
    for name, want, what in (("sample_period", h, f"simulation.sample_rate_hz = {sim.sample_rate_hz:g} "
                                                   f"Hz gives {h:g} s"),
                             ("derivative_tau", float(sim.derivative_tau),
                              f"simulation.derivative_tau = {sim.derivative_tau:g} s")):
        got = getattr(policy, name, None)
        if got is None:
            continue
        got = float(got)
        if not math.isclose(got, want, rel_tol=1e-12, abs_tol=1e-300):
            label = "a sample period" if name == "sample_period" else "a derivative filter tau_f"
            raise ValueError(f"the policy was built for {label} of {got:g} s, but {what}: build it "
                             "from the same simulation section")


def _alphas(alphas: ArrayLike, model: FlexibleLink) -> np.ndarray:
    try:
        a = np.asarray(alphas, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"alphas must be an array of real numbers, got {alphas!r}") from exc
    a = np.atleast_1d(a)
    if a.ndim != 1 or a.size == 0:
        raise ValueError(f"alphas must be a non-empty 1-D array, got shape {np.shape(alphas)}")
    lo, hi = model.disturbance.alpha_min, model.disturbance.alpha_max
    bad = np.nonzero(~(np.isfinite(a) & (a >= lo) & (a <= hi)))[0]
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"alphas[{i}] must be finite and in [{lo:g}, {hi:g}] s/rad "
                         f"(the model's alpha range), got {a[i]!r}")
    return a


def _seeds(seeds: ArrayLike | None, nb: int, sim: SimulationParams) -> list:
    if seeds is None:
        return list(np.random.SeedSequence(sim.seed).spawn(nb))
    s = np.asarray(seeds)
    if s.shape != (nb,):
        raise ValueError(f"seeds must have shape ({nb},), one per alpha, got {s.shape}")
    if s.dtype.kind not in "iu":
        raise ValueError(f"seeds must be integers, got dtype {s.dtype}")
    if np.any(s < 0):
        raise ValueError(f"seeds must be >= 0, got {s[s < 0][0]!r}")
    return [int(v) for v in s]


def _x0(x0: ArrayLike | None, nb: int, n: int) -> np.ndarray:
    if x0 is None:
        return np.zeros((n, nb))
    x = np.asarray(x0, dtype=float)
    if x.shape == (n,):
        x = np.broadcast_to(x, (nb, n))
    if x.shape != (nb, n):
        raise ValueError(f"x0 must have shape ({n},) or ({nb}, {n}), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("x0 must be finite")
    return np.array(x.T, dtype=float, order="C")


def _n_steps(sim: SimulationParams) -> int:
    ratio = sim.horizon_s * sim.sample_rate_hz
    k = round(ratio)
    if k < 1 or abs(ratio - k) > 1e-9 * max(ratio, 1.0):
        raise ValueError(
            f"simulation.horizon_s must be a positive whole number of sample periods: "
            f"{sim.horizon_s!r} s x {sim.sample_rate_hz!r} Hz = {ratio!r} samples"
        )
    return int(k)


def closed_loop_integrator(model: FlexibleLink, h: float, C: np.ndarray | None = None) -> Etdrk4:
    """ETDRK4 stepper of the plant over one interval with held torque.

    The linear part is ``L = F + c G e_td^T`` (the alpha-free part of d), the
    scalar forcing along ``G`` is ``tau + a + b exp(-alpha theta_dot)``.

    Parameters
    ----------
    model : FlexibleLink
    h : float
        Step [s].
    C : ndarray, (m, n_states), optional
        Output rows evaluated at the start of each step (see
        :meth:`Etdrk4.linear`).
    """
    F, G, tdi = model.F, model.G, model.theta_dot_index
    c = model.disturbance.slope_affine()[0]  # the alpha-free part of the slope c - b alpha
    L = F + c * np.outer(G, np.eye(model.n_states)[tdi])
    return Etdrk4.build(L, G, tdi, h, C=C)


def _output_rows(model: FlexibleLink, sim: SimulationParams) -> np.ndarray:
    """Rows theta, theta_dot, tip, then the divergence check rows (|row x| <= 1 when healthy).

    The last check row, ``1e-100 * sum(x)``, is non-finite exactly when a state
    is (or when the states sum beyond 1e100, far past any other bound).
    """
    n, tdi = model.n_states, model.theta_dot_index
    C = np.zeros((6, n))
    C[0, 0] = 1.0
    C[1, tdi] = 1.0
    C[2, : model.n_modes + 1] = model.tip_row
    C[3, 0] = 1.0 / sim.theta_max
    C[4, tdi] = 1.0 / sim.theta_dot_max
    C[5, :] = 1e-100
    return C


@dataclass(frozen=True, eq=False)
class _PlantStack:
    """One plant per run (for :func:`simulate_plants`): the plant list, repeated ``groups`` times
    along the batch (run ``c len(plants) + p`` has plant ``p``)."""

    plants: tuple[FlexibleLink, ...]
    groups: int = 1

    @property
    def n_states(self) -> int:
        return self.plants[0].n_states

    @property
    def theta_dot_index(self) -> int:
        return self.plants[0].theta_dot_index

    @property
    def disturbance(self):
        return self.plants[0].disturbance


#: The last few steppers built, by (plant object, step, check bounds): a study simulates the
#: same plant many times, and two matrix exponentials are ~5 ms (the entry keeps its plant
#: alive, so an id is never reused while cached).
_STEPPERS: dict[tuple, tuple[FlexibleLink, Etdrk4]] = {}


def _stepper_of(model: FlexibleLink, h: float, sim: SimulationParams) -> Etdrk4:
    key = (id(model), float(h), float(sim.theta_max), float(sim.theta_dot_max))
    hit = _STEPPERS.get(key)
    if hit is not None and hit[0] is model:
        return hit[1]
    integ = closed_loop_integrator(model, h, _output_rows(model, sim))
    for a in (integ.P, integ.W):
        a.setflags(write=False)  # shared by later calls
    if len(_STEPPERS) >= 16:
        _STEPPERS.pop(next(iter(_STEPPERS)))
    _STEPPERS[key] = (model, integ)
    return integ


def _integrator(model: FlexibleLink | _PlantStack, h: float, sim: SimulationParams
                ) -> Etdrk4 | Etdrk4Stack:
    """The stepper of ``model`` over ``h`` with the output and check rows of ``sim``; for a
    stack, each distinct plant object's stepper is built once."""
    if isinstance(model, FlexibleLink):
        return _stepper_of(model, h, sim)
    built: dict[int, Etdrk4] = {}
    for m in model.plants:
        if id(m) not in built:
            built[id(m)] = closed_loop_integrator(m, h, _output_rows(m, sim))
    return Etdrk4Stack.of([built[id(m)] for m in model.plants], groups=model.groups)


def _linear_into(integ: Etdrk4 | Etdrk4Stack) -> Callable[[np.ndarray, np.ndarray], None]:
    """``linear(X, Y)``: writes ``P X`` (every linear product of a step) into ``Y``.

    For a stack, rows from the last per-plant row on (the check rows) are one matrix
    product for the whole batch; the rows up to it (exp(hL), the half-step row, angle,
    rate, tip) stacked per-plant products.
    """
    if not isinstance(integ, Etdrk4Stack):
        P, matmul = integ.P, np.matmul
        return lambda X, Y: matmul(P, X, out=Y)
    P, g = integ.P, integ.groups  # P: (npl, rows, n)
    differs = np.nonzero(~np.all(P == P[:1], axis=(0, 2)))[0]
    hi = int(differs[-1]) + 1 if differs.size else 0  # rows [hi, rows) are the same for every plant
    Pl = np.ascontiguousarray(P[:, :hi])
    Ps = np.ascontiguousarray(P[0, hi:])
    matmul = np.matmul

    def grouped(A: np.ndarray) -> np.ndarray:
        return A.reshape(A.shape[0], g, A.shape[1] // g).transpose(2, 0, 1)

    def linear(X: np.ndarray, Y: np.ndarray) -> None:
        if hi:
            matmul(Pl, grouped(X), out=grouped(Y[:hi]))
        if hi < Y.shape[0]:
            matmul(Ps, X, out=Y[hi:])

    return linear


# --------------------------------------------------------------------------- simulate
def simulate(
    model: FlexibleLink,
    policy: Policy,
    alphas: ArrayLike,
    reference: str,
    sim: SimulationParams,
    *,
    noise: bool = False,
    seeds: ArrayLike | None = None,
    x0: ArrayLike | None = None,
    record_every: int = 1,
    progress: bool = False,
    engine: str | None = None,
) -> SimResult:
    """Simulate a batch of closed-loop runs, one per alpha.

    Parameters
    ----------
    model : FlexibleLink
        Plant from :func:`design.plant.build_model`.
    policy : Policy
        Batched controller; it sees ``nb = len(alphas)`` runs at every call.
    alphas : array_like, (nb,)
        Disturbance parameter of each run [s/rad], inside the model's range.
    reference : str, callable or array_like
        One of :data:`REFERENCES` (see :func:`reference`), or a reference of your own: a
        function of time or theta_d sampled on the grid (:func:`custom_reference`).
    sim : SimulationParams
        Rate, horizon, noise, derivative filter, divergence bounds.
    noise : bool
        Inject the band-limited white noise of ``sim``.
    seeds : array_like of int, (nb,), optional
        Noise seed of each run (``np.random.default_rng(seeds[i])``). Default:
        ``np.random.SeedSequence(sim.seed).spawn(nb)``, so run ``i``'s noise
        depends only on ``sim.seed`` and ``i``.
    x0 : array_like, (n_states,) or (nb, n_states), optional
        Initial plant state; default zero.
    record_every : int
        Record every ``record_every``-th sample (the final state is always in
        ``x_final``).
    progress : bool
        Show a tqdm progress bar.
    engine : {"auto", "numpy", "kernel"}, optional
        ``"auto"``: the compiled loop (:mod:`design.kernels`) when the policy is
        kernel-capable (it declares ``kernel_blocks()``, as the study's controllers do)
        and a C compiler is there (else the numpy loop, with one RuntimeWarning), else the
        numpy loop; ``"numpy"``: always the numpy loop (the reference); ``"kernel"``: the
        compiled loop, or a ValueError (a policy that is not kernel-capable) or
        :class:`design.kernels.build.KernelUnavailable` (no compiler). Default: the environment
        variable ``FLEXSTUDY_ENGINE``, else ``"auto"``. Both agree to rounding
        (tests/unit/test_kernel.py); each is bitwise reproducible run to run.

    Returns
    -------
    SimResult

    Raises
    ------
    ValueError
        On an invalid argument (the message names it), or when the policy
        returns arrays of the wrong shape.
    TypeError
        If ``model``, ``sim`` or ``policy`` is not of the expected kind.
    """
    return _simulate(model, policy, alphas, reference, sim, noise=noise, seeds=seeds, x0=x0,
                     record_every=record_every, progress=progress, engine=engine)[0]


def simulate_blocks(
    model: FlexibleLink,
    policies: list[Policy],
    alphas: list[ArrayLike],
    reference: str,
    sim: SimulationParams,
    *,
    noise: bool = False,
    x0: ArrayLike | None = None,
    record_every: int = 1,
    progress: bool = False,
    engine: str | None = None,
) -> list[SimResult]:
    """Several batches, each under its own policy, simulated side by side.

    Block ``i`` (the runs ``alphas[i]`` under ``policies[i]``) is
    ``simulate(model, policies[i], alphas[i], reference, sim, noise=noise, x0=x0,
    record_every=record_every)`` with the same ``engine``, bit for bit (in the compiled
    loop always: every run is computed alone; in the numpy loop when every block has at least
    two runs: runs are columns of the same matrix products and elementwise
    operations, and BLAS computes a column of a product the same whatever the
    number of columns (>= 2; a single column takes the matrix-vector path,
    which rounds differently)), and each policy sees exactly its own block.
    The per-sample cost of the integrator, which for small batches is mostly
    fixed overhead, is then paid once for all blocks.

    Parameters
    ----------
    model, reference, sim, noise, x0, record_every, progress, engine
        As for :func:`simulate` (``x0``: None or one state for every run; the compiled
        loop only when every policy is kernel-capable). With
        noise, every block has the default seeds of its own call, so block ``i``
        draws the same noise as ``simulate(..., noise=True)`` on it alone.
    policies : list of Policy
        One per block.
    alphas : list of array_like
        The runs of each block, as for :func:`simulate`.

    Returns
    -------
    list of SimResult
        One per block, laid out in memory as :func:`simulate` would return it.
    """
    if len(policies) != len(alphas) or not policies:
        raise ValueError(f"need one alpha array per policy, got {len(policies)} policies and "
                         f"{len(alphas)} alpha arrays")
    blocks = [_alphas(a, model) for a in alphas]
    if x0 is not None and np.shape(x0) != (model.n_states,):
        raise ValueError(f"x0 must have shape ({model.n_states},) for simulate_blocks, got "
                         f"{np.shape(x0)}")
    bounds = np.cumsum([0] + [b.size for b in blocks])
    slices = [slice(int(lo), int(hi)) for lo, hi in zip(bounds[:-1], bounds[1:], strict=True)]
    return _simulate(model, _Stacked(policies, slices), np.concatenate(blocks), reference, sim,
                     noise=noise, seeds=None, x0=x0, record_every=record_every, progress=progress,
                     blocks=slices, engine=engine)


def _checked_plants(models, policies, alphas) -> list[FlexibleLink]:
    """Every run's plant in block order, after checking that the blocks match and that every plant
    has plant 0's structure and disturbance."""
    if not (len(models) == len(policies) == len(alphas)) or not policies:
        raise ValueError(f"need one plant list and one alpha array per policy, got {len(models)} plant "
                         f"lists, {len(policies)} policies and {len(alphas)} alpha arrays")
    flat: list[FlexibleLink] = []
    for i, (ms, a) in enumerate(zip(models, alphas, strict=True)):
        ms = list(ms)
        if len(ms) != np.size(a):
            raise ValueError(f"block {i}: {len(ms)} plants for {np.size(a)} alphas; need one each")
        flat += ms
    for j, m in enumerate(flat):
        if not isinstance(m, FlexibleLink):
            raise TypeError(f"models: plant {j} must be a FlexibleLink, got {type(m).__name__}")
        if m.n_modes != flat[0].n_modes or m.disturbance != flat[0].disturbance:
            raise ValueError(f"models: plant {j} has {m.n_modes} modes and {m.disturbance}; every plant "
                             f"needs those of plant 0 ({flat[0].n_modes}, {flat[0].disturbance})")
    return flat


def simulate_plants(
    models: Sequence[Sequence[FlexibleLink]],
    policies: list[Policy],
    alphas: list[ArrayLike],
    reference: str,
    sim: SimulationParams,
    *,
    noise: bool = False,
    seeds: list[ArrayLike] | None = None,
    record_every: int = 1,
    progress: bool = False,
    on_record: Callable[[int, np.ndarray, np.ndarray, np.ndarray], None] | None = None,
    engine: str | None = None,
) -> list[SimResult]:
    """Blocks of runs with one plant per run and one policy per block, in one loop.

    Parameters
    ----------
    models : list of sequences of FlexibleLink
        ``models[i][j]`` is the plant of run ``j`` of block ``i``; every plant has
        the same number of modes and the same disturbance (only alpha varies,
        per run). Passing the same object for several runs builds its stepper once;
        the same object for every run takes the one-plant path of :func:`simulate`.
    policies : list of Policy
        One per block.
    alphas : list of array_like
        The disturbance parameter of each run of each block [s/rad].
    reference, sim, noise, record_every, progress, engine
        As for :func:`simulate`.
    seeds : list of array_like of int, optional
        Noise seed of each run of each block (``np.random.default_rng(seed)``);
        default: each block's ``SeedSequence(sim.seed).spawn(nb_i)``.
    on_record : callable, optional
        ``on_record(k, outputs, theta_dot_m, tau)`` at every ``record_every``-th
        sample ``k`` instead of recording it: ``outputs`` (3, nb_total) are the
        rows theta [rad], theta_dot [rad/s], tip deflection [m]; ``theta_dot_m``
        and ``tau`` (nb_total,) what the policies saw and returned; runs in block
        order. Views into the loop's buffers: read them during the call, never
        write or keep them. A diverged run reads
        0 from its divergence on. The results then hold no samples (``t`` and
        every time series are empty): for statistics over long runs or large
        batches in constant memory.

    Returns
    -------
    list of SimResult
        One per block. Run ``j`` of block ``i`` agrees with ``simulate(models[i][j],
        policies[i], [alphas[i][j]], ...)`` to rounding (the products are stacked
        per-plant products instead of one matrix product).

    Raises
    ------
    ValueError
        On mismatched lengths, plants of different structure or disturbance, or
        any argument :func:`simulate` rejects.
    """
    flat = _checked_plants(models, policies, alphas)
    # one plant for every run (an alpha- or noise-only study): the one-plant path, one matrix product;
    # the same plant list in every block (one block per controller): its products grouped per plant
    if all(m is flat[0] for m in flat):
        stack = flat[0]
    elif all(len(ms) == len(models[0]) and all(a is b for a, b in zip(ms, models[0], strict=True))
             for ms in models):
        stack = _PlantStack(tuple(models[0]), groups=len(models))
    else:
        stack = _PlantStack(tuple(flat))
    blocks = [_alphas(a, flat[0]) for a in alphas]
    bounds = np.cumsum([0] + [b.size for b in blocks])
    slices = [slice(int(lo), int(hi)) for lo, hi in zip(bounds[:-1], bounds[1:], strict=True)]
    all_seeds = None
    if seeds is not None:
        if len(seeds) != len(blocks):
            raise ValueError(f"need one seed array per block, got {len(seeds)} for {len(blocks)} blocks")
        all_seeds = np.concatenate([np.asarray(sd).reshape(-1) for sd in seeds])
    return _simulate(stack, _Stacked(policies, slices), np.concatenate(blocks), reference, sim,
                     noise=noise, seeds=all_seeds, x0=None, record_every=record_every,
                     progress=progress, blocks=slices, on_record=on_record, engine=engine)


class _Stacked:
    """Policies side by side on consecutive column blocks (for :func:`simulate_blocks`)."""

    def __init__(self, policies: list[Policy], slices: list[slice]) -> None:
        for p in policies:
            if not callable(p) or not hasattr(p, "initial_state"):
                raise TypeError("policy must be callable and have initial_state(nb) and n_states")
        self.policies = tuple(policies)
        # (policy, columns, its state count, its expected tau and state shapes, a stateless z)
        self.parts = [(p, sl, int(p.n_states), (sl.stop - sl.start,),
                       (sl.stop - sl.start, int(p.n_states)), np.zeros((sl.stop - sl.start, 0)))
                      for p, sl in zip(policies, slices, strict=True)]
        self.n_states = max(part[2] for part in self.parts)
        self.slices = list(slices)
        self.nb = slices[-1].stop

    def parts_slices(self) -> list[tuple[Policy, slice]]:
        """(policy, its columns) of every block."""
        return list(zip(self.policies, self.slices, strict=True))

    def initial_state(self, nb: int) -> np.ndarray:
        z = np.zeros((nb, self.n_states))
        for i, (p, sl, ns, _, z_shape, _) in enumerate(self.parts):
            zi = p.initial_state(z_shape[0])
            if getattr(zi, "shape", None) != z_shape:
                raise ValueError(f"policy {i}: initial_state({z_shape[0]}) must have shape "
                                 f"{z_shape}, got {getattr(zi, 'shape', type(zi))}")
            z[sl, :ns] = zi
        return z

    def __call__(self, t: float, theta_m: np.ndarray, theta_dot_m: np.ndarray, ref: RefSample,
                 z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        tau = np.empty(self.nb)
        z_next = np.zeros_like(z) if self.n_states else z
        for i, (p, sl, ns, tau_shape, z_shape, z_empty) in enumerate(self.parts):
            tau_i, zi = p(t, theta_m[sl], theta_dot_m[sl], ref, z[sl, :ns] if ns else z_empty)
            tau_i = np.asarray(tau_i, dtype=float)
            if tau_i.shape != tau_shape or getattr(zi, "shape", None) != z_shape:
                raise ValueError(f"policy {i} returned tau of shape {tau_i.shape} and a state of "
                                 f"shape {getattr(zi, 'shape', type(zi))} at t = {t:g} s, expected "
                                 f"{tau_shape} and {z_shape}")
            tau[sl] = tau_i
            if ns:
                z_next[sl, :ns] = zi
        return tau, z_next


def _block(res: SimResult, sl: slice, theta_noise: bool) -> SimResult:
    """The runs ``sl`` of a result, in the memory layout :func:`simulate` gives them (so that
    reductions over them round as they would on a separate call's result)."""
    nt, nb = res.t.size, sl.stop - sl.start
    R_out = np.empty((nt, 3, nb))
    R_m = np.empty((nt, 2, nb))
    for dst, src in ((R_out[:, 0], res.theta), (R_out[:, 1], res.theta_dot), (R_out[:, 2], res.tip),
                     (R_m[:, 0], res.theta_dot_m), (R_m[:, 1], res.tau)):
        dst[...] = src[sl].T
    R_noise = np.ascontiguousarray(res.noise[sl].T)
    theta = R_out[:, 0]
    # as in _simulate: theta + noise (NaN where theta is), or theta itself
    theta_m = theta + R_noise if theta_noise else theta
    return SimResult(
        t=res.t.copy(), theta=theta.T, theta_ref=res.theta_ref.copy(), theta_m=theta_m.T,
        tau=R_m[:, 1].T, tip=R_out[:, 2].T, diverged=res.diverged[sl].copy(),
        t_diverged=res.t_diverged[sl].copy(), x_final=res.x_final[sl].copy(),
        theta_dot=R_out[:, 1].T, theta_dot_m=R_m[:, 0].T, noise=R_noise.T,
        alpha=res.alpha[sl].copy(),
    )


# --------------------------------------------------------------------------- the loop's parts
def _check_run(model: FlexibleLink | _PlantStack, policy: Policy, alphas: ArrayLike,
               sim: SimulationParams, x0: ArrayLike | None, record_every: int
               ) -> tuple[np.ndarray, int, int, np.ndarray]:
    """Validated (alphas, n_steps, record_every, initial state (n, nb)) of a run."""
    if not isinstance(model, (FlexibleLink, _PlantStack)):
        raise TypeError(f"model must be a FlexibleLink, got {type(model).__name__}")
    if not isinstance(sim, SimulationParams):
        raise TypeError(f"sim must be a SimulationParams, got {type(sim).__name__}")
    if not callable(policy) or not hasattr(policy, "initial_state"):
        raise TypeError("policy must be callable and have initial_state(nb) and n_states")
    for p in policy.policies if isinstance(policy, _Stacked) else (policy,):
        check_policy_timing(p, sim)
    a_run = _alphas(alphas, model)
    n_steps = _n_steps(sim)
    if isinstance(record_every, bool) or not isinstance(record_every, (int, np.integer)) \
            or record_every < 1:
        raise ValueError(f"record_every must be an integer >= 1, got {record_every!r}")
    X = _x0(x0, a_run.size, model.n_states)
    if np.any(np.abs(X[0]) > sim.theta_max) or np.any(np.abs(X[model.theta_dot_index]) > sim.theta_dot_max):
        raise ValueError("x0 must lie inside the divergence bounds |theta| <= simulation.theta_max"
                         " and |theta_dot| <= simulation.theta_dot_max")
    return a_run, n_steps, int(record_every), X


def _noise_table(sim: SimulationParams, noise: bool, seeds: ArrayLike | None, nb: int,
                 n_steps: int, blocks: list[slice] | None
                 ) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None]:
    """(angle noise, torque noise, sample -> noise row index): the band-limited white noise of
    ``sim`` (:func:`design.sensor.band_limited_white_noise`), one column per run, or Nones."""
    h = 1.0 / float(sim.sample_rate_hz)
    if not noise:
        if seeds is not None:
            _seeds(seeds, nb, sim)  # validated all the same
        return None, None, None
    if sim.noise_sample_time < h * (1.0 - 1e-9):
        raise ValueError(f"simulation.noise_sample_time ({sim.noise_sample_time!r} s) must "
                         f"not be shorter than the sample period ({h!r} s)")
    jidx = noise_index(n_steps, float(sim.sample_rate_hz), sim.noise_sample_time)
    if blocks is not None and seeds is None:
        seed_list = [q for sl in blocks for q in _seeds(None, sl.stop - sl.start, sim)]
    else:
        seed_list = _seeds(seeds, nb, sim)
    vals = band_limited_white_noise(seed_list, int(jidx[-1]) + 1, sim.power_of(sim.noise_on),
                                    sim.noise_sample_time)
    return (vals, None, jidx) if sim.noise_on == "theta" else (None, vals, jidx)


class _Sensor:
    """What the policy is given at sample k.

    ``theta_m = theta + n_k`` (angle noise, else theta itself); ``theta_dot_m`` the discrete
    filtered derivative ``y_k = a_f y_k-1 + b_f (theta_m,k - theta_m,k-1)``
    (:func:`design.sensor.derivative_filter_coefficients`), started at the true rate, or the
    true rate when ``tau_f = 0``. Both are read-only arrays, new every sample.
    """

    def __init__(self, sim: SimulationParams, X0: np.ndarray, tdi: int,
                 noise_theta: np.ndarray | None, jidx: np.ndarray | None) -> None:
        h = 1.0 / float(sim.sample_rate_hz)
        self.tau_f = float(sim.derivative_tau)
        self.fa, self.fb = (np.array(c) for c in (derivative_filter_coefficients(h, self.tau_f)
                                                  if self.tau_f > 0 else (0.0, 0.0)))
        self.tdi, self.noise = tdi, noise_theta
        self.jl = jidx.tolist() if noise_theta is not None else None
        self.y_f = X0[tdi].copy()
        self.prev: np.ndarray | None = None

    def __call__(self, k: int, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        thm = X[0] + self.noise[self.jl[k]] if self.noise is not None else X[0].copy()
        if self.tau_f > 0.0:
            if k:
                d = thm - self.prev
                d *= self.fb
                y_f = self.y_f * self.fa
                y_f += d  # a_f y_f + b_f (thm - thm_prev)
                self.y_f = y_f
            tdm = self.y_f
        else:
            tdm = X[self.tdi].copy()
        self.prev = thm
        thm.setflags(write=False)
        tdm.setflags(write=False)
        return thm, tdm


def _held_forcing(dist: DisturbanceParams, alphas: np.ndarray
                  ) -> tuple[Callable[[np.ndarray, np.ndarray], None], Callable[[np.ndarray], None]]:
    """``(forcing, hold)``: the integrator's forcing along G and the zero-order hold of tau.

    ``forcing(theta_dot, out)`` writes :meth:`~design.params.DisturbanceParams.held_forcing`,
    ``(tau + a) + b exp(-alpha theta_dot)``, into ``out`` in place, for the torque last given
    to ``hold(tau)`` (``c theta_dot`` is in the integrator's linear part,
    :func:`closed_loop_integrator`). The operations and their order are the definition's, so
    the values are too (tests/unit/test_simulate.py compares the two on random inputs).
    """
    neg_alpha = -alphas
    # scalars of the loop as 0-d float64 arrays: the same arithmetic as with Python floats,
    # ~0.15 us less per ufunc call (measured, numpy 2.4)
    a_d, b_d = np.array(float(dist.a)), np.array(float(dist.b))
    tpa = np.zeros(alphas.size)  # tau_k + a, updated every sample
    multiply, exp, add = np.multiply, np.exp, np.add

    def hold(tau: np.ndarray) -> None:
        add(tau, a_d, out=tpa)

    if b_d != 0.0:
        def forcing(y: np.ndarray, out: np.ndarray) -> None:
            multiply(y, neg_alpha, out)  # positional out: a little cheaper than out=
            exp(out, out)
            multiply(out, b_d, out)
            add(out, tpa, out)
    else:
        def forcing(y: np.ndarray, out: np.ndarray) -> None:
            out[...] = tpa
    return forcing, hold


def _n_sub(sim: SimulationParams) -> int:
    """ETDRK4 sub-steps per sample period (``ceil(h / max_step_s)``), checked against MAX_STEPS."""
    h = 1.0 / float(sim.sample_rate_hz)
    n_steps = _n_steps(sim)
    # SimulationParams refuses such a config already; this keeps a hand-built one from a
    # loop of ~h / max_step_s sub-steps per sample that would never end
    n_sub_f = max(1.0, h / sim.max_step_s)
    if n_steps * n_sub_f > MAX_STEPS:
        raise ValueError(f"simulation.max_step_s = {sim.max_step_s!r} s needs {n_sub_f:.3g} sub-steps "
                         f"per sample, {n_steps * n_sub_f:.3g} in all; allowed at most {MAX_STEPS:.0e}")
    return max(1, math.ceil(h / sim.max_step_s - 1e-9))


class _Step:
    """One sample of the plant with the torque held: ``n_sub`` ETDRK4 steps, then ``Y = P x``.

    ``Y`` holds every linear product of a step: the integrator's rows, then the output rows
    (theta, theta_dot, tip) and the divergence check rows of :func:`_output_rows`. The state
    alternates between two buffers (three with sub-steps), so the previous state survives
    until the next check.
    """

    def __init__(self, model: FlexibleLink | _PlantStack, sim: SimulationParams, nb: int,
                 forcing: Callable[[np.ndarray, np.ndarray], None]) -> None:
        h = 1.0 / float(sim.sample_rate_hz)
        self.n_sub = _n_sub(sim)
        integ = _integrator(model, h / self.n_sub, sim)
        self.linear = _linear_into(integ)
        self.advance = integ.stepper(nb, forcing)
        n = model.n_states
        self.Y = np.empty((integ.n_rows, nb))
        self.outputs = self.Y[n + 1:n + 4]  # theta, theta_dot, tip
        self.checks = self.Y[n + 4:n + 7]  # divergence check rows: |row x| <= 1 when healthy
        self.spare = np.empty((n, nb))
        self.sub = np.empty((n, nb)) if self.n_sub > 1 else None

    def __call__(self, X: np.ndarray) -> np.ndarray:
        """x_k+1 from x_k (whose ``Y`` is current), and its ``Y``; ``X``'s buffer is the next spare.

        Run with over/invalid ignored: a diverging run may overflow here; it is caught by the
        check on ``Y`` before anything sees it.
        """
        advance, linear, Y = self.advance, self.linear, self.Y
        X_next = advance(X, Y, self.spare)
        if self.sub is not None:
            X_sub = self.sub
            for _ in range(self.n_sub - 1):
                linear(X_next, Y)
                X_next, X_sub = advance(X_next, Y, X_sub), X_next
            self.sub = X_sub
        linear(X_next, Y)
        self.spare = X
        return X_next


class _Divergence:
    """The divergence check and the parking of diverged runs (module docstring).

    A run fails at sample k when a check row of ``Y`` exceeds 1 in magnitude (or is not
    finite), or when the policy's torque for it is not finite. It is then parked: zero state,
    zero torque from then on; ``k_div`` is the sample, ``x_final`` the last state that passed.
    """

    def __init__(self, checks: np.ndarray, nb: int, n: int) -> None:
        self.checks = checks
        self.flat = checks.reshape(-1)  # a view (whole rows of a C-ordered array)
        self.k_div = np.full(nb, -1, dtype=np.int64)
        self.x_final = np.empty((nb, n))
        self.active = np.ones(nb, dtype=bool)
        self.parked = np.zeros(0, dtype=np.int64)

    def sum_sq(self) -> float:
        """Sum of squares of the check rows: <= 1 implies every |entry| <= 1 (in floating point
        too: the terms are >= 0), so the exact check is needed only if not."""
        return np.dot(self.flat, self.flat)

    def _fail(self, bad: np.ndarray, k: int, X_ok: np.ndarray) -> None:
        idx = np.nonzero(bad & self.active)[0]
        self.k_div[idx] = k
        self.x_final[idx] = X_ok[:, idx].T
        self.active[idx] = False
        self.parked = np.nonzero(~self.active)[0]

    def _park(self, X: np.ndarray, Y: np.ndarray) -> None:
        X[:, self.parked] = 0.0
        Y[:, self.parked] = 0.0

    def check_state(self, k: int, ss: float, X: np.ndarray, Y: np.ndarray, X_ok: np.ndarray) -> None:
        """Park the runs that fail the state check at sample k (``ss`` from :meth:`sum_sq`)."""
        if self.parked.size:
            self._park(X, Y)
        if not ss <= 1.0 and not np.abs(self.checks).max() <= 1.0:  # NaN-safe: False on NaN
            ok = np.all(np.abs(self.checks) <= 1.0, axis=0)
            self._fail(~ok, k, X_ok)
            self._park(X, Y)

    def check_torque(self, k: int, tau: np.ndarray, X: np.ndarray) -> np.ndarray:
        """Zero torque for parked runs; a run whose torque is not finite fails at sample k."""
        if self.parked.size:
            tau = np.where(self.active, tau, 0.0)
        if not math.isfinite(np.add.reduce(tau)):
            bad = ~np.isfinite(tau)
            self._fail(bad, k, X)
            tau = np.where(bad, 0.0, tau)
        return tau


def _call_policy(policy: Policy, k: int, fs: float, thm: np.ndarray, tdm: np.ndarray,
                 ref: RefSample, z: np.ndarray, z_shape: tuple[int, int]
                 ) -> tuple[np.ndarray, np.ndarray]:
    """``tau_k, z_k+1 = policy(t_k, theta_m, theta_dot_m, ref_k, z_k)``, shapes checked."""
    tau, z = policy(k / fs, thm, tdm, ref, z)
    tau = np.asarray(tau, dtype=float)
    if tau.shape != z_shape[:1]:
        raise ValueError(f"policy returned tau of shape {tau.shape} at t = {k / fs:g} s, "
                         f"expected ({z_shape[0]},)")
    if getattr(z, "shape", None) != z_shape:
        raise ValueError(f"policy returned a state of shape {getattr(z, 'shape', type(z))} "
                         f"at t = {k / fs:g} s, expected {z_shape}")
    return tau, z


class _Recorder:
    """Every ``rec``-th sample into (nt, ..., nb) buffers (returned transposed), or to
    ``on_record``; :meth:`result` assembles the :class:`SimResult`."""

    def __init__(self, n_steps: int, rec: int, nb: int, on_record: Callable | None,
                 buffers: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        self.rec, self.on_record = rec, on_record
        self.nt = n_steps // rec + 1 if on_record is None else 0
        if buffers is not None:  # filled by the compiled loop (design.kernels.driver)
            self.R_out, self.R_m = buffers
            return
        # np.full touches every page now: first-touch page faults inside the loop
        # cost more than the integrator itself (measured ~14 us per array per step).
        # theta_m and the noise are rebuilt after the loop from theta and the noise table.
        self.R_out = np.full((self.nt, 3, nb), np.nan)  # theta, theta_dot, tip
        self.R_m = np.full((self.nt, 2, nb), np.nan)  # theta_dot_m, tau

    def __call__(self, k: int, outputs: np.ndarray, tdm: np.ndarray, tau: np.ndarray) -> None:
        if self.on_record is None:
            j = k // self.rec
            self.R_out[j] = outputs
            self.R_m[j, 0] = tdm
            self.R_m[j, 1] = tau
        else:
            self.on_record(k, outputs, tdm, tau)

    def result(self, div: _Divergence, X: np.ndarray, fs: float, n_steps: int, ref: RefSample,
               alphas: np.ndarray, noise_theta: np.ndarray | None, noise_torque: np.ndarray | None,
               jidx: np.ndarray | None) -> SimResult:
        """The result; samples at and after a run's divergence NaN in every recorded array."""
        rec, nt, R_out, R_m = self.rec, self.nt, self.R_out, self.R_m
        nb = alphas.size
        div.x_final[div.active] = X.T[div.active]
        diverged = div.k_div >= 0
        t_div = np.where(diverged, div.k_div / fs, np.nan)
        theta = R_out[:, 0]
        if (noise_theta is not None or noise_torque is not None) and nt:
            R_noise = (noise_theta if noise_theta is not None else noise_torque)[jidx[::rec]]
        else:
            R_noise = np.zeros((nt, nb))
        # the same float operation as in the sensor, so theta_m is bit-identical to what the policy
        # saw; without angle noise theta_m is theta itself (one array, not a copy)
        theta_m = theta + R_noise if noise_theta is not None else theta
        for i in np.nonzero(diverged)[0]:
            j0 = -(-int(div.k_div[i]) // rec)  # first record index with sample k >= k_div
            for arr in (R_out[:, :, i], R_m[:, :, i], R_noise[:, i], theta_m[:, i]):
                arr[j0:] = np.nan
        t_grid = np.arange(n_steps + 1) / fs
        return SimResult(
            t=t_grid[::rec][:nt].copy(), theta=theta.T, theta_ref=np.asarray(ref.r)[::rec][:nt].copy(),
            theta_m=theta_m.T, tau=R_m[:, 1].T, tip=R_out[:, 2].T, diverged=diverged,
            t_diverged=t_div, x_final=div.x_final, theta_dot=R_out[:, 1].T, theta_dot_m=R_m[:, 0].T,
            noise=R_noise.T, alpha=alphas.copy(),
        )


def _simulate(
    model: FlexibleLink,
    policy: Policy,
    alphas: ArrayLike,
    reference: str,
    sim: SimulationParams,
    *,
    noise: bool,
    seeds: ArrayLike | None,
    x0: ArrayLike | None,
    record_every: int,
    progress: bool,
    blocks: list[slice] | None = None,
    on_record: Callable[[int, np.ndarray, np.ndarray, np.ndarray], None] | None = None,
    engine: str | None = None,
) -> list[SimResult]:
    """:func:`simulate`; with ``blocks``, the result split into those runs, and (with noise)
    each block's default seeds those of a separate call (``SeedSequence(seed).spawn(nb_i)``).
    With ``on_record``, the recorded samples go to it instead of the result (see
    :func:`simulate_plants`)."""
    a_run, n_steps, rec, X = _check_run(model, policy, alphas, sim, x0, record_every)
    nb, n, fs = a_run.size, model.n_states, float(sim.sample_rate_hz)
    ref, refs = _reference_samples(reference, n_steps, fs)
    noise_theta, noise_torque, jidx = _noise_table(sim, noise, seeds, nb, n_steps, blocks)
    parts = policy.parts_slices() if isinstance(policy, _Stacked) else [(policy, slice(0, nb))]
    progs = _kernel_programs(parts, engine)
    if progs is not None:
        res = _simulate_kernel(model, parts, progs, a_run, sim, X, ref, noise_theta, noise_torque,
                               jidx, n_steps, rec, on_record, progress)
        if blocks is None:
            return [res]
        return [_block(res, sl, noise_theta is not None) for sl in blocks]
    sensor = _Sensor(sim, X, model.theta_dot_index, noise_theta, jidx)
    jl = jidx.tolist() if jidx is not None else None  # sample -> row of the noise table
    forcing, hold = _held_forcing(model.disturbance, a_run)
    step = _Step(model, sim, nb, forcing)
    Y, outputs = step.Y, step.outputs
    z = policy.initial_state(nb)
    z_shape = (nb, int(policy.n_states))
    if getattr(z, "shape", None) != z_shape:
        raise ValueError(f"policy.initial_state({nb}) must have shape {z_shape}, "
                         f"got {getattr(z, 'shape', type(z))}")
    record = _Recorder(n_steps, rec, nb, on_record)
    div = _Divergence(step.checks, nb, n)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=n_steps, unit="step", desc=f"simulate nb={nb}")

    errstate = np.errstate
    X_ok = X  # last state of each run that passed the check
    with errstate(over="ignore", invalid="ignore"):
        step.linear(X, Y)
        ss = div.sum_sq()
    for k in range(n_steps + 1):
        div.check_state(k, ss, X, Y, X_ok)
        X_ok = X
        thm, tdm = sensor(k, X)
        tau, z = _call_policy(policy, k, fs, thm, tdm, refs[k], z, z_shape)
        if noise_torque is not None:
            tau = tau + noise_torque[jl[k]]  # torque noise, held like tau
        tau = div.check_torque(k, tau, X)
        if k % rec == 0:
            record(k, outputs, tdm, tau)
        if k == n_steps:
            break
        hold(tau)
        with errstate(over="ignore", invalid="ignore"):
            X = step(X)
            ss = div.sum_sq()
        if bar is not None and (k + 1) % 1000 == 0:
            bar.update(1000)
    if bar is not None:
        bar.update(n_steps - bar.n)
        bar.close()
    res = record.result(div, X, fs, n_steps, ref, a_run, noise_theta, noise_torque, jidx)
    if blocks is None:
        return [res]
    return [_block(res, sl, noise_theta is not None) for sl in blocks]


# --------------------------------------------------------------------------- the compiled path
#: Environment variable choosing the engine when the ``engine`` argument is not given.
ENGINE_ENV = "FLEXSTUDY_ENGINE"
#: Accepted engines: ``"auto"`` (compiled when every policy is kernel-capable), ``"numpy"``
#: (the reference loop above, always), ``"kernel"`` (compiled, or an error).
ENGINES = ("auto", "numpy", "kernel")


def _engine(engine: str | None) -> str:
    import os

    name = engine if engine is not None else (os.environ.get(ENGINE_ENV) or "auto")
    if name not in ENGINES:
        src = "engine" if engine is not None else f"${ENGINE_ENV}"
        raise ValueError(f"{src} must be one of {', '.join(map(repr, ENGINES))}, got {name!r}")
    return name


def _kernel_programs(parts: list[tuple[Policy, slice]], engine: str | None):
    """The kernel programs of the batch's policies, or None for the numpy loop."""
    name = _engine(engine)
    if name == "numpy":
        return None
    from design.kernels.driver import programs

    progs = programs(parts)
    if progs is None and name == "kernel":
        bad = next(p for p, _ in parts if programs([(p, slice(0, 1))]) is None)
        raise ValueError(f"engine='kernel': policy {bad!r} is not kernel-capable (it declares no "
                         "kernel_blocks(); see design.kernels.blocks)")
    if progs is not None:
        from design.kernels.build import KernelUnavailable, library

        try:
            library()
        except KernelUnavailable as exc:
            if name == "kernel":
                raise
            _warn_no_kernel(str(exc))
            return None
    return progs


@functools.lru_cache(maxsize=1)
def _warn_no_kernel(why: str) -> None:
    import warnings

    warnings.warn(f"the compiled simulator is unavailable, simulating in the numpy loop: {why}",
                  RuntimeWarning, stacklevel=4)


def _simulate_kernel(model: FlexibleLink | _PlantStack, parts: list[tuple[Policy, slice]], progs: list,
                     a_run: np.ndarray, sim: SimulationParams, X: np.ndarray, ref: RefSample,
                     noise_theta: np.ndarray | None, noise_torque: np.ndarray | None,
                     jidx: np.ndarray | None, n_steps: int, rec: int, on_record: Callable | None,
                     progress: bool) -> SimResult:
    """:func:`_simulate` in the compiled loop (:mod:`design.kernels`): the same set-up (the
    integrator, the output and check rows, the noise table, the filter coefficients) and the
    same result assembly (:meth:`_Recorder.result`)."""
    from design.kernels import driver

    h = 1.0 / float(sim.sample_rate_hz)
    n_sub = _n_sub(sim)
    integ = _integrator(model, h / n_sub, sim)
    tau_f = float(sim.derivative_tau)
    filt = derivative_filter_coefficients(h, tau_f) if tau_f > 0 else None
    dist = model.disturbance
    nb = a_run.size
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=n_steps, unit="step", desc=f"simulate nb={nb} (compiled)")
    try:
        kr = driver.run(parts, progs, integ, n_sub, X, model.theta_dot_index, a_run,
                        float(dist.a), float(dist.b), filt, noise_theta, noise_torque, jidx, ref,
                        n_steps, rec, on_record, bar)
    finally:
        if bar is not None:
            bar.close()
    record = _Recorder(n_steps, rec, nb, on_record, buffers=(kr.R_out, kr.R_m))
    return record.result(kr, kr.X, float(sim.sample_rate_hz), n_steps, ref, a_run, noise_theta,
                         noise_torque, jidx)
