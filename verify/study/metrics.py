"""Measures of a simulated run: tracking metrics and the paper's eq. 26 curve.

One home for each: the simulate, sweep, certificates and Monte Carlo stages all
compute their numbers here.
"""

from __future__ import annotations

import numpy as np

__all__ = ["substantiation_curve", "tracking_metrics", "TRACKING_METRICS", "SMALL_DEFLECTION_FRACTION",
           "metric_window", "study_metric", "METRIC_NAME"]

#: The study's tracking metric in words (``simulation.metric_start_s`` and ``horizon_s`` fill it in).
METRIC_NAME = "mean |e| over t in [{start:g}, {end:g}] s"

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


def metric_window(sim, record_every: int = 1) -> slice:
    """The recorded samples of the study's metric window: t_k >= ``sim.metric_start``.

    Parameters
    ----------
    sim : SimulationParams
    record_every : int
        The run's recording stride (record j is sample j * record_every).
    """
    k0 = sim.metric_start_index
    return slice(-(-k0 // int(record_every)), None)


def study_metric(e: np.ndarray, sim, record_every: int = 1) -> np.ndarray:
    """The study's tracking metric per run: mean |e| over the window (:func:`metric_window`) [rad].

    The one definition the design model (:mod:`design.sampled_loop`), the design check, the
    sweep, the limit, the Monte Carlo stage and the report share: e = theta_d - theta (true
    hub angle), samples t in [simulation.metric_start_s, simulation.horizon_s] of a run that
    starts at rest. NaN for a diverged run (its samples are NaN).
    """
    e = np.atleast_2d(np.asarray(e, dtype=float))
    return np.mean(np.abs(e[:, metric_window(sim, record_every)]), axis=1)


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
