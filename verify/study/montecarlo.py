"""Monte Carlo robustness over uncertain plants and noise: sampling, tasks, execution (issue 11).

A study of ``montecarlo.n_samples`` samples; sample ``i`` is a plant (the
``[plant]`` section with its uncertain fields replaced by draws), an alpha and a
noise seed, all drawn from ``np.random.SeedSequence(montecarlo.seed,
spawn_key=(i,))`` alone (:func:`draw_samples`). Every controller of
:func:`montecarlo_controllers` runs on every sample with the same noise stream
(common random numbers, so the controllers are compared on paired runs).

The work is cut into tasks of ``montecarlo.samples_per_task`` consecutive samples;
a task builds its plants (once per distinct plant: an alpha- or noise-only
study builds one) and simulates all its runs in one batched call
(:func:`design.simulate.simulate_plants`). Because a task's result depends only
on its sample range, the table is the same whether the tasks run in this
process, on a local Dask cluster or on a remote one, in whatever order, and
when a task is retried after its worker died (tests/unit/test_montecarlo.py).

Execution (:func:`run_montecarlo`): ``"serial"`` (this process), a
``LocalCluster`` (default: one single-threaded worker process per core) or an
existing scheduler ``tcp://host:port``, chosen by the ``--scheduler`` option,
else the environment variable :data:`SCHEDULER_ENV`, else ``[cluster]
scheduler`` in the config. :class:`~design.params.ClusterParams` is in no
stage's cache key: where the runs execute cannot change a number.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
import os
import sys
import threading
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass, fields, replace

import numpy as np
import pandas as pd
import scipy.special
import scipy.stats

from design import interrupts, registry
from design.controllers import Controller
from design.params import ConfigError, MonteCarloParams, PlantParams, Study, UncertainParam
from design.plant import FlexibleLink, build_model
from design.simulate import reference, simulate_plants
from verify.study.box import Box, box_of, check_box_resolution, in_box

__all__ = [
    "SCHEDULER_ENV",
    "SLOTS",
    "METRICS",
    "COLUMNS",
    "SchedulerError",
    "Samples",
    "montecarlo_controllers",
    "cached_controllers",
    "draw_samples",
    "task_ranges",
    "run_task",
    "resolve_scheduler",
    "local_cluster",
    "run_montecarlo",
    "clopper_pearson",
    "upper_bound",
]

#: Environment variable naming the Dask scheduler (``serial``, ``tcp://host:port``).
SCHEDULER_ENV = "FLEXSTUDY_SCHEDULER"
#: Uncertain parameters in the order of their words in a sample's seed state (word 0 is
#: the noise seed, word 1 + k belongs to SLOTS[k]): alpha, then every PlantParams field.
SLOTS: tuple[str, ...] = ("alpha",) + tuple(f.name for f in fields(PlantParams))
#: Per-run metrics, in column order.
METRICS = ("metric", "mean_abs_error", "std_error", "max_abs_error", "rms_torque", "max_tip_deflection")


class SchedulerError(RuntimeError):
    """The Dask scheduler cannot be reached or the cluster cannot be started."""


#: Labels of the Monte Carlo study besides the tuned designs (design.registry).
FIXED_LABELS = ("corrected/hybrid", "paper/hybrid")


def designs_key(designs: dict | None) -> tuple:
    """The tuned designs' values and the recommendation (``tables/design.json``) as a hashable,
    canonical tuple."""
    if not designs:
        return ()
    table = designs.get("designs", {})
    vals = tuple(sorted((k, tuple(sorted((n, float(v)) for n, v in d.items()))) for k, d in table.items()))
    return (("recommended", str(registry.recommended(designs))), ("designs", vals))


def _designs_from_key(designs: tuple) -> dict:
    if not designs:
        return {}
    d = dict(designs)
    return {"recommended": d["recommended"], "designs": {k: dict(v) for k, v in d["designs"]}}


def labels_of(designs: tuple = ()) -> tuple[str, ...]:
    """The Monte Carlo study's labels: the recommended design first, then every other tuned
    design in registry order, then :data:`FIXED_LABELS`."""
    d = _designs_from_key(designs)
    if not d:
        return FIXED_LABELS
    best = d["recommended"]
    others = [k for k in registry.REGISTRY if k in d["designs"] and k != best]
    return (best, *others, *FIXED_LABELS)


def montecarlo_controllers(study: Study, designs: tuple = ()) -> dict[str, Controller]:
    """The controllers of the Monte Carlo study, keyed by label; the first is the recommended design.

    The one place that says which designs are sampled (:func:`labels_of`): every tuned design
    (the recommended one first), the corrected hybrid, the paper's hybrid as printed.
    ``designs``: :func:`designs_key` of ``tables/design.json``; without it only the fixed
    labels are sampled.
    """
    values = _designs_from_key(designs)
    return {lab: registry.build(study, lab, values) for lab in labels_of(designs)}


@functools.lru_cache(maxsize=2)
def cached_controllers(study: Study, designs: tuple = ()) -> tuple[tuple[str, Controller], ...]:
    """:func:`montecarlo_controllers` as (label, controller) pairs, built once per process (a
    worker runs many tasks; the corrected designs take about a second to synthesise)."""
    return tuple(montecarlo_controllers(study, designs).items())


#: Columns of montecarlo.csv after the uncertain parameters (which follow ``sample, controller``).
COLUMNS = ("noise_seed", "diverged", "t_diverged") + METRICS


# --------------------------------------------------------------------------- sampling
@dataclass(frozen=True)
class Samples:
    """Drawn samples ``index[0] .. index[-1]``.

    Attributes
    ----------
    index : ndarray of int64, (n,)
        Sample indices.
    values : dict of str to ndarray, (n,)
        Draws of every uncertain parameter, in ``montecarlo.uncertain`` order
        (alpha in s/rad, plant fields in their units).
    noise_seed : ndarray of uint64, (n,)
        Seed of each sample's measurement-noise stream.
    """

    index: np.ndarray
    values: dict[str, np.ndarray]
    noise_seed: np.ndarray


def _uniform_words(seed: int, indices: np.ndarray, n_words: int) -> np.ndarray:
    """(n, n_words) uint64: ``SeedSequence(seed, spawn_key=(i,)).generate_state(n_words)`` per i."""
    out = np.empty((indices.size, n_words), dtype=np.uint64)
    for r, i in enumerate(indices.tolist()):
        out[r] = np.random.SeedSequence(seed, spawn_key=(i,)).generate_state(n_words, np.uint64)
    return out


def _transform(u: UncertainParam, q: np.ndarray) -> np.ndarray:
    """Inverse CDF of ``u``'s distribution at probabilities ``q`` in (0, 1)."""
    if u.distribution == "uniform":
        return u.low + (u.high - u.low) * q
    if u.distribution == "normal":
        return u.mean + u.std * scipy.special.ndtri(q)
    a, b = (u.low - u.mean) / u.std, (u.high - u.mean) / u.std
    return np.clip(scipy.stats.truncnorm.ppf(q, a, b, loc=u.mean, scale=u.std), u.low, u.high)


def draw_samples(mc: MonteCarloParams, indices: np.ndarray | range) -> Samples:
    """The samples ``indices`` of the study, each from its own seed state.

    Sample ``i`` takes the words of ``SeedSequence(mc.seed, spawn_key=(i,))
    .generate_state(1 + len(SLOTS))``: word 0 is its noise seed, word ``1 + k``
    gives 53 random bits, a probability ``q`` in (0, 1), for parameter
    ``SLOTS[k]``, whose draw is its distribution's inverse CDF at ``q``. So a
    draw depends on ``mc.seed``, the index and that parameter's distribution
    only: never on ``n_samples``, the other parameters, or the order or place
    (worker) in which samples are drawn.

    Parameters
    ----------
    mc : MonteCarloParams
    indices : array_like of int or range
        Sample indices (>= 0).

    Returns
    -------
    Samples
        Draws in each parameter's unit (alpha [s/rad], plant fields as in
        :class:`~design.params.PlantParams`).
    """
    idx = np.asarray(indices, dtype=np.int64).reshape(-1)
    words = _uniform_words(mc.seed, idx, 1 + len(SLOTS))
    # 53 random bits -> (0, 1), never 0 or 1 (the normal's inverse CDF is finite there)
    q = ((words[:, 1:] >> np.uint64(11)).astype(np.float64) + 0.5) * 2.0**-53
    values = {u.name: _transform(u, q[:, SLOTS.index(u.name)]) for u in mc.uncertain}
    return Samples(idx, values, words[:, 0].copy())


def check_samples(study: Study, s: Samples) -> None:
    """Check that every drawn sample makes a valid run.

    Every sample's plant is built as a :class:`PlantParams` (its own validation)
    and every alpha is checked against the disturbance's range.

    Raises
    ------
    ConfigError
        Naming the parameter (``montecarlo.uncertain.EI``), its distribution,
        the first offending sample and the plant's own message (value, allowed
        range, unit).
    """
    d = study.disturbance
    if "alpha" in s.values:
        a = s.values["alpha"]
        bad = np.nonzero(~((a >= d.alpha_min) & (a <= d.alpha_max)))[0]
        if bad.size:
            j = int(bad[0])
            u = study.montecarlo.param("alpha")
            raise ConfigError(
                f"montecarlo.uncertain.alpha ({u.distribution}) draws {a[j]:.6g} s/rad at sample "
                f"{int(s.index[j])} ({bad.size} of {a.size} samples), outside the disturbance range "
                f"[{d.alpha_min:g}, {d.alpha_max:g}]; narrow the distribution or use a truncnormal")
    names = [n for n in s.values if n != "alpha"]
    for j in range(s.index.size):
        try:
            replace(study.plant, **{n: float(s.values[n][j]) for n in names})
        except ConfigError as exc:
            bad_name = next((n for n in names if f"plant.{n} " in str(exc)), names[0] if names else "?")
            u = study.montecarlo.param(bad_name)
            raise ConfigError(f"montecarlo.uncertain.{bad_name} ({u.distribution if u else '?'}) makes "
                              f"sample {int(s.index[j])} an invalid plant: {exc}") from None


def task_ranges(mc: MonteCarloParams) -> list[tuple[int, int]]:
    """Sample ranges ``[start, stop)`` of the tasks: fixed by the config, not by the cluster."""
    k = mc.samples_per_task
    return [(a, min(a + k, mc.n_samples)) for a in range(0, mc.n_samples, k)]


# --------------------------------------------------------------------------- one task
@functools.lru_cache(maxsize=64)
def _model(plant: PlantParams, study: Study, checked: bool = False) -> FlexibleLink:
    # ``checked``: the plant lies in the box whose mesh :func:`_checked_box` checked: the
    # model's own check (a second eigenproblem on a twice finer mesh) would repeat it
    return build_model(plant, study.disturbance, study.discretisation, check_resolution=not checked)


@functools.lru_cache(maxsize=4)
def _checked_box(study: Study) -> Box | None:
    """The study's uncertainty box with its mesh checked at the corners
    (:func:`verify.study.box.check_box_resolution`), once per process; None if a corner fails
    the check (then every sample gets the model's own check, and fails as it would have)."""
    try:
        box = box_of(study)
        check_box_resolution(study, box)
    except ConfigError:
        return None
    return box


class _Accumulator:
    """Running sums of the per-run metrics, fed by ``simulate_plants(on_record=...)``.

    Over the recorded samples k: e_k = theta_d(t_k) - theta_k; mean |e|, std(e)
    (population, from the sums of e and e^2), max |e|, rms torque, max |tip|.
    Constant memory per run, whatever the horizon.
    """

    def __init__(self, nb: int, theta_ref: np.ndarray, metric_start: int = 0) -> None:
        self.r = theta_ref
        self.n = 0
        self.k0, self.n_win = int(metric_start), 0
        self.s_win = np.zeros(nb)
        self.s_abs, self.s_e, self.s_e2, self.s_tau2 = (np.zeros(nb) for _ in range(4))
        self.m_abs, self.m_tip = np.zeros(nb), np.zeros(nb)
        self._e, self._t = np.empty(nb), np.empty(nb)

    def __call__(self, k: int, out: np.ndarray, theta_dot_m: np.ndarray, tau: np.ndarray) -> None:
        e, t = self._e, self._t
        np.subtract(self.r[k], out[0], e)
        self.s_e += e
        np.multiply(e, e, t)
        self.s_e2 += t
        np.abs(e, e)
        self.s_abs += e
        if k >= self.k0:  # the study metric's window (verify.study.metrics.metric_window)
            self.s_win += e
            self.n_win += 1
        np.maximum(self.m_abs, e, out=self.m_abs)
        np.multiply(tau, tau, t)
        self.s_tau2 += t
        np.abs(out[2], t)
        np.maximum(self.m_tip, t, out=self.m_tip)
        self.n += 1

    def metrics(self, sl: slice, diverged: np.ndarray) -> dict[str, np.ndarray]:
        """The metrics of :data:`METRICS` for the runs ``sl``; NaN where ``diverged``."""
        n = self.n
        mean = self.s_e[sl] / n
        vals = {
            "metric": self.s_win[sl] / max(self.n_win, 1),
            "mean_abs_error": self.s_abs[sl] / n,
            "std_error": np.sqrt(np.maximum(self.s_e2[sl] / n - mean * mean, 0.0)),
            "max_abs_error": self.m_abs[sl].copy(),
            "rms_torque": np.sqrt(self.s_tau2[sl] / n),
            "max_tip_deflection": self.m_tip[sl].copy(),
        }
        return {k: np.where(diverged, np.nan, v) for k, v in vals.items()}


def sample_models(study: Study, s: Samples) -> list[FlexibleLink]:
    """The plant of each drawn sample (what a task builds before it simulates): the FE model of
    its parameters, the mesh checked once at the corners of the box (:func:`_checked_box`)
    instead of once per sample -- the FE error is smooth and nearly constant over the box, so
    the corners stand for its inside (:func:`verify.study.box.check_box_resolution`) -- unless
    the sample lies outside the box (a normal's tail) or a corner fails: then its own check."""
    plant_names = [n for n in s.values if n != "alpha"]
    box = _checked_box(study) if plant_names else None
    models = []
    for j in range(s.index.size):
        p = replace(study.plant, **{n: float(s.values[n][j]) for n in plant_names}) if plant_names \
            else study.plant
        models.append(_model(p, study, box is not None and in_box(box, p, study.plant)))
    return models


def run_task(study: Study, start: int, stop: int, designs: tuple = ()) -> pd.DataFrame:
    """Simulate samples ``[start, stop)`` under every controller in one batched call.

    Pure: the result depends on ``study``, ``start`` and ``stop`` only (what a
    Dask worker runs, and re-runs after a failure).

    Parameters
    ----------
    study : Study
    start, stop : int
        Sample range, ``0 <= start < stop <= study.montecarlo.n_samples``.

    Returns
    -------
    pandas.DataFrame
        One row per (sample, controller), in that order: ``sample``,
        ``controller``, the drawn parameters, ``noise_seed``, ``diverged``,
        ``t_diverged`` [s] (NaN if not), then :data:`METRICS` over the samples
        recorded every ``montecarlo.record_every`` (NaN if diverged):
        mean |e| and max |e| [rad] with e = theta_d - theta, std(e) [rad],
        rms torque [N m], max |tip deflection| [m].
    """
    mc = study.montecarlo
    if not (0 <= start < stop <= mc.n_samples):
        raise ValueError(f"task range [{start}, {stop}) must lie in [0, {mc.n_samples}) and be non-empty")
    s = draw_samples(mc, range(start, stop))
    ctrls = cached_controllers(study, designs)
    models = sample_models(study, s)
    nominal_alpha = 0.5 * (study.disturbance.alpha_min + study.disturbance.alpha_max)
    alphas = s.values.get("alpha", np.full(s.index.size, nominal_alpha))
    sim = replace(study.simulation, horizon_s=mc.horizon_s)
    k, nb = len(ctrls), s.index.size
    n_steps = round(mc.horizon_s * sim.sample_rate_hz)
    acc = _Accumulator(k * nb, reference(mc.reference, np.arange(n_steps + 1) / sim.sample_rate_hz).r,
                       sim.metric_start_index)
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)  # diverging runs are expected
        res = simulate_plants([models] * k, [c for _, c in ctrls], [alphas] * k, mc.reference, sim,
                              noise=mc.noise, seeds=[s.noise_seed] * k, record_every=mc.record_every,
                              on_record=acc)
    blocks = []
    for b, ((label, _), r) in enumerate(zip(ctrls, res, strict=True)):
        met = acc.metrics(slice(b * nb, (b + 1) * nb), r.diverged)
        cols = {"sample": s.index, "controller": label}
        cols.update({n: s.values[n] for n in s.values})
        cols.update(noise_seed=s.noise_seed, diverged=r.diverged, t_diverged=r.t_diverged, **met)
        blocks.append(pd.DataFrame(cols))
    df = pd.concat(blocks, ignore_index=True)
    order = {label: i for i, (label, _) in enumerate(ctrls)}
    df["_c"] = df.controller.map(order)
    return df.sort_values(["sample", "_c"], kind="stable").drop(columns="_c").reset_index(drop=True)


# --------------------------------------------------------------------------- execution
def resolve_scheduler(study: Study, cli: str | None = None) -> tuple[str, str]:
    """Where the runs execute, and which setting said so.

    Precedence: ``cli`` (the ``--scheduler`` option), else the environment
    variable :data:`SCHEDULER_ENV`, else ``study.cluster.scheduler``.

    Returns
    -------
    (str, str)
        ``""`` (a local cluster), ``"serial"`` (this process) or an address
        ``tcp://host:port``; and ``"--scheduler"``, ``"$FLEXSTUDY_SCHEDULER"``
        or ``"config [cluster] scheduler"`` for error messages.
    """
    if cli is not None:
        return cli, "--scheduler"
    env = os.environ.get(SCHEDULER_ENV, "")
    if env:
        return env, f"${SCHEDULER_ENV}"
    return study.cluster.scheduler, "config [cluster] scheduler"


def local_cluster(n_workers: int):
    """A ``distributed.LocalCluster`` of ``n_workers`` single-threaded worker processes.

    No dashboard, and the workers' statistical profiler off: it samples every
    thread every 10 ms and costs the simulating thread a few per cent (measured).
    """
    import logging

    import dask
    from distributed import LocalCluster

    with dask.config.set({"distributed.worker.profile.enabled": False}):
        return LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                            dashboard_address=None, silence_logs=logging.ERROR)


def check_scheduler(study: Study, cli: str | None = None) -> None:
    """Fail fast (SchedulerError, within ``cluster.connect_timeout_s``) if a given scheduler is
    unreachable -- before any stage runs, so an unreachable cluster is not found out after the
    upstream stages' minutes of work."""
    where, source = resolve_scheduler(study, cli)
    if where and where != "serial":
        with _client(study, where, source):
            pass


@contextlib.contextmanager
def _client(study: Study, scheduler: str, source: str) -> Iterator:
    """A ``distributed.Client`` on ``scheduler`` (a new LocalCluster for ``""``), closed on exit."""
    from distributed import Client

    # Starting a cluster or a client waits in distributed's sync() in slices of 10 s, and a signal
    # that another thread takes does not wake that wait (a 5 s start with SIGINT sent to another
    # thread: 5.9 s to the interrupt, tests/unit/test_montecarlo.py). In a worker thread
    # (design.interrupts.call: signals blocked there and in every thread it starts) the main thread
    # polls, and raises within 0.05 s.
    if scheduler:
        timeout = study.cluster.connect_timeout_s
        try:
            client = interrupts.call(Client, scheduler, timeout=f"{timeout}s", set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise SchedulerError(f"cannot reach the Dask scheduler {scheduler!r} (from {source}) within "
                                 f"{timeout:g} s: {type(exc).__name__}: {exc}".splitlines()[0]) from None
        try:
            yield client
        finally:
            client.close()
        return
    n = study.cluster.n_workers or os.cpu_count() or 1
    try:
        cluster = interrupts.call(local_cluster, n)
    except (OSError, RuntimeError) as exc:
        raise SchedulerError(f"cannot start a local Dask cluster of {n} workers: {exc}") from None
    client = interrupts.call(Client, cluster, set_as_default=False)
    interrupted = False
    try:
        yield client
    except KeyboardInterrupt:
        interrupted = True
        _kill_workers(cluster)
        raise
    finally:
        if interrupted:
            # The workers are gone. Closing the client and the cluster is left to a daemon thread, not
            # waited for: each close joins its event loop's thread (distributed's LoopRunner.stop, up
            # to 10 s) whatever timeout it is given. The CLI exits at once after an interrupt
            # (os._exit), which ends the thread; in a library call it finishes in the background.
            threading.Thread(target=_close_quietly, args=(client, cluster), name="flexstudy-dask-close",
                             daemon=True).start()
        else:
            client.close()
            cluster.close()


def _close_quietly(client, cluster) -> None:
    for obj in (client, cluster):
        with contextlib.suppress(Exception):
            obj.close()


def _kill_workers(cluster) -> None:
    """End a local cluster's worker processes now (an interrupt: stop within 2 s).

    A graceful close waits for the task a worker runs (a batch of simulations,
    seconds to minutes); SIGKILL'd workers return nothing, and nothing of theirs is
    kept. Their nannies are told not to restart them.
    """
    import signal

    for nanny in list(getattr(cluster, "workers", {}).values()):
        if hasattr(nanny, "close_gracefully"):
            nanny.close_gracefully(reason="interrupted")
        pid = getattr(nanny, "pid", None)
        if pid:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


def run_montecarlo(study: Study, *, scheduler: str | None = None, progress: bool = False,
                   on_submitted: Callable[[object, list], None] | None = None,
                   designs: tuple = ()) -> pd.DataFrame:
    """All runs of ``study.montecarlo``: one row per (sample, controller), canonical order.

    Parameters
    ----------
    study : Study
    scheduler : str, optional
        ``"serial"``, ``""`` (local cluster) or ``tcp://host:port``; overrides the
        environment and the config (see :func:`resolve_scheduler`).
    progress : bool
        Show a tqdm progress bar (runs done).
    on_submitted : callable, optional
        ``on_submitted(client, futures)`` once the tasks are submitted to Dask
        (tests use it to kill a worker mid-run).

    Raises
    ------
    ConfigError
        If a drawn sample makes an invalid plant or alpha (before any run).
    SchedulerError
        If the scheduler cannot be reached or the cluster cannot start.
    """
    mc = study.montecarlo
    check_samples(study, draw_samples(mc, range(mc.n_samples)))  # every draw, before any work
    ranges = task_ranges(mc)
    where, source = resolve_scheduler(study, scheduler)
    # in a worker thread (design.interrupts.call): building the controllers runs the fuzzy
    # estimator's IPOPT solves and casadi graph code, and a KeyboardInterrupt raised while casadi's
    # SWIG layer converts an argument is swallowed there (its overload resolution tries the next
    # one). Measured: a SIGINT taken in ca.repmat's DM_from_array ended the stage 18 s later, at the
    # end of its run (design.interrupts.watch re-raised it). The main thread polls instead.
    n_ctrl = len(interrupts.call(cached_controllers, study, designs))
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=mc.n_samples * n_ctrl, unit="run", desc="montecarlo", file=sys.stderr)
    parts: dict[int, pd.DataFrame] = {}
    try:
        if where == "serial":
            for k, (a, b) in enumerate(ranges):
                # in a worker thread: a signal interrupts even a long compiled kernel at once
                parts[k] = interrupts.call(run_task, study, a, b, designs)
                if bar is not None:
                    bar.update(len(parts[k]))
        else:
            from distributed import as_completed

            from design.kernels import warm

            warm()  # compile the simulator here, once: the workers then load it from the cache
            with _client(study, where, source) as client:
                futures = [client.submit(run_task, study, a, b, designs,
                                         key=f"montecarlo-{k}-{a}-{b}-{_study_token(study)}-"
                                             f"{abs(hash(designs)) % 10**8}", retries=2)
                           for k, (a, b) in enumerate(ranges)]
                index = {f.key: k for k, f in enumerate(futures)}
                if on_submitted is not None:
                    on_submitted(client, futures)
                for fut, df in as_completed(futures, with_results=True, loop=client.loop):
                    parts[index[fut.key]] = df
                    if bar is not None:
                        bar.update(len(df))
    finally:
        if bar is not None:
            bar.close()
    return pd.concat([parts[k] for k in range(len(ranges))], ignore_index=True)


def _study_token(study: Study) -> str:
    import hashlib
    import json

    return hashlib.sha256(json.dumps(dataclasses.asdict(study), sort_keys=True, default=str).encode()
                          ).hexdigest()[:16]


# --------------------------------------------------------------------------- statistics
def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided Clopper-Pearson interval for a binomial proportion (k successes in n trials).

    ``[B(a/2; k, n-k+1), B(1-a/2; k+1, n-k)]`` with ``B`` the beta quantile and
    ``a = 1 - confidence``; 0 and 1 at the ends (Clopper & Pearson, Biometrika 1934).
    """
    _check_counts(k, n, confidence)
    a = 1.0 - confidence
    lo = 0.0 if k == 0 else float(scipy.stats.beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(scipy.stats.beta.ppf(1 - a / 2, k + 1, n - k))
    return lo, hi


def upper_bound(k: int, n: int, confidence: float = 0.95) -> float:
    """One-sided Clopper-Pearson upper bound: P <= this with ``confidence`` (beta quantile)."""
    _check_counts(k, n, confidence)
    return 1.0 if k == n else float(scipy.stats.beta.ppf(confidence, k + 1, n - k))


def _check_counts(k: int, n: int, confidence: float) -> None:
    if not (isinstance(n, (int, np.integer)) and n >= 1):
        raise ValueError(f"n must be an integer >= 1, got {n!r}")
    if not (isinstance(k, (int, np.integer)) and 0 <= k <= n):
        raise ValueError(f"k must be an integer in [0, n = {n}], got {k!r}")
    if not (0 < confidence < 1) or not math.isfinite(confidence):
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
