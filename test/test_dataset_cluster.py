"""`vbi dataset` on a real Dask cluster (issue 14's acceptance): a `dask scheduler` and two `dask worker`
processes on 127.0.0.1 give the store of a local run bit for bit; a worker killed mid-study leaves the store
complete and identical (Dask retries its tasks on the other); a client killed mid-study and resumed gives the
uninterrupted run's store. Every process is started here, in a session of its own, and killed with its group.

The study: the paper scenario with a 0.2 s free-vibration tail, healthy and one damaged state x 3 speeds x
12 road profiles = 72 crossings in 18 chunks of 4 (a few seconds on 2 cores)."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from test.dask_support import (
    WAIT_S,
    DaskCluster,
    assert_stores_equal,
    completed_mask,
    kill_group,
    log_tail,
    run_dataset,
    short_tail_study,
    start_dataset,
    stop,
    wait_partly_completed,
)

STATES = {"healthy": {}, "span2_loss": {"damage": [{"x_m": [33.0, 46.2], "y_m": [0.0, 10.7],
                                                    "stiffness_factor": 0.7}]}}
SPEEDS = [20.0, 25.0, 30.0]
PROFILES = 12
CROSSINGS = len(STATES) * len(SPEEDS) * PROFILES
CHUNK = 4
RUN_TIMEOUT_S = 150.0


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> Path:
    """A copy of the paper scenario with a short tail, and the study file beside it that names it."""
    return short_tail_study(tmp_path_factory.mktemp("study"), STATES, SPEEDS, PROFILES, CHUNK, seed=7)


@pytest.fixture(scope="module")
def reference(study, tmp_path_factory) -> Path:
    """The uninterrupted local run (two local worker processes)."""
    folder = tmp_path_factory.mktemp("reference")
    out = folder / "local.zarr"
    code, output = run_dataset(study, out, "--workers", "2", log=folder / "local.log", timeout_s=RUN_TIMEOUT_S)
    assert code == 0, output
    _assert_one_line(output)
    assert f"{CROSSINGS} of {CROSSINGS} crossings done, 0 failed" in output, output
    return out


def _assert_one_line(output: str) -> None:
    """A successful --quiet run prints its summary line only: no worker log, heartbeat or leaked-semaphore
    traceback (issue 21 item 7)."""
    lines = output.strip().splitlines()
    assert len(lines) == 1 and "crossings done" in lines[0], output[-3000:]


def _assert_complete(store: Path) -> None:
    import zarr

    group = zarr.open_group(str(store), mode="r")
    assert group["completed"].shape == (CROSSINGS,)
    assert bool(np.all(group["completed"][...])), np.flatnonzero(~group["completed"][...])
    assert not np.any(group["error"][...] != "")
    assert np.all(group["valid_samples"][...] > 0)


def _wait_group_gone(pid: int, timeout_s: float = WAIT_S) -> None:
    """Until no process of the group ``pid`` is left (the killed client's local workers included)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            os.killpg(pid, 0)
        except ProcessLookupError:
            return
        if time.monotonic() > deadline:
            kill_group_by_id(pid)
            raise AssertionError(f"processes of the killed client's group {pid} still ran after {timeout_s:g} s")
        time.sleep(0.05)


def kill_group_by_id(pid: int) -> None:
    try:
        os.killpg(pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def test_cluster_run_is_the_local_run_bit_for_bit(study, reference, tmp_path):
    """72 crossings on a scheduler and two worker processes: exit 0, every crossing completed, every array and
    attribute of the store the local run's (two local workers, and one)."""
    import xarray

    with DaskCluster(tmp_path / "cluster", workers=2) as cluster:
        out = tmp_path / "cluster.zarr"
        code, output = run_dataset(study, out, "--scheduler", cluster.address, log=tmp_path / "cluster.log",
                                   timeout_s=RUN_TIMEOUT_S)
        assert code == 0, output
        assert f"{CROSSINGS} of {CROSSINGS} crossings done, 0 failed" in output, output
        _assert_one_line(output)
        assert cluster.worker_count() == 2
    _assert_complete(out)
    assert_stores_equal(out, reference)
    one = tmp_path / "one_worker.zarr"
    code, output = run_dataset(study, one, "--workers", "1", log=tmp_path / "one.log", timeout_s=RUN_TIMEOUT_S)
    assert code == 0, output
    _assert_one_line(output)
    assert_stores_equal(one, reference)
    dataset = xarray.open_zarr(out)
    assert dataset.sizes["crossing"] == CROSSINGS
    assert list(dataset["state"].values) == list(STATES)
    assert sorted(set(dataset["speed_m_s"].values.tolist())) == SPEEDS


def test_killed_worker_tasks_are_retried_and_the_store_is_complete(study, reference, tmp_path):
    """SIGKILL to one worker (its nanny and worker process) once some crossings are completed: the run still
    exits 0, every crossing is completed and the store is the local run's bit for bit."""
    with DaskCluster(tmp_path / "cluster", workers=2) as cluster:
        out, log = tmp_path / "killed_worker.zarr", tmp_path / "run.log"
        process = start_dataset(study, out, "--scheduler", cluster.address, log=log)
        try:
            before = wait_partly_completed(out, process, log)
            victim = cluster.workers[0]
            kill_group(victim)
            victim.wait(timeout=WAIT_S)
            process.wait(timeout=RUN_TIMEOUT_S)
            assert process.returncode == 0, log_tail(log)
        finally:
            stop(process)
        assert 0 < np.count_nonzero(before) < CROSSINGS
        assert cluster.worker_count() == 1
        output = log.read_text(errors="replace")
        assert f"{CROSSINGS} of {CROSSINGS} crossings done, 0 failed" in output, output
    _assert_complete(out)
    assert_stores_equal(out, reference)


def _kill_client_and_resume(study, reference, tmp_path, *options):
    out, log = tmp_path / "resumed.zarr", tmp_path / "first.log"
    process = start_dataset(study, out, *options, log=log)
    try:
        wait_partly_completed(out, process, log)
        kill_group(process)
        process.wait(timeout=WAIT_S)
        _wait_group_gone(process.pid)
    finally:
        stop(process)
    assert process.returncode == -signal.SIGKILL
    interrupted = completed_mask(out)
    assert interrupted is not None and 0 < np.count_nonzero(interrupted) < CROSSINGS, interrupted
    code, output = run_dataset(study, out, *options, "--resume", log=tmp_path / "resume.log",
                               timeout_s=RUN_TIMEOUT_S)
    assert code == 0, output
    assert f"{CROSSINGS} of {CROSSINGS} crossings done, 0 failed" in output, output
    assert "already complete" in output, output
    _assert_complete(out)
    assert_stores_equal(out, reference)


def test_killed_local_client_resumes_to_the_uninterrupted_store(study, reference, tmp_path):
    """SIGKILL to `vbi dataset --workers 2` and its local cluster (its process group) mid-study, then
    `--resume`: the uninterrupted run's store bit for bit."""
    _kill_client_and_resume(study, reference, tmp_path, "--workers", "2")


def test_killed_cluster_client_resumes_to_the_uninterrupted_store(study, reference, tmp_path):
    """SIGKILL to `vbi dataset --scheduler` mid-study (the cluster keeps running), then `--resume` on the same
    cluster: the uninterrupted run's store bit for bit."""
    with DaskCluster(tmp_path / "cluster", workers=2) as cluster:
        _kill_client_and_resume(study, reference, tmp_path, "--scheduler", cluster.address)


def test_two_studies_at_once_on_one_cluster_both_complete(study, reference, tmp_path):
    """The same study to two stores at once on one cluster (two users, or a rerun beside a run): each store
    gets every crossing (a task of one run must never stand in for the other's, which writes another store)."""
    with DaskCluster(tmp_path / "cluster", workers=2) as cluster:
        runs = []
        try:
            for name in ("first", "second"):
                runs.append((tmp_path / f"{name}.zarr", tmp_path / f"{name}.log",
                             start_dataset(study, tmp_path / f"{name}.zarr", "--scheduler", cluster.address,
                                           log=tmp_path / f"{name}.log")))
            for _, _, process in runs:
                process.wait(timeout=RUN_TIMEOUT_S)
        finally:
            for _, _, process in runs:
                stop(process)
    for out, log, process in runs:
        output = log.read_text(errors="replace")
        mask = completed_mask(out)
        assert mask is not None and mask.all(), (f"{out.name}: crossings {np.flatnonzero(~mask).tolist()} not "
                                                 f"completed; exit {process.returncode}; {output}")
        assert process.returncode == 0, output
        assert_stores_equal(out, reference)
