"""Helpers of the cluster tests: a real Dask cluster (``dask scheduler`` and ``dask worker`` processes on
127.0.0.1), ``vbi dataset`` as a process of its own, the store's completion mask and a bit-for-bit comparison of
two stores. Every process started here runs in a session of its own and is killed with its whole group."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

BIN = Path(sys.executable).parent
#: Seconds any single wait of these helpers may take.
WAIT_S = 60.0
PAPER_SCENARIO = Path(__file__).resolve().parent.parent / "msg_config" / "paper_three_span.yaml"


def short_tail_study(folder: Path, states: dict, speeds: list[float], profiles: int, chunk: int, seed: int,
                     name: str = "study.yaml") -> Path:
    """A study file ``name`` in ``folder`` over a copy of the paper scenario with a 0.2 s tail (short_tail.yaml
    beside it), full factorial."""
    import yaml

    scenario = yaml.safe_load(PAPER_SCENARIO.read_text())
    scenario["crossing"]["free_vibration_tail_s"] = 0.2
    (folder / "short_tail.yaml").write_text(yaml.safe_dump(scenario, sort_keys=False))
    path = folder / name
    path.write_text(yaml.safe_dump({"scenario": "short_tail.yaml", "seed": seed, "crossings": "full_factorial",
                                    "factors": {"state": states, "speed_m_s": speeds, "road_profiles": profiles},
                                    "chunk_crossings": chunk}, sort_keys=False))
    return path


def child_environment() -> dict:
    """The environment of the test's processes: this one's, without anything ROS/DDS (none is needed) and
    without Dask settings from the user's environment (the cluster is configured by the command line)."""
    environment = {key: value for key, value in os.environ.items()
                   if not key.startswith(("ROS_", "RMW_", "FASTRTPS", "FASTDDS", "CYCLONEDDS", "DASK_"))}
    environment["PYTHONUNBUFFERED"] = "1"
    return environment


def start(argv, log: Path) -> subprocess.Popen:
    """``argv`` in a session of its own, stdout and stderr to ``log``."""
    handle = open(log, "wb")
    try:
        return subprocess.Popen([str(part) for part in argv], stdout=handle, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, env=child_environment(), start_new_session=True)
    finally:
        handle.close()


def kill_group(process: subprocess.Popen, sig: int = signal.SIGKILL) -> None:
    """``sig`` to every process of ``process``'s session (it leads its group)."""
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(process.pid, sig)


def stop(process: subprocess.Popen, grace_s: float = 10.0) -> None:
    """Terminate, wait, kill: ``process`` and every process of its group end."""
    if process.poll() is None:
        kill_group(process, signal.SIGTERM)
        try:
            process.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            pass
    kill_group(process, signal.SIGKILL)
    with contextlib.suppress(subprocess.TimeoutExpired):
        process.wait(timeout=grace_s)


def log_tail(log: Path, lines: int = 30) -> str:
    try:
        return "\n".join(log.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return ""


class DaskCluster:
    """``dask scheduler`` on 127.0.0.1 (its port chosen by the OS: ``--port 0``, the address read from its
    ``--scheduler-file``, so no other process can hold it) and ``workers`` ``dask worker`` processes (one
    process, one thread each, nanny and worker on 127.0.0.1, no dashboards)."""

    def __init__(self, folder: Path, workers: int = 2):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.scheduler_file = self.folder / "scheduler.json"
        self.scheduler: subprocess.Popen | None = None
        self.workers: list[subprocess.Popen] = []
        self.count = workers
        self.address = ""

    def __enter__(self) -> DaskCluster:
        try:
            self.start()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def start(self) -> None:
        self.scheduler = start([BIN / "dask", "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                "--scheduler-file", self.scheduler_file], self.folder / "scheduler.log")
        deadline = time.monotonic() + WAIT_S
        while not self.address:
            if self.scheduler.poll() is not None:
                raise RuntimeError(f"dask scheduler exited {self.scheduler.returncode}:\n"
                                   f"{log_tail(self.folder / 'scheduler.log')}")
            if time.monotonic() > deadline:
                raise RuntimeError(f"dask scheduler wrote no {self.scheduler_file} within {WAIT_S:g} s")
            with contextlib.suppress(OSError, ValueError):
                self.address = json.loads(self.scheduler_file.read_text())["address"]
            time.sleep(0.1)
        assert self.address.startswith("tcp://127.0.0.1:"), self.address
        for number in range(self.count):
            self.add_worker(number)
        if self.count:
            self.wait_for_workers(self.count)

    def add_worker(self, number: int) -> subprocess.Popen:
        worker = start([BIN / "dask", "worker", self.address, "--nworkers", "1", "--nthreads", "1",
                        "--host", "127.0.0.1", "--no-dashboard", "--name", f"test-worker-{number}",
                        "--death-timeout", "60"], self.folder / f"worker-{number}.log")
        self.workers.append(worker)
        return worker

    def worker_count(self, timeout_s: float = 10.0) -> int:
        from distributed import Client

        with Client(self.address, timeout=timeout_s, set_as_default=False) as client:
            return len(client.scheduler_info(n_workers=-1)["workers"])

    def wait_for_workers(self, count: int, timeout_s: float = WAIT_S) -> None:
        """Until the scheduler reports ``count`` workers (distributed.Client.wait_for_workers, bounded)."""
        from distributed import Client

        with Client(self.address, timeout=timeout_s, set_as_default=False) as client:
            client.wait_for_workers(count, timeout=timeout_s)
            assert len(client.scheduler_info(n_workers=-1)["workers"]) >= count

    def close(self) -> None:
        for worker in self.workers:
            stop(worker)
        if self.scheduler is not None:
            stop(self.scheduler)


def start_dataset(study: Path, out: Path, *options, log: Path) -> subprocess.Popen:
    """``vbi dataset STUDY --out OUT OPTIONS --quiet`` as a process of its own session."""
    return start([sys.executable, "-m", "vbi.cli", "dataset", study, "--out", out, "--quiet", *options], log)


def run_dataset(study: Path, out: Path, *options, log: Path, timeout_s: float = 120.0) -> tuple[int, str]:
    """``vbi dataset`` to its end (killed with its group after ``timeout_s``): (exit status, its output)."""
    process = start_dataset(study, out, *options, log=log)
    try:
        process.wait(timeout=timeout_s)
    finally:
        stop(process)
    return process.returncode, log.read_text(errors="replace")


def completed_mask(store: Path) -> np.ndarray | None:
    """The store's ``completed`` array, or None while it is not there (being created) or unreadable."""
    import zarr

    if not (store / "zarr.json").exists():
        return None
    try:
        return np.asarray(zarr.open_group(str(store), mode="r")["completed"][...], dtype=bool)
    except Exception:  # noqa: BLE001 (a store being renamed into place, a chunk being replaced)
        return None


def wait_partly_completed(store: Path, process: subprocess.Popen, log: Path,
                          timeout_s: float = WAIT_S) -> np.ndarray:
    """Poll the completion mask until some crossings but not all are completed; the mask. Fails should the
    process end first or the wait outlast ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        mask = completed_mask(store)
        if mask is not None and 0 < np.count_nonzero(mask) < mask.size:
            return mask
        if mask is not None and mask.all():
            raise AssertionError(f"{store}: every crossing completed before the test could interrupt the run")
        if process.poll() is not None:
            raise AssertionError(f"vbi dataset ended ({process.returncode}) before any crossing was completed:\n"
                                 f"{log_tail(log)}")
        if time.monotonic() > deadline:
            raise AssertionError(f"{store}: no crossing completed within {timeout_s:g} s:\n{log_tail(log)}")
        time.sleep(0.01)


def _attributes(node) -> dict:
    return json.loads(json.dumps(dict(node.attrs), sort_keys=True, default=str))


def assert_stores_equal(actual: Path, expected: Path, ignore_attributes=("study_file",)) -> None:
    """The two stores hold the same arrays (names, dtypes, shapes, chunks, dimension names, attributes) with
    bit-identical values (NaN equal to NaN) and the same group attributes but ``ignore_attributes``."""
    import zarr

    left, right = zarr.open_group(str(actual), mode="r"), zarr.open_group(str(expected), mode="r")
    names = sorted(left.array_keys())
    assert names == sorted(right.array_keys())
    assert sorted(left.group_keys()) == sorted(right.group_keys()) == []
    attributes = [{k: v for k, v in _attributes(g).items() if k not in ignore_attributes} for g in (left, right)]
    assert attributes[0] == attributes[1]
    for name in names:
        a, b = left[name], right[name]
        assert (a.dtype, a.shape, a.chunks) == (b.dtype, b.shape, b.chunks), name
        assert a.metadata.dimension_names == b.metadata.dimension_names, name
        assert _attributes(a) == _attributes(b), name
        x, y = a[...], b[...]
        if x.dtype.kind == "f":
            # bit for bit: the raw bytes, and NaN-aware equality for a readable message
            assert np.array_equal(x, y, equal_nan=True), f"{name}: values differ"
            assert np.array_equal(x.view(f"u{x.dtype.itemsize}"), y.view(f"u{y.dtype.itemsize}")), \
                f"{name}: not bit-identical"
        else:
            assert np.array_equal(x, y), f"{name}: values differ"
