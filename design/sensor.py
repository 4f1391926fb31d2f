"""Sensor models of the closed loop: band-limited white noise and the filtered derivative.

The paper applies "a white noise with the power of 0.001" (Section V) and
differentiates the measured angle (eq. 12); it gives neither the noise model
nor the differentiator. We read the noise as Simulink's *Band-Limited White
Noise* block (a zero-mean Gaussian sequence held over its sample time ``Ts``,
variance ``power / Ts``) and obtain theta_dot from a first-order filtered
derivative ``s / (tau_f s + 1)``.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["band_limited_white_noise", "noise_index", "derivative_filter_coefficients"]


def band_limited_white_noise(
    seeds: list[np.random.SeedSequence | int], n_samples: int, power: float, sample_time: float
) -> np.ndarray:
    """Held Gaussian noise samples, one independent stream per run.

    Parameters
    ----------
    seeds : list of SeedSequence or int
        One seed per run; run ``i`` draws from ``np.random.default_rng(seeds[i])``.
    n_samples : int
        Number of held values per run (value ``j`` holds on
        ``[j Ts, (j + 1) Ts)``).
    power : float
        Noise power ``P`` (Simulink's "noise power", the height of the PSD).
    sample_time : float
        Hold time ``Ts`` [s].

    Returns
    -------
    ndarray, (n_samples, len(seeds))
        Samples with mean 0 and variance ``power / sample_time``.
    """
    if not power >= 0:
        raise ValueError(f"noise power must be >= 0, got {power!r}")
    if not sample_time > 0:
        raise ValueError(f"noise sample time must be > 0 s, got {sample_time!r}")
    std = math.sqrt(power / sample_time)
    out = np.empty((int(n_samples), len(seeds)))
    for i, s in enumerate(seeds):
        out[:, i] = np.random.default_rng(s).standard_normal(int(n_samples))
    return out * std


def noise_index(n_steps: int, sample_rate_hz: float, sample_time: float) -> np.ndarray:
    """Index of the held noise value seen at each controller sample ``k = 0..n_steps``.

    ``j(k) = floor(t_k / Ts)`` with ``t_k = k / f_s``; exact integer arithmetic is
    used when ``Ts f_s`` is an integer (the usual case), so a hold boundary that
    falls on a sample is never missed by rounding.
    """
    ratio = sample_time * sample_rate_hz
    k = np.arange(int(n_steps) + 1)
    r = round(ratio)
    if r >= 1 and abs(ratio - r) <= 1e-9 * ratio:
        return k // r
    return np.floor(k / ratio + 1e-9).astype(np.int64)


def derivative_filter_coefficients(h: float, tau_f: float) -> tuple[float, float]:
    """Coefficients of the discrete filtered derivative ``y_k = a y_{k-1} + b (u_k - u_{k-1})``.

    The continuous filter ``tau_f y_dot + y = u_dot`` is integrated exactly over
    one sample period for an input that is linear between samples (first-order
    hold): ``a = exp(-h / tau_f)``, ``b = (1 - a) / h``. It is stable for every
    ``h / tau_f`` and returns the exact slope of a ramp after the transient.

    Parameters
    ----------
    h : float
        Sample period [s], > 0.
    tau_f : float
        Filter time constant [s], > 0.
    """
    if not (h > 0 and tau_f > 0):
        raise ValueError(f"need h > 0 s and tau_f > 0 s, got h={h!r}, tau_f={tau_f!r}")
    a = math.exp(-h / tau_f)
    return a, (1.0 - a) / h
