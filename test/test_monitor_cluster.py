"""``vbi monitor`` on the execution layer (issue 24): on a Dask cluster at ``--scheduler`` it writes the store the
local cluster writes; Ctrl-C keeps the records completed (exit 130, a valid store), and ``--resume`` finishes it
to the uninterrupted store."""

from __future__ import annotations

import signal
import subprocess
import time

import numpy as np
import pytest

from test.dask_support import BIN, WAIT_S, DaskCluster, child_environment, log_tail, start, stop
from test.test_monitor import AMBIENT, FLOW, write_timeline

SERIES = ("displacement", "velocity", "acceleration")


@pytest.fixture(scope="module")
def timeline(tmp_path_factory):
    folder = tmp_path_factory.mktemp("monitor_cluster")
    return write_timeline(folder, duration_s=120.0, record_s=10.0, traffic_flow=[FLOW], ambient=AMBIENT)


@pytest.fixture(scope="module")
def reference(timeline, tmp_path_factory):
    """The store of an uninterrupted run on a local cluster of two workers."""
    out = tmp_path_factory.mktemp("reference") / "t.zarr"
    completed = subprocess.run([BIN / "vbi", "monitor", timeline, "--out", out, "--workers", "2", "--quiet"],
                               capture_output=True, text=True, env=child_environment(), timeout=600)
    assert completed.returncode == 0, completed.stderr
    return read(out)


def read(path) -> dict[str, np.ndarray]:
    import zarr

    group = zarr.open_group(str(path), mode="r")
    return {name: group[name][...] for name in (*SERIES, "record_completed")}


def assert_same_store(mine: dict, theirs: dict) -> None:
    """Every record completed and every series equal to the float32 store's rounding."""
    assert mine["record_completed"].all()
    for name in SERIES:
        assert np.isfinite(mine[name]).all()
        assert np.abs(mine[name] - theirs[name]).max() <= 1e-6 * np.abs(theirs[name]).max(), name


def test_a_run_on_a_scheduler_writes_the_local_clusters_store(timeline, reference, tmp_path):
    with DaskCluster(tmp_path / "cluster", workers=2) as cluster:
        out = tmp_path / "t.zarr"
        completed = subprocess.run([BIN / "vbi", "monitor", timeline, "--out", out, "--scheduler", cluster.address,
                                    "--quiet"], capture_output=True, text=True, env=child_environment(), timeout=600)
        assert completed.returncode == 0, completed.stderr
        assert "12 of 12 records done" in completed.stdout
    assert_same_store(read(out), reference)


def test_ctrl_c_keeps_the_records_completed_and_resume_finishes_them(timeline, reference, tmp_path):
    import zarr

    out, log = tmp_path / "t.zarr", tmp_path / "monitor.log"
    process = start([BIN / "vbi", "monitor", timeline, "--out", out, "--workers", "2", "--quiet"], log)
    try:
        deadline = time.monotonic() + 10 * WAIT_S
        while True:  # until a record is completed: then interrupt the run in the middle
            assert process.poll() is None, log_tail(log)
            assert time.monotonic() < deadline, log_tail(log)
            if (out / "zarr.json").exists() and zarr.open_group(str(out), mode="r")["record_completed"][...].any():
                break
            time.sleep(0.1)
        process.send_signal(signal.SIGINT)
        assert process.wait(timeout=WAIT_S) == 130, log_tail(log)
    finally:
        stop(process)
    assert "run again with --resume" in log.read_text()
    kept = read(out)
    assert 0 < kept["record_completed"].sum() < 12
    for record in np.flatnonzero(kept["record_completed"]):  # what it kept is right
        rows = slice(record * 2000, (record + 1) * 2000)  # 10 s at 200 Hz
        assert np.abs(kept["acceleration"][rows] - reference["acceleration"][rows]).max() <= \
            1e-6 * np.abs(reference["acceleration"]).max()
    resumed = subprocess.run([BIN / "vbi", "monitor", timeline, "--out", out, "--workers", "2", "--quiet",
                              "--resume"], capture_output=True, text=True, env=child_environment(), timeout=600)
    assert resumed.returncode == 0, resumed.stderr
    assert "already complete" in resumed.stdout
    assert_same_store(read(out), reference)
