"""Measures of a simulated run: tracking metrics and the paper's eq. 26 curve.

One home for each: the simulate, sweep, certificates and Monte Carlo stages all
compute their numbers here.
"""

from __future__ import annotations

import numpy as np

__all__ = ["substantiation_curve", "tracking_metrics", "TRACKING_METRICS", "SMALL_DEFLECTION_FRACTION"]

#: The beam model is a small-deflection (linear Euler-Bernoulli) model: a run whose tip deflection
#: exceeds this fraction of the link length has left the range where it describes the arm.
SMALL_DEFLECTION_FRACTION = 0.1

#: Keys of :func:`tracking_metrics`.
TRACKING_METRICS = ("mean_error", "mean_abs_error", "std_error", "mse", "max_abs_error", "rms_torque")


def substantiation_curve(t: np.ndarray, theta: np.ndarray, tau: np.ndarray, M: float = 1.0
                         ) -> np.ndarray:
    """Eq. 26 along a run: int_0^t (theta^2 + tau^2) dt - M theta(t)^2 / 2.

    theta^2 by the trapezoidal rule; tau is held between samples (ZOH), so
    its integral is the exact left-rectangle sum.

    Parameters
    ----------
    t : ndarray, (nt,)
        Sample times [s].
    theta : ndarray, (nt,)
        Hub angle [rad].
    tau : ndarray, (nt,)
        Torque held from each sample to the next [N m].
    M : float
        The paper's storage weight (eq. 25).
    """
    dt = np.diff(t)
    th2 = theta**2
    i_th = np.concatenate([[0.0], np.cumsum(0.5 * (th2[1:] + th2[:-1]) * dt)])
    i_tau = np.concatenate([[0.0], np.cumsum(tau[:-1] ** 2 * dt)])
    return i_th + i_tau - 0.5 * M * th2


def tracking_metrics(e: np.ndarray, tau: np.ndarray) -> dict[str, np.ndarray]:
    """Per-run metrics of the tracking error ``e = theta_d - theta`` and the torque.

    Parameters
    ----------
    e : ndarray, (nb, nt)
        Tracking error of each run [rad] (NaN rows for diverged runs give NaN).
    tau : ndarray, (nb, nt)
        Applied torque [N m].

    Returns
    -------
    dict of ndarray, (nb,)
        ``mean_error`` [rad], ``mean_abs_error`` [rad], ``std_error`` [rad] (population),
        ``mse`` [rad^2], ``max_abs_error`` [rad], ``rms_torque`` [N m].
    """
    e = np.atleast_2d(np.asarray(e, dtype=float))
    tau = np.atleast_2d(np.asarray(tau, dtype=float))
    return {
        "mean_error": np.mean(e, axis=1),
        "mean_abs_error": np.mean(np.abs(e), axis=1),
        "std_error": np.std(e, axis=1),
        "mse": np.mean(e**2, axis=1),
        "max_abs_error": np.max(np.abs(e), axis=1),
        "rms_torque": np.sqrt(np.mean(tau**2, axis=1)),
    }
