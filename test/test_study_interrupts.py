"""Issue 21 items 1, 4-7 at the execution layer: endpoints that are not Dask (silent, HTTP, garbage, tls://) and a
scheduler without workers are one line within --scheduler-timeout-s (+2 s beyond the command's own start-up,
measured by the same command against a closed port with a 0.1 s timeout); --workers is bounded by this machine;
Ctrl-C during the local cluster's start and during store creation stops with one line and nothing left; a
damaged completion mask under --resume and a store that cannot be written are one line. Every process started
here runs in a session of its own and is killed with its group."""

from __future__ import annotations

import contextlib
import errno
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from test.dask_support import WAIT_S, DaskCluster, child_environment, log_tail, short_tail_study, start, stop

ROOT = Path(__file__).resolve().parent.parent
PAPER_SCENARIO = ROOT / "msg_config" / "paper_three_span.yaml"
TIMEOUT_S = 2.0


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> Path:
    """12 crossings of the paper scenario with a 0.2 s tail, in blocks of 4."""
    return short_tail_study(tmp_path_factory.mktemp("study"), {"healthy": {}}, [20.0, 25.0], 6, 4, seed=7)


def _command(name: str, study: Path, out: Path) -> list[str]:
    if name == "dataset":
        return ["dataset", str(study), "--out", str(out)]
    return ["campaign", str(PAPER_SCENARIO), "--speeds-m-s", "20:25:2.5", "--profiles", "2", "--out", str(out)]


def _vbi(*args) -> tuple[subprocess.CompletedProcess, float]:
    start_s = time.monotonic()
    result = subprocess.run([sys.executable, "-m", "vbi.cli", *map(str, args), "--quiet"], capture_output=True,
                            text=True, env=child_environment(), timeout=300)
    return result, time.monotonic() - start_s


def _closed_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@contextlib.contextmanager
def _endpoint(kind: str):
    """A TCP server on 127.0.0.1 that accepts and then stays silent, answers HTTP, or sends garbage; its port."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(16)
    server.settimeout(0.2)
    stopping = threading.Event()
    held = []

    def answer(connection):
        with contextlib.suppress(OSError):
            if kind == "http":
                connection.recv(65536)
                connection.sendall(b"HTTP/1.1 200 OK\r\nContent-Length: 5\r\nContent-Type: text/plain\r\n\r\nhello")
            elif kind == "garbage":
                connection.sendall(b"\x01\x00\x00\x00\x00\x00\x00\x00\x05\x00\x00\x00\x00\x00\x00\x00garbage" * 3)

    def serve():
        while not stopping.is_set():
            try:
                connection, _ = server.accept()
            except (TimeoutError, OSError):
                continue
            held.append(connection)
            threading.Thread(target=answer, args=(connection,), daemon=True).start()

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield server.getsockname()[1]
    finally:
        stopping.set()
        thread.join()
        for connection in held:
            connection.close()
        server.close()


def _one_error_line(result: subprocess.CompletedProcess) -> str:
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1 and lines[0].startswith("vbi: error: --scheduler: "), \
        (result.returncode, result.stderr)
    return lines[0]


@pytest.mark.parametrize("command", ["dataset", "campaign"])
def test_endpoints_that_are_not_dask_are_one_line_within_the_timeout(study, tmp_path, command):
    out = tmp_path / "out"

    def start_up_s() -> float:
        """The command's own time (start-up, inputs checked, exit) beside this machine's load: the same command
        against a closed port with a 0.1 s timeout."""
        baseline, elapsed_s = _vbi(*_command(command, study, out), "--scheduler",
                                   f"tcp://127.0.0.1:{_closed_port()}", "--scheduler-timeout-s", "0.1")
        assert "cannot reach the Dask scheduler" in _one_error_line(baseline)
        return elapsed_s

    expected = {"silent": "within 2 s (no answer)", "http": "does not answer as a Dask scheduler",
                "garbage": "does not answer as a Dask scheduler", "tls": "is tls:// but Dask has no TLS settings"}
    for kind, message in expected.items():
        before_s = start_up_s()
        with _endpoint("silent" if kind == "tls" else kind) as port:
            address = f"{'tls' if kind == 'tls' else 'tcp'}://127.0.0.1:{port}"
            result, elapsed_s = _vbi(*_command(command, study, out), "--scheduler", address,
                                     "--scheduler-timeout-s", TIMEOUT_S)
        line = _one_error_line(result)
        assert address in line and message in line, (kind, line)
        own_s = max(before_s, start_up_s())  # the load may change while the endpoint's run goes on
        assert elapsed_s < own_s + TIMEOUT_S + 2.0, (kind, elapsed_s, own_s)
        print(f"{command} {kind}: one line {elapsed_s - own_s:+.2f} s beyond the command's own {own_s:.2f} s")
        assert not out.exists() and not list(tmp_path.glob(".out*")), (kind, list(tmp_path.iterdir()))


def test_a_scheduler_without_workers_says_so_and_honours_the_timeout(study, tmp_path):
    with DaskCluster(tmp_path / "cluster", workers=0) as cluster:
        out = tmp_path / "out.zarr"
        result, _ = _vbi(*_command("dataset", study, out), "--scheduler", cluster.address,
                         "--scheduler-timeout-s", "1")
        assert _one_error_line(result).endswith(f"the Dask scheduler at {cluster.address} has no worker (none joined "
                                                "within 1 s); start workers (dask worker "
                                                f"{cluster.address}) or give a longer --scheduler-timeout-s")
        result, _ = _vbi(*_command("campaign", study, tmp_path / "campaign"), "--scheduler", cluster.address,
                         "--scheduler-timeout-s", "5")
        lines = result.stderr.strip().splitlines()
        assert result.returncode == 2 and len(lines) == 2, result.stderr
        assert lines[0] == (f"vbi: note: the Dask scheduler at {cluster.address} has no worker yet; waiting up to "
                            "5 s (--scheduler-timeout-s) for one")
        assert "has no worker (none joined within 5 s)" in lines[1]
        assert not out.exists() and not (tmp_path / "campaign").exists()


def _sigint_disposition() -> object:
    return signal.getsignal(signal.SIGINT)


def test_the_local_clusters_workers_ignore_sigint_and_this_process_does_not():
    """Each worker of a local cluster ignores SIGINT from its start (the preload's dask_setup): a terminal's Ctrl-C
    reaches the whole process group, and it is the command's to handle."""
    from vbi.execution import dask_client

    with dask_client(workers=2) as client:
        dispositions = client.run(_sigint_disposition)
    assert len(dispositions) == 2 and set(dispositions.values()) == {signal.SIG_IGN}, dispositions
    assert signal.getsignal(signal.SIGINT) is not signal.SIG_IGN


_SIGINT_BIT = 1 << (signal.SIGINT - 1)


def _sigint_state(pid: int) -> tuple[bool, bool] | None:
    """Whether process ``pid`` (its main thread) blocks SIGINT and whether it ignores it, from /proc; None once
    it is gone or a zombie."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    fields = dict(line.split(":", 1) for line in status.splitlines() if ":" in line)
    if fields["State"].split()[0] in ("Z", "X"):
        return None
    return bool(int(fields["SigBlk"], 16) & _SIGINT_BIT), bool(int(fields["SigIgn"], 16) & _SIGINT_BIT)


def _children(pid: int) -> set[int]:
    """The child processes of process ``pid`` (of each of its threads), from /proc."""
    children = set()
    for listing in Path(f"/proc/{pid}/task").glob("*/children"):
        with contextlib.suppress(OSError):
            children.update(map(int, listing.read_text().split()))
    return children


class _ChildrenWatch(threading.Thread):
    """Every child process of this one (the local cluster's workers, multiprocessing's resource tracker), looked
    at from the moment it exists until stopped: ``states[pid]`` is its SIGINT (blocked, ignored) at each look."""

    def __init__(self):
        super().__init__(daemon=True)
        self.stopping = threading.Event()
        self.states: dict[int, list[tuple[bool, bool]]] = {}

    def run(self):
        import os

        while not self.stopping.wait(0.002):
            for pid in _children(os.getpid()):
                if (state := _sigint_state(pid)) is not None:
                    self.states.setdefault(pid, []).append(state)


def _worker_pids(client) -> set[int]:
    import os

    return set(client.run(os.getpid, on_error="ignore").values())


def test_a_spawned_local_worker_blocks_or_ignores_sigint_from_its_start_and_this_process_takes_it():
    """A Ctrl-C reaches the whole process group at any moment, also in the second or two before a worker's
    preload ignores SIGINT (dask_setup): each worker, spawned at the cluster's start or restarted by its nanny
    after it died, is seen blocking or ignoring SIGINT at every look from its first, and some look falls in that
    gap (blocked, not yet ignored), so the mask is what covers it. This process's main thread blocks nothing."""
    import os

    from vbi.execution import dask_client

    watch = _ChildrenWatch()
    watch.start()
    try:
        with dask_client(workers=2) as client:
            assert signal.SIGINT not in signal.pthread_sigmask(signal.SIG_BLOCK, [])
            first = _worker_pids(client)
            assert len(first) == 2, first
            os.kill(min(first), signal.SIGKILL)  # its nanny starts another
            deadline = time.monotonic() + WAIT_S
            while len(now := _worker_pids(client)) < 2 or now == first:
                assert time.monotonic() < deadline, f"no worker replaced {min(first)} within {WAIT_S:g} s"
                time.sleep(0.01)
            restarted = now - first
    finally:
        watch.stopping.set()
        watch.join()
    assert signal.SIGINT not in signal.pthread_sigmask(signal.SIG_BLOCK, [])
    workers = first | restarted
    assert len(restarted) == 1 and workers <= set(watch.states), (workers, sorted(watch.states))
    unprotected = {pid: f"{sum(not any(state) for state in states)} of {len(states)} looks"
                   for pid, states in watch.states.items() if not all(map(any, states))}
    assert not unprotected, f"child processes seen neither blocking nor ignoring SIGINT: {unprotected}"
    for pid in workers:
        assert watch.states[pid][-1][1], f"worker {pid} does not ignore SIGINT once started"
    assert any(not ignored for pid in workers for _, ignored in watch.states[pid]), \
        "no look fell before a worker's preload"


@pytest.mark.parametrize("command", ["dataset", "campaign"])
def test_workers_zero_negative_and_too_many_get_the_same_bound(study, tmp_path, command):
    import os

    from vbi.execution import MAX_WORKERS_PER_CPU, check_workers, max_local_workers
    from vbi_common.errors import InputError

    bound = max_local_workers()
    assert bound <= MAX_WORKERS_PER_CPU * os.cpu_count()
    assert bound * 256 * 2**20 <= os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    messages = set()
    for workers in (0, -1, bound + 1, 10**6):
        result, _ = _vbi(*_command(command, study, tmp_path / "out"), "--workers", workers)
        assert result.returncode == 2 and "Traceback" not in result.stderr
        message = result.stderr.strip().splitlines()[-1]
        messages.add(message.replace(f"got {workers}", "got N"))
        with pytest.raises(InputError, match=f"--workers: must be 1 to {bound} on this machine"):
            check_workers(workers)
    assert len(messages) == 1 and f"--workers: must be 1 to {bound} on this machine" in messages.pop()
    assert check_workers(bound) == bound and check_workers(1) == 1
    assert not (tmp_path / "out").exists()


def _wait_for(condition, process: subprocess.Popen, log: Path, what: str):
    deadline = time.monotonic() + WAIT_S
    while not (value := condition()):
        if process.poll() is not None:
            raise AssertionError(f"vbi ended ({process.returncode}) before {what}:\n{log_tail(log)}")
        if time.monotonic() > deadline:
            raise AssertionError(f"not {what} within {WAIT_S:g} s:\n{log_tail(log)}")
        time.sleep(0.01)
    return value


def _interrupt(process: subprocess.Popen, log: Path, group: bool = True) -> tuple[int, float, list[str]]:
    """SIGINT to the whole group (as a terminal's Ctrl-C), or to the process alone: (exit status, seconds to exit,
    its output lines)."""
    import os

    sent = time.monotonic()
    (os.killpg if group else os.kill)(process.pid, signal.SIGINT)
    try:
        process.wait(timeout=WAIT_S)
    finally:
        stop(process)
    return process.returncode, time.monotonic() - sent, log.read_text(errors="replace").strip().splitlines()


def _group_gone(pid: int) -> bool:
    import os

    try:
        os.killpg(pid, 0)
    except ProcessLookupError:
        return True
    return False


def test_ctrl_c_while_the_local_cluster_starts_stops_with_one_line_and_nothing_written(study, tmp_path):
    out, log = tmp_path / "out.zarr", tmp_path / "run.log"
    process = start([sys.executable, "-m", "vbi.cli", "dataset", study, "--out", out, "--workers", "2", "--quiet"],
                    log)
    lock = tmp_path / ".out.zarr.lock"
    _wait_for(lock.exists, process, log, "the lock was taken (the cluster starts next)")
    code, elapsed_s, lines = _interrupt(process, log)
    assert code == 130 and lines == [f"vbi: interrupted before {out} was created; nothing written"], lines
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.log"]
    deadline = time.monotonic() + WAIT_S
    while not _group_gone(process.pid):  # the local workers too
        assert time.monotonic() < deadline, "processes of the interrupted run's group outlived it"
        time.sleep(0.01)
    print(f"Ctrl-C at cluster start: exit {elapsed_s:.2f} s after SIGINT")


def _workers_before_their_preload(pid: int) -> list[int]:
    """The spawned processes (the local cluster's workers) among ``pid``'s children that do not ignore SIGINT
    yet."""
    found = []
    for child in _children(pid):
        with contextlib.suppress(OSError):
            spawned = b"spawn_main" in Path(f"/proc/{child}/cmdline").read_bytes()
            if spawned and (state := _sigint_state(child)) is not None and not state[1]:
                found.append(child)
    return found


def test_ctrl_c_while_a_worker_starts_before_its_preload_stops_with_one_line(study, tmp_path):
    """The Ctrl-C of the test above, sent while a worker is spawned but its preload has not yet ignored SIGINT
    (the second or two it imports Dask): the worker keeps it blocked, and the command's line is the same
    (without the mask the worker died of it, and the command ended with a traceback, Nanny failed to start, in
    every run measured)."""
    out, log = tmp_path / "out.zarr", tmp_path / "run.log"
    process = start([sys.executable, "-m", "vbi.cli", "dataset", study, "--out", out, "--workers", "2", "--quiet"],
                    log)
    _wait_for(lambda: _workers_before_their_preload(process.pid), process, log,
              "a worker was spawned, not yet ignoring SIGINT")
    code, _, lines = _interrupt(process, log)
    assert code == 130 and lines == [f"vbi: interrupted before {out} was created; nothing written"], lines[-20:]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.log"]

def test_ctrl_c_during_store_creation_leaves_nothing_and_no_flood(tmp_path):
    scenario = yaml.safe_load(PAPER_SCENARIO.read_text())
    (tmp_path / "paper.yaml").write_text(yaml.safe_dump(scenario, sort_keys=False))
    study = tmp_path / "large.yaml"
    study.write_text(yaml.safe_dump({"scenario": "paper.yaml", "factors": {
        "state": {"healthy": {}}, "speed_m_s": [20.0, 25.0], "road_profiles": 16_000}, "chunk_crossings": 1}))
    out, log = tmp_path / "out.zarr", tmp_path / "run.log"
    process = start([sys.executable, "-m", "vbi.cli", "dataset", study, "--out", out, "--workers", "1", "--quiet"],
                    log)
    _wait_for(lambda: list(tmp_path.glob(".out.zarr.creating-*/crossing/c")), process, log,
              "the store was being created")
    code, elapsed_s, lines = _interrupt(process, log)
    assert code == 130 and lines == [f"vbi: interrupted before {out} was created; nothing written"], lines[:5]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["large.yaml", "paper.yaml", "run.log"]
    print(f"Ctrl-C during store creation: exit {elapsed_s:.2f} s after SIGINT")


@pytest.mark.parametrize("name, what", [("completed", "its completion mask"), ("error", "its crossings' errors")])
def test_a_damaged_chunk_under_resume_is_one_line(study, tmp_path, capsys, name, what):
    """A garbage chunk of ``completed`` (read to find the pending blocks) or ``error`` (read for the summary, in a
    block already complete, so never rewritten): one line naming it, exit 2."""
    import zarr

    from vbi.cli import main
    from vbi.study.schema import load_study
    from vbi.study.store import create_store

    out = tmp_path / "out.zarr"
    create_store(load_study(study), out)
    group = zarr.open_group(str(out), mode="r+")
    # the chunks of the first block written (not all fill values), complete when its error chunk is the damaged one
    group["completed"][:4] = [True, True, True, name == "error"]
    group["error"][:4] = ["", "", "", "written"]
    chunk = out / name / "c" / "0"
    assert chunk.is_file()
    chunk.write_bytes(b"\x28\xb5\x2f\xfd garbage, not a zstd frame" * 4)
    assert main(["dataset", str(study), "--out", str(out), "--resume", "--quiet", "--workers", "1"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"vbi: error: --resume: {out}: {what} ({name}) is unreadable ("), \
        lines
    assert lines[0].endswith("the store is damaged: remove it and run the study again")


def test_a_store_that_cannot_be_written_gives_a_block_write_failure(study, tmp_path, monkeypatch):
    """The class of a full disk: every OSError writing the block's arrays is the block's outcome (no traceback in
    a worker's log, no retry), and nothing is marked completed."""
    import numpy as np
    import zarr

    from vbi.study import task
    from vbi.study.schema import load_study
    from vbi.study.store import create_store

    out = tmp_path / "out.zarr"
    loaded = load_study(study)
    create_store(loaded, out)
    arrays = task._store_arrays(loaded, str(out))

    class Full:
        def __init__(self, array):
            self.array = array
            self.shape = array.shape

        def __getitem__(self, key):
            return self.array[key]

        def __setitem__(self, key, value):
            raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setitem(task._STORES, (str(out), loaded.key),
                        {name: Full(array) for name, array in arrays.items()})
    outcome = task.dataset_block(loaded, str(out), 0)
    assert outcome == task.BlockWriteFailure("No space left on device (errno 28)") and len(outcome) == 0
    assert not np.any(zarr.open_group(str(out), mode="r")["completed"][...])


def _mount_tmpfs(folder: Path, size: str) -> bool:
    folder.mkdir()
    return subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)],
                          capture_output=True).returncode == 0


def _fill(folder: Path) -> None:
    """Write a file in ``folder`` until its disk is full (the run may have filled it first: then even the file's
    creation fails, and the disk is full all the same)."""
    with contextlib.suppress(OSError), open(folder / "filler", "wb") as handle:
        while True:
            handle.write(b"\0" * 65536)
            handle.flush()


def test_a_disk_that_fills_during_the_run_is_one_line_and_no_worker_log(study, tmp_path):
    disk = tmp_path / "disk"
    if not _mount_tmpfs(disk, "8m"):
        pytest.skip("a small tmpfs cannot be mounted here (not root)")
    process = None
    try:
        out, log = disk / "out.zarr", tmp_path / "run.log"
        process = start([sys.executable, "-m", "vbi.cli", "dataset", study, "--out", out, "--workers", "1",
                         "--quiet"], log)
        _wait_for((out / "zarr.json").exists, process, log, "the store was created")
        _fill(disk)
        process.wait(timeout=WAIT_S)
        lines = log.read_text(errors="replace").strip().splitlines()
        assert process.returncode == 2 and len(lines) == 1, lines[-40:]
        assert lines[0].startswith(f"vbi: error: --out: cannot write {out}: No space left on device (errno 28)"), \
            lines
        assert lines[0].endswith("run again with --resume")
    finally:
        if process is not None:
            stop(process)
        subprocess.run(["umount", str(disk)], check=False)


def test_sigint_of_a_cluster_study_then_another_study_to_the_same_path_is_the_uninterrupted_store(tmp_path):
    """Stale writers (issue 21 item 1): Ctrl-C of a --scheduler study waits for its running tasks, which stop
    and write nothing more; the count it prints is the store's; after rm -rf, a study of other chunks and
    speeds to the same path gives the store of an uninterrupted run of it, bit for bit."""
    import shutil

    from test.dask_support import assert_stores_equal, completed_mask, run_dataset, start_dataset, wait_partly_completed

    first = short_tail_study(tmp_path, {"healthy": {}}, [20.0, 25.0], 12, 4, seed=3, name="first.yaml")
    second = short_tail_study(tmp_path, {"healthy": {}}, [22.0, 27.0, 32.0], 3, 3, seed=3, name="second.yaml")
    out, log = tmp_path / "out.zarr", tmp_path / "first.log"
    with DaskCluster(tmp_path / "cluster", workers=2) as cluster:
        process = start_dataset(first, out, "--scheduler", cluster.address, log=log)
        wait_partly_completed(out, process, log)
        code, elapsed_s, lines = _interrupt(process, log, group=False)
        mask = completed_mask(out)
        assert code == 130 and lines == [
            f"vbi: interrupted: {int(mask.sum())} of 24 crossings are in {out}; run again with --resume to finish "
            "it"], lines
        assert 0 < mask.sum() < mask.size and not (out / "vbi_run_id").exists()
        shutil.rmtree(out)
        code, output = run_dataset(second, out, "--scheduler", cluster.address, log=tmp_path / "second.log")
        assert code == 0 and "9 of 9 crossings done, 0 failed" in output and "Traceback" not in output, output
        reference = tmp_path / "reference.zarr"
        code, output = run_dataset(second, reference, "--scheduler", cluster.address,
                                   log=tmp_path / "reference.log")
        assert code == 0, output
    assert_stores_equal(out, reference)
    print(f"SIGINT of a --scheduler study: exit {elapsed_s:.2f} s after SIGINT")


def _group_size(pgid: int) -> int:
    """Processes of the process group ``pgid`` (Linux /proc)."""
    count = 0
    for stat in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError, IndexError, ValueError):
            count += int(stat.read_text().rsplit(")", 1)[1].split()[2]) == pgid
    return count


def test_ctrl_c_of_a_campaign_while_its_cluster_starts_is_one_line(tmp_path):
    out, log = tmp_path / "out", tmp_path / "run.log"
    process = start([sys.executable, "-m", "vbi.cli", *_command("campaign", Path(), out), "--profiles", "200",
                     "--workers", "2", "--quiet"], log)
    _wait_for(lambda: _group_size(process.pid) > 2, process, log, "the local cluster's processes started")
    code, elapsed_s, lines = _interrupt(process, log)
    assert code == 130 and lines == ["vbi: interrupted"], lines
    assert not out.exists()
    print(f"Ctrl-C of a campaign at cluster start: exit {elapsed_s:.2f} s after SIGINT")
