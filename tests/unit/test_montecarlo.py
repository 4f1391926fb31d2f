"""Monte Carlo study (issue 11): config, sampling, statistics, one task, worst case.

References: the Clopper-Pearson definition through scipy's binomial CDF and
its closed form at k = 0 (Clopper & Pearson 1934); Kolmogorov-Smirnov tests
against the declared distributions; the single-run simulator on a plant built
from the drawn parameters; python-control's poles of the linearised loop.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.stats

from design.controllers import closed_loop_linear
from design.params import ConfigError, MonteCarloParams, SimulationParams, Study, UncertainParam, study_from_dict
from design.plant import build_model
from design.simulate import simulate
from verify.study import montecarlo as mcmod
from verify.study.montecarlo import (
    check_samples,
    clopper_pearson,
    draw_samples,
    run_montecarlo,
    run_task,
    task_ranges,
    upper_bound,
)


def _uncertain(**specs):
    return {"montecarlo": {"uncertain": specs}}


# --------------------------------------------------------------------------- config
BAD = [
    ({"montecarlo": {"n_samples": -5}}, r"montecarlo\.n_samples must be an integer in \[1, 100000000\], got -5"),
    ({"montecarlo": {"n_samples": 0}}, r"montecarlo\.n_samples must be an integer in \[1"),
    ({"montecarlo": {"samples": 10}}, r"unknown key\(s\) montecarlo\.samples"),
    (_uncertain(EI={"distribution": "uniform", "low": 2.0, "high": 2.0}),
     r"montecarlo\.uncertain\.EI\.high must be in \(2, inf\], got 2\.0"),  # empty range
    (_uncertain(EI={"distribution": "uniform", "low": 2.3, "high": 1.7}),
     r"montecarlo\.uncertain\.EI\.high must be in \(2\.3, inf\], got 1\.7"),  # inverted range
    (_uncertain(EI={"distribution": "gauss", "mean": 2.0, "std": 0.1}),
     r"montecarlo\.uncertain\.EI\.distribution must be one of 'uniform', 'normal', 'truncnormal', got 'gauss'"),
    (_uncertain(EI={"distribution": "normal", "mean": 2.0}), r"montecarlo\.uncertain\.EI: a normal distribution "
     r"needs mean, std; std is missing"),
    (_uncertain(EI={"distribution": "normal", "mean": 2.0, "std": 0.1, "low": 1.0}),
     r"takes only mean, std, got low = 1\.0"),
    (_uncertain(EI={"distribution": "normal", "mean": 2.0, "std": -0.1}), r"montecarlo\.uncertain\.EI\.std must be in \(0"),
    (_uncertain(EI={"distribution": "uniform", "low": 1.0, "high": 2.0, "sigma": 1}),
     r"unknown key\(s\) montecarlo\.uncertain\.EI\.sigma"),
    (_uncertain(EI={"low": 1.0, "high": 2.0}), r"montecarlo\.uncertain\.EI\.distribution is missing"),
    (_uncertain(Ei={"distribution": "uniform", "low": 1.0, "high": 2.0}),
     r"montecarlo\.uncertain\.Ei is not an uncertain parameter; allowed: alpha, I_h, EI"),
    (_uncertain(EI={"distribution": "uniform", "low": -1.0, "high": 2.0}),
     r"montecarlo\.uncertain\.EI = uniform\[-1, 2\] reaches -1, an invalid plant: plant\.EI must be in \(0, inf\]"),
    (_uncertain(zeta={"distribution": "truncnormal", "mean": 0.5, "std": 0.1, "low": 0.0, "high": 1.0}),
     r"reaches 1, an invalid plant: plant\.zeta must be in \[0, 1\)"),
    (_uncertain(m={"distribution": "truncnormal", "mean": 2.0, "std": 0.1, "low": 0.0, "high": 1.0}),
     r"montecarlo\.uncertain\.m\.mean must be in \[0, 1\]"),
    (_uncertain(alpha={"distribution": "uniform", "low": -2.0, "high": 1.0}),
     r"montecarlo\.uncertain\.alpha range \[-2, 1\] must lie inside disturbance alpha range \[-1, 1\]"),
    (_uncertain(EI=3.0), r"montecarlo\.uncertain\.EI must be a table"),
    ({"montecarlo": {"reference": "triangle"}}, r"montecarlo\.reference must be one of"),
    ({"montecarlo": {"samples_per_task": 0}}, r"montecarlo\.samples_per_task must be an integer in \[1"),
    ({"cluster": {"scheduler": "localhost"}}, r"cluster\.scheduler must be '', 'serial' or an address"),
    ({"cluster": {"n_workers": -1}}, r"cluster\.n_workers must be an integer in \[0, 4096\], got -1"),
]


@pytest.mark.parametrize(("raw", "match"), BAD)
def test_bad_montecarlo_config_is_a_clear_error(raw, match):
    with pytest.raises(ConfigError, match=match):
        study_from_dict(raw)


def test_normal_draw_making_an_invalid_plant_fails_before_any_run(monkeypatch):
    # EI ~ normal(2, 1.5): about 9 % of draws are negative
    study = study_from_dict(_uncertain(EI={"distribution": "normal", "mean": 2.0, "std": 1.5}))
    study = study.replace(montecarlo=dataclasses.replace(study.montecarlo, n_samples=50),
                          cluster=dataclasses.replace(study.cluster, scheduler="serial"))

    def no_work(*a, **k):
        raise AssertionError("a run started")

    monkeypatch.setattr(mcmod, "run_task", no_work)
    with pytest.raises(ConfigError, match=r"montecarlo\.uncertain\.EI \(normal\) makes sample \d+ an invalid plant: "
                                          r"plant\.EI must be in \(0, inf\] N m\^2, got -"):
        run_montecarlo(study)


def test_normal_alpha_outside_the_disturbance_range_fails_before_any_run():
    study = study_from_dict(_uncertain(alpha={"distribution": "normal", "mean": 0.0, "std": 1.0}))
    s = draw_samples(study.montecarlo, range(100))
    with pytest.raises(ConfigError, match=r"montecarlo\.uncertain\.alpha \(normal\) draws .* outside the "
                                          r"disturbance range \[-1, 1\]"):
        check_samples(study, s)


def test_paper_config_declares_the_default_uncertainty_set():
    from design.params import load_config

    s = load_config("configs/paper.toml")
    assert s.montecarlo == MonteCarloParams()
    assert [u.name for u in s.montecarlo.uncertain] == ["alpha", "I_h", "EI", "rho", "m", "zeta"]


# --------------------------------------------------------------------------- sampling
def test_a_sample_depends_on_seed_and_index_only():
    mc = MonteCarloParams(n_samples=1000)
    full = draw_samples(mc, range(1000))
    part = draw_samples(dataclasses.replace(mc, n_samples=7), [3, 998, 5])
    for name in full.values:
        np.testing.assert_array_equal(part.values[name], full.values[name][[3, 998, 5]])
    np.testing.assert_array_equal(part.noise_seed, full.noise_seed[[3, 998, 5]])
    # removing a parameter from the set leaves the others' draws unchanged
    fewer = dataclasses.replace(mc, uncertain=tuple(u for u in mc.uncertain if u.name != "EI"))
    s2 = draw_samples(fewer, range(1000))
    assert "EI" not in s2.values
    np.testing.assert_array_equal(s2.values["m"], full.values["m"])
    # and another seed gives other draws
    other = draw_samples(dataclasses.replace(mc, seed=mc.seed + 1), range(1000))
    assert not np.array_equal(other.values["m"], full.values["m"])
    assert len(set(full.noise_seed.tolist())) == 1000


@pytest.mark.parametrize(("spec", "dist"), [
    (UncertainParam("EI", "uniform", low=1.7, high=2.3), scipy.stats.uniform(1.7, 0.6)),
    (UncertainParam("EI", "normal", mean=2.0, std=0.1), scipy.stats.norm(2.0, 0.1)),
    (UncertainParam("m", "truncnormal", mean=0.6, std=0.2, low=0.5, high=0.8),
     scipy.stats.truncnorm(-0.5, 1.0, loc=0.6, scale=0.2)),
])
def test_draws_follow_the_declared_distribution(spec, dist):
    mc = MonteCarloParams(n_samples=4000, uncertain=(spec,))
    v = draw_samples(mc, range(4000)).values[spec.name]
    assert scipy.stats.kstest(v, dist.cdf).pvalue > 1e-3  # deterministic: fixed seed
    lo, hi = spec.support
    assert v.min() >= lo and v.max() <= hi


def test_tasks_partition_the_samples():
    mc = MonteCarloParams(n_samples=10, samples_per_task=4)
    assert task_ranges(mc) == [(0, 4), (4, 8), (8, 10)]


# --------------------------------------------------------------------------- statistics
@pytest.mark.parametrize(("k", "n"), [(0, 10), (1, 10), (3, 300), (81, 300), (299, 300), (300, 300)])
def test_clopper_pearson_matches_its_definition(k, n):
    lo, hi = clopper_pearson(k, n)
    # definition: P(X >= k | lo) = 0.025 and P(X <= k | hi) = 0.025, X ~ Bin(n, p)
    if k > 0:
        assert scipy.stats.binom.sf(k - 1, n, lo) == pytest.approx(0.025, rel=1e-7)
    else:
        assert lo == 0.0
    if k < n:
        assert scipy.stats.binom.cdf(k, n, hi) == pytest.approx(0.025, rel=1e-7)
        assert scipy.stats.binom.cdf(k, n, upper_bound(k, n)) == pytest.approx(0.05, rel=1e-7)
    else:
        assert hi == 1.0 and upper_bound(k, n) == 1.0
    assert lo <= k / n <= hi


def test_clopper_pearson_closed_form_at_zero_failures():
    # k = 0: (1 - p)^n = 0.025 (two-sided) and 0.05 (one-sided)
    for n in (1, 30, 1000):
        assert clopper_pearson(0, n)[1] == pytest.approx(1 - 0.025 ** (1 / n), rel=1e-10)
        assert upper_bound(0, n) == pytest.approx(1 - 0.05 ** (1 / n), rel=1e-10)


@pytest.mark.parametrize(("k", "n", "conf"), [(-1, 10, 0.95), (11, 10, 0.95), (0, 0, 0.95), (1, 10, 1.0)])
def test_clopper_pearson_rejects_bad_counts(k, n, conf):
    with pytest.raises(ValueError, match="must be"):
        clopper_pearson(k, n, conf)


# --------------------------------------------------------------------------- one task
SMALL = Study().replace(montecarlo=MonteCarloParams(n_samples=6, samples_per_task=3, horizon_s=1.0,
                                                    record_every=1, worst_runs=2),
                        simulation=SimulationParams(metric_start_s=0.5))


def test_a_task_is_the_single_run_simulator_on_the_drawn_plant():
    df = run_task(SMALL, 2, 5)
    ctrls = mcmod.montecarlo_controllers(SMALL)
    k = len(ctrls)
    assert df["sample"].tolist() == [2] * k + [3] * k + [4] * k
    assert df.controller.tolist() == list(ctrls) * 3
    s = draw_samples(SMALL.montecarlo, [3])
    plant = dataclasses.replace(SMALL.plant, **{k: float(v[0]) for k, v in s.values.items() if k != "alpha"})
    model = build_model(plant, SMALL.disturbance, SMALL.discretisation)
    sim = dataclasses.replace(SMALL.simulation, horizon_s=1.0)
    for label, ctrl in ctrls.items():
        r = simulate(model, ctrl, s.values["alpha"], "sine", sim, noise=True, seeds=s.noise_seed)
        row = df[(df["sample"] == 3) & (df.controller == label)].iloc[0]
        assert bool(row.diverged) == bool(r.diverged[0])
        if r.diverged[0]:
            continue
        e = r.theta_ref - r.theta[0]
        assert row.mean_abs_error == pytest.approx(np.mean(np.abs(e)), rel=1e-9)
        assert row.std_error == pytest.approx(np.std(e), rel=1e-9)
        assert row.max_abs_error == pytest.approx(np.max(np.abs(e)), rel=1e-9)
        assert row.rms_torque == pytest.approx(np.sqrt(np.mean(r.tau[0] ** 2)), rel=1e-9)
        assert row.max_tip_deflection == pytest.approx(np.max(np.abs(r.tip[0])), rel=1e-9)
        assert row.EI == plant.EI and row.alpha == s.values["alpha"][0]


def test_serial_run_is_reproducible_and_ordered():
    study = SMALL.replace(cluster=dataclasses.replace(SMALL.cluster, scheduler="serial"))
    a, b = run_montecarlo(study), run_montecarlo(study)
    assert a.equals(b)
    n_ctrl = len(mcmod.montecarlo_controllers(study))
    assert a["sample"].tolist() == sorted(a["sample"].tolist()) and len(a) == 6 * n_ctrl


# --------------------------------------------------------------------------- worst case
def test_gridded_bound_covers_the_maximum_of_a_smooth_function():
    from verify.study.worstcase import gridded_bound

    x = np.linspace(0.0, 1.0, 17)
    for c in (0.3, 0.51, 0.97):
        f = -((x - c) ** 2)
        b = gridded_bound(f)
        assert b >= 0.0  # the true maximum, between grid points
        assert b <= f.max() + 0.1  # and not absurdly loose
    assert gridded_bound(np.full(5, -1.0)) == -1.0  # a constant is bounded exactly


def test_alpha_direction_verdicts_against_the_poles():
    # corrected hybrid: LMI-certified on [-1, 1] (damped link); paper hybrid on the undamped link
    # (the paper's beam): a counter-example whose poles python-control confirms
    from verify.study.worstcase import box_of, worst_direction

    study = Study()
    ctrls = mcmod.montecarlo_controllers(study)
    box = box_of(study)
    ok = worst_direction(study, ctrls["corrected/hybrid"], box, "alpha")
    assert ok["verdict"] == "certified" and ok["worst_abscissa_1_s"] < 0
    study = Study(plant=Study().plant.undamped())
    box = box_of(study)
    bad = worst_direction(study, ctrls["paper/hybrid"], box, "alpha")
    assert bad["verdict"].startswith("counter-example at alpha = ")
    a = float(bad["at"].split("=")[1])
    model = build_model(study.plant, study.disturbance, study.discretisation)
    poles = closed_loop_linear(model, ctrls["paper/hybrid"], a).poles()
    assert np.max(poles.real) >= 0 and np.max(poles.real) == pytest.approx(bad["worst_abscissa_1_s"], rel=1e-6)


def test_worst_case_box_leaving_the_valid_plants_fails_before_any_run(monkeypatch, tmp_path):
    from verify.pipeline.runner import StageContext
    from verify.pipeline.stages import montecarlo as stage_montecarlo

    study = study_from_dict(_uncertain(EI={"distribution": "normal", "mean": 2.0, "std": 0.8}))

    def no_work(*a, **k):
        raise AssertionError("a run started")

    monkeypatch.setattr(stage_montecarlo, "run_montecarlo", no_work)
    with pytest.raises(ConfigError, match=r"montecarlo\.uncertain\.EI: the worst-case box \[-0\.4, 4\.4\] \(mean \+- 3 "
                                          r"std\) reaches an invalid plant: plant\.EI must be in \(0, inf\]"):
        stage_montecarlo.run(StageContext(study=study, out=tmp_path))


def test_joint_search_improves_on_its_starting_samples():
    from verify.study.worstcase import box_of, worst_joint

    study = Study()
    ctrl = mcmod.montecarlo_controllers(study)["corrected/hybrid"]
    s = draw_samples(study.montecarlo, range(3))
    starts = [{k: float(v[j]) for k, v in s.values.items()} for j in range(3)]
    row = worst_joint(study, ctrl, box_of(study), starts)
    assert row["worst_abscissa_1_s"] >= row["worst_sampled_1_s"]
    # the reported point reproduces the reported abscissa (python-control's poles, a second method)
    point = dict(kv.split(" = ") for kv in row["at"].split(", "))
    plant = dataclasses.replace(study.plant, **{k: float(v) for k, v in point.items() if k != "alpha"})
    model = build_model(plant, study.disturbance, study.discretisation)
    poles = closed_loop_linear(model, ctrl, float(point["alpha"])).poles()
    assert np.max(poles.real) == pytest.approx(row["worst_abscissa_1_s"], rel=1e-3)


def test_scheduler_precedence_is_option_then_environment_then_config(monkeypatch):
    from design.params import ClusterParams
    from verify.study.montecarlo import SCHEDULER_ENV, resolve_scheduler

    study = Study().replace(cluster=ClusterParams(scheduler="tcp://cfg:1"))
    monkeypatch.delenv(SCHEDULER_ENV, raising=False)
    assert resolve_scheduler(study) == ("tcp://cfg:1", "config [cluster] scheduler")
    monkeypatch.setenv(SCHEDULER_ENV, "tcp://env:2")
    assert resolve_scheduler(study) == ("tcp://env:2", "$FLEXSTUDY_SCHEDULER")
    assert resolve_scheduler(study, "serial") == ("serial", "--scheduler")
    assert resolve_scheduler(study, "") == ("", "--scheduler")  # '' forces a local cluster


def test_the_compiled_simulator_is_warmed_before_a_cluster_starts(monkeypatch):
    # workers then load the cached library instead of each compiling it (issue 20)
    import design.kernels

    calls = []
    monkeypatch.setattr(design.kernels, "warm", lambda: calls.append("warm") or True)

    def no_cluster(*args, **kwargs):
        calls.append("cluster")
        raise RuntimeError("no cluster in this test")

    monkeypatch.setattr(mcmod, "_client", no_cluster)
    with pytest.raises(RuntimeError, match="no cluster"):
        run_montecarlo(SMALL, scheduler="")
    assert calls == ["warm", "cluster"]


def test_the_worst_case_search_checks_the_mesh_at_the_corners_of_its_box():
    from verify.study.worstcase import box_of, check_box_resolution

    study = Study()
    box = box_of(study)
    err = check_box_resolution(study, box)
    # the check the search skips for each plant: at every corner it is the model's own
    assert 0.0 < err <= 1e-3
    coarse = dataclasses.replace(study, discretisation=dataclasses.replace(study.discretisation, n_elements=5))
    with pytest.raises(ConfigError, match="resolves mode"):
        check_box_resolution(coarse, box)


def test_a_task_builds_the_plants_the_model_would_with_the_mesh_checked_once_for_the_box(monkeypatch):
    import design.plant as plantmod
    import verify.study.montecarlo as mcmod
    from verify.study.box import box_of, in_box

    study = Study()
    s = mcmod.draw_samples(study.montecarlo, range(40))
    mcmod._checked_box.cache_clear()
    mcmod._model.cache_clear()
    assert mcmod._checked_box(study) is not None  # the box's check, once per process
    checks = []
    real = plantmod.resolution_error
    monkeypatch.setattr(plantmod, "resolution_error", lambda *a, **k: checks.append(a) or real(*a, **k))
    got = mcmod.sample_models(study, s)
    assert checks == []  # no sample's own mesh check: the box's stands for them
    names = [n for n in s.values if n != "alpha"]
    want = [build_model(dataclasses.replace(study.plant, **{n: float(s.values[n][j]) for n in names}),
                        study.disturbance, study.discretisation) for j in range(40)]
    for g, w in zip(got, want, strict=True):  # the same model, to the bit
        assert np.array_equal(g.M, w.M) and np.array_equal(g.K, w.K) and np.array_equal(g.D, w.D)
    # the uniform box of the default study holds every sample: no per-sample mesh check
    box = box_of(study)
    assert all(in_box(box, g.plant, study.plant) for g in got)
    # a plant outside the box is not in it (it gets the model's own check)
    far = dataclasses.replace(study.plant, EI=2.0 * float(box.hi[box.names.index("EI")]))
    assert not in_box(box, far, study.plant)


def test_a_sample_outside_the_checked_box_and_a_box_that_fails_get_the_models_own_check(monkeypatch):
    import design.plant as plantmod
    import verify.study.montecarlo as mcmod
    from verify.study.box import Box, box_of, in_box

    study = Study()
    s = mcmod.draw_samples(study.montecarlo, range(40))
    wide = box_of(study)
    i = wide.names.index("EI")
    lo, hi = wide.lo.copy(), wide.hi.copy()
    lo[i], hi[i] = 1.95, 2.05  # a narrower box than the draws: some samples leave it
    narrow = Box(wide.names, lo, hi)
    mcmod._model.cache_clear()
    monkeypatch.setattr(mcmod, "_checked_box", lambda st: narrow)
    checked = []
    real = plantmod.resolution_error
    monkeypatch.setattr(plantmod, "resolution_error", lambda p, *a, **k: checked.append(p) or real(p, *a, **k))
    got = mcmod.sample_models(study, s)
    outside = [g.plant for g in got if not in_box(narrow, g.plant, study.plant)]
    assert 5 < len(outside) < 40 and checked == outside  # exactly those, in order
    # a mesh too coarse for the box: no box (every sample checked), and the first sample raises
    coarse = dataclasses.replace(study, discretisation=dataclasses.replace(study.discretisation, n_elements=5))
    monkeypatch.undo()
    mcmod._checked_box.cache_clear()
    mcmod._model.cache_clear()
    assert mcmod._checked_box(coarse) is None
    with pytest.raises(ConfigError, match="resolves mode"):
        mcmod.sample_models(coarse, s)


# --------------------------------------------------------------------------- interrupts
class _SlowToClose:
    """Stands for a Dask client or local cluster whose close joins a busy event loop (distributed's
    LoopRunner.stop waits up to 10 s, whatever timeout close is given)."""

    def __init__(self, seconds: float) -> None:
        import threading

        self.seconds, self.closed, self.workers = seconds, threading.Event(), {}

    def close(self, *args, **kwargs) -> None:
        import time

        time.sleep(self.seconds)
        self.closed.set()


def _fake_cluster(monkeypatch, seconds: float):
    import distributed

    cluster, client = _SlowToClose(seconds), _SlowToClose(seconds)
    monkeypatch.setattr(mcmod, "local_cluster", lambda n: cluster)
    monkeypatch.setattr(distributed, "Client", lambda *a, **k: client)
    return cluster, client


def test_an_interrupt_does_not_wait_for_the_local_cluster_to_close(monkeypatch):
    import time

    cluster, client = _fake_cluster(monkeypatch, 3.0)
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt), mcmod._client(Study(), "", "test"):
        raise KeyboardInterrupt
    assert time.monotonic() - t0 < 1.0  # the 2 s budget of an interrupt is not spent on closing
    # ... and both are still closed, in the background
    assert client.closed.wait(10.0) and cluster.closed.wait(10.0)


def test_without_an_interrupt_the_local_cluster_is_closed_before_the_block_returns(monkeypatch):
    cluster, client = _fake_cluster(monkeypatch, 0.2)
    with mcmod._client(Study(), "", "test"):
        pass
    assert client.closed.is_set() and cluster.closed.is_set()


def test_a_signal_another_thread_takes_during_the_cluster_start_ends_it_at_once(monkeypatch):
    # distributed's sync() waits for the cluster's start in slices of 10 s, and a process-directed
    # signal may be taken by any of Dask's threads, which does not wake the main thread's wait: the
    # start must run where the main thread polls (a 5 s start stands for it here)
    import signal
    import threading
    import time

    started = threading.Event()

    def slow_start(n):
        started.set()
        threading.Event().wait(5.0)
        return _SlowToClose(0.0)

    monkeypatch.setattr(mcmod, "local_cluster", slow_start)
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        other = threading.Thread(target=time.sleep, args=(3.0,), daemon=True)
        other.start()

        def fire():
            started.wait(5.0)
            time.sleep(0.2)
            signal.pthread_kill(other.ident, signal.SIGINT)  # taken by that thread, not the main one

        threading.Thread(target=fire, daemon=True).start()
        t0 = time.monotonic()
        with pytest.raises(KeyboardInterrupt), mcmod._client(Study(), "", "test"):
            pass
        took = time.monotonic() - t0
    finally:
        signal.signal(signal.SIGINT, old)
    assert took < 1.5, f"the interrupt took {took:.2f} s"


def test_casadi_turns_an_interrupt_during_argument_conversion_into_an_error():
    # why the controllers are built off the main thread: a KeyboardInterrupt raised while casadi's
    # SWIG layer converts an argument comes out as "Wrong number or type of arguments"
    # (NotImplementedError, a RuntimeError), which the fuzzy estimator's guard turns into a status
    import casadi as ca

    class Interrupting:
        def __array__(self, *args, **kwargs):
            raise KeyboardInterrupt

    with pytest.raises(NotImplementedError, match="Wrong number or type of arguments"):
        ca.repmat(Interrupting(), 1, 2)


def test_the_controllers_are_built_where_the_main_thread_polls_for_signals(monkeypatch):
    import pandas as pd

    called = []
    real = mcmod.interrupts.call

    def spy(fn, *args, **kwargs):
        called.append(getattr(fn, "__name__", repr(fn)))
        return real(fn, *args, **kwargs)

    def cached_controllers(study, designs):
        return {"a": None}

    def run_task(study, a, b, designs):
        return pd.DataFrame({"sample": range(a, b)})

    monkeypatch.setattr(mcmod.interrupts, "call", spy)
    monkeypatch.setattr(mcmod, "cached_controllers", cached_controllers)
    monkeypatch.setattr(mcmod, "run_task", run_task)
    study = study_from_dict({"montecarlo": {"n_samples": 4, "samples_per_task": 2}})
    out = run_montecarlo(study, scheduler="serial")
    assert called[0] == "cached_controllers" and called.count("run_task") == 2
    assert out["sample"].tolist() == [0, 1, 2, 3]
