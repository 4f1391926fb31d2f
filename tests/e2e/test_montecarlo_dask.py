"""The Monte Carlo table is the same serially and on any Dask cluster (issue 11).

Reference: the serial run in this process. Compared byte for byte as the
canonical CSV the stage writes. Clusters: a LocalCluster of 1 and of 2 worker
processes; a scheduler and two workers started as subprocesses on 127.0.0.1
(``dask scheduler`` / ``dask worker``), once undisturbed and once with a worker
killed while it runs a task. Kept small (a handful of 1 s runs).
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from design.params import ClusterParams, MonteCarloParams, Study
from verify.common.io import canonical_csv
from verify.study.montecarlo import SCHEDULER_ENV, SchedulerError, run_montecarlo

DASK = Path(sys.executable).with_name("dask")
STUDY = Study().replace(
    montecarlo=MonteCarloParams(n_samples=8, samples_per_task=2, horizon_s=1.0, worst_runs=1),
    cluster=ClusterParams(scheduler="serial"),
)


@pytest.fixture(scope="module")
def serial() -> bytes:
    return canonical_csv(run_montecarlo(STUDY))


def _with_cluster(scheduler: str = "", n_workers: int = 0) -> Study:
    return STUDY.replace(cluster=ClusterParams(scheduler=scheduler, n_workers=n_workers, connect_timeout_s=10))


@pytest.mark.parametrize("n_workers", [1, 2])
def test_local_cluster_gives_the_serial_table(serial, n_workers):
    got = run_montecarlo(_with_cluster("", n_workers))
    assert canonical_csv(got) == serial


def _env() -> dict[str, str]:
    return {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}


@pytest.fixture(scope="module")
def subprocess_cluster(tmp_path_factory):
    """A scheduler on a free port of 127.0.0.1 and two single-thread workers, as processes.

    Shared by the two tests below; the one that kills a worker runs last.
    """
    sfile = tmp_path_factory.mktemp("dask") / "scheduler.json"
    procs = [subprocess.Popen([str(DASK), "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard", "--scheduler-file", str(sfile)],
                              env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        t0 = time.monotonic()
        while not (sfile.exists() and sfile.stat().st_size):
            if time.monotonic() - t0 > 30 or procs[0].poll() is not None:
                pytest.fail("dask scheduler did not start")
            time.sleep(0.1)
        address = json.loads(sfile.read_text())["address"]
        workers = [subprocess.Popen([str(DASK), "worker", address, "--nthreads", "1", "--no-nanny",
                                     "--no-dashboard", "--host", "127.0.0.1"],
                                    env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                   for _ in range(2)]
        procs += workers
        from distributed import Client

        with Client(address, timeout="20s") as c:
            c.wait_for_workers(2, timeout=60)
        yield address, workers
    finally:  # these processes were started here: end them by their handles
        for p in reversed(procs):
            if p.poll() is None:
                p.kill()
            p.wait(timeout=10)


def test_subprocess_scheduler_and_two_workers_give_the_serial_table(serial, subprocess_cluster):
    address, _ = subprocess_cluster
    got = run_montecarlo(_with_cluster("serial"), scheduler=address)  # --scheduler wins over the config
    assert canonical_csv(got) == serial


def test_a_worker_killed_mid_run_is_retried_and_the_table_is_unchanged(serial, subprocess_cluster):
    address, workers = subprocess_cluster
    killed = {}

    def kill_one_busy_worker(client, futures):
        pids = client.run(os.getpid)  # {worker address: pid}
        t0 = time.monotonic()
        while time.monotonic() - t0 < 30:
            busy = [a for a, keys in client.processing().items() if keys]
            if busy:
                killed["address"], killed["tasks"] = busy[0], list(client.processing()[busy[0]])
                os.kill(pids[busy[0]], signal.SIGKILL)
                return
            time.sleep(0.01)

    got = run_montecarlo(_with_cluster(""), scheduler=address, on_submitted=kill_one_busy_worker)
    assert killed.get("tasks"), "no worker was busy: nothing was killed"
    assert sum(w.poll() is not None for w in workers) == 1  # one worker is dead, the other did the rest
    assert canonical_csv(got) == serial


def test_unreachable_scheduler_is_a_clear_error_within_seconds(monkeypatch):
    study = STUDY.replace(cluster=ClusterParams(scheduler="tcp://127.0.0.1:9", connect_timeout_s=2.0))
    t0 = time.monotonic()
    with pytest.raises(SchedulerError, match=r"cannot reach the Dask scheduler 'tcp://127\.0\.0\.1:9' \(from config "
                                             r"\[cluster\] scheduler\) within 2 s"):
        run_montecarlo(study)
    assert time.monotonic() - t0 < 8
    monkeypatch.setenv(SCHEDULER_ENV, "tcp://127.0.0.1:9")
    with pytest.raises(SchedulerError, match=r"\(from \$FLEXSTUDY_SCHEDULER\)"):
        run_montecarlo(STUDY.replace(cluster=dataclasses.replace(study.cluster, scheduler="")))


def test_cli_reports_an_unreachable_scheduler_with_exit_code_2(tmp_path, capsys):
    from verify.__main__ import main

    cfg = tmp_path / "mc.toml"
    cfg.write_text("[montecarlo]\nn_samples = 2\nhorizon_s = 0.5\n[cluster]\nconnect_timeout_s = 2.0\n")
    assert main(["run", "montecarlo", "--config", str(cfg), "--out", str(tmp_path / "o"),
                 "--scheduler", "tcp://127.0.0.1:9"]) == 2
    err = capsys.readouterr().err
    assert "error: cannot reach the Dask scheduler 'tcp://127.0.0.1:9' (from --scheduler)" in err
