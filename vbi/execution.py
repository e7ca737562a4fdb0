"""One execution layer for the studies: tasks on Dask distributed, on this machine or on a cluster.

:func:`run_tasks` takes a top-level (picklable) task function and an iterable of argument tuples and yields each
task's (small) result as it completes. With no scheduler it starts a :class:`distributed.LocalCluster` on
127.0.0.1 (worker processes, one thread each, no dashboard, quiet logs) and stops it at the end; with
``scheduler="tcp://HOST:PORT"`` it connects a :class:`distributed.Client` to that cluster (a scheduler that does not
answer within ``timeout_s`` is an :class:`InputError` naming it). Tasks carry deterministic keys and
``retries=2``, so the tasks of a killed worker are run again by Dask; at most a few tasks per worker thread are in
flight, so the client's memory is flat in the number of tasks. Leaving the iteration early (Ctrl-C, an error)
cancels what is pending and stops what this layer started.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import signal
import threading
from collections.abc import Callable, Iterable, Iterator

from vbi_common.errors import InputError

#: Seconds to wait for a scheduler given by address.
SCHEDULER_TIMEOUT_S = 10.0
#: Tasks in flight per worker thread.
TASKS_IN_FLIGHT_PER_THREAD = 4
#: Times Dask runs a task again after its worker died (or the task raised).
TASK_RETRIES = 2

#: The worker environment variable of Dask's nanny that the local cluster leaves unset (:func:`dask_client`).
WORKER_MALLOC_KEY = "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_"
#: Dask's statistical profiler, off in the local cluster's workers (:func:`dask_client`).
WORKER_PROFILE_KEY = "distributed.worker.profile.enabled"

_ADDRESS = re.compile(r"^(tcp|tls)://(\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.-]+):([0-9]{1,5})$")


def check_scheduler_address(address: str, option: str = "--scheduler") -> str:
    """``tcp://HOST:PORT`` (or ``tls://``; a bare ``HOST:PORT`` gets ``tcp://``), else InputError."""
    text = address.strip()
    if "://" not in text:
        text = f"tcp://{text}"
    match = _ADDRESS.match(text)
    if not match or not 0 < int(match.group(3)) < 65536:
        raise InputError(f"{option}: must look like tcp://HOST:PORT, got {address!r}")
    return text


@contextlib.contextmanager
def sigint_handler(handler):
    """SIGINT goes to ``handler`` inside the block (main thread only: elsewhere SIGINT never interrupts); with
    ``signal.SIG_IGN`` the worker processes started in it leave Ctrl-C to this process."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def _resource_tracker_stopped():
    """multiprocessing's resource tracker stopped (and reaped) at the end of the block if it was started in it
    (the local cluster's spawned workers start it): else it exits only after this process, an orphan that
    outlives the command."""
    from multiprocessing import resource_tracker

    tracker = resource_tracker._resource_tracker
    running = getattr(tracker, "_fd", None) is not None
    try:
        yield
    finally:
        if not running and getattr(tracker, "_fd", None) is not None and hasattr(tracker, "_stop"):
            with contextlib.suppress(Exception):
                tracker._stop()


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None,
                timeout_s: float = SCHEDULER_TIMEOUT_S) -> Iterator:
    """A connected :class:`distributed.Client`: to ``scheduler``, or to a local cluster of ``workers`` processes
    (default: this machine's cores) on 127.0.0.1 that is closed on exit. ``workers`` is ignored with a
    scheduler (the cluster has its own)."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        address = check_scheduler_address(scheduler)
        try:
            client = Client(address, timeout=timeout_s, set_as_default=False)
        except (OSError, TimeoutError) as error:
            reason = (str(error).strip().splitlines() or [type(error).__name__])[0]
            raise InputError(f"--scheduler: cannot reach the Dask scheduler at {address} within {timeout_s:g} s "
                             f"({reason[:200]})") from None
        try:
            yield client
        finally:
            client.close(timeout=timeout_s)
        return
    count = workers or os.cpu_count() or 1
    if count < 1:
        raise InputError(f"--workers: must be >= 1, got {count}")
    quiet = logging.getLogger("distributed")
    level = quiet.level
    quiet.setLevel(logging.ERROR)
    try:
        with _resource_tracker_stopped():  # after the cluster closed
            # Dask's nanny sets MALLOC_TRIM_THRESHOLD_=65536 in its workers, which turns glibc's dynamic mmap
            # threshold off: a crossing's arrays are then mapped and unmapped each time, 1.4x slower (measured).
            # Dask's profiler samples each worker's stack every 10 ms and keeps one call tree per second for the
            # last distributed.admin.low-level-log-length (1000) seconds: the worker's memory then grows with the
            # run's wall time for 17 minutes (measured: its trees were 80 % of a worker's growth)
            with sigint_handler(signal.SIG_IGN), dask.config.set({WORKER_MALLOC_KEY: None, WORKER_PROFILE_KEY: False}):
                cluster = LocalCluster(n_workers=count, threads_per_worker=1, processes=True, host="127.0.0.1",
                                       dashboard_address=None, silence_logs=logging.ERROR,
                                       # no dashboard; the scheduler's health routes on a free port, not 8787
                                       scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})
            try:
                client = Client(cluster, set_as_default=False)
                try:
                    yield client
                finally:
                    client.close()
            finally:
                cluster.close()
    finally:
        quiet.setLevel(level)


def run_tasks(
    function: Callable,
    tasks: Iterable[tuple],
    keys: Iterable[str],
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    total: int | None = None,
    size: Callable[[object], int] = lambda result: 1,
    description: str = "tasks",
    unit: str = "task",
    client=None,
) -> Iterator[tuple[int, object]]:
    """``function(*arguments)`` for every tuple of ``tasks`` (with the matching key of ``keys``, which must be
    unique and deterministic), on Dask: yields (task number, result) in the order the tasks complete, with a
    progress bar on stderr that advances by ``size(result)`` towards ``total``. ``client`` (a connected Client)
    is used as given; else one is made by :func:`dask_client` from ``scheduler`` and ``workers``."""
    from distributed import as_completed
    from tqdm import tqdm

    with contextlib.ExitStack() as stack:
        if client is None:
            client = stack.enter_context(dask_client(scheduler, workers))
        threads = max(1, sum(client.nthreads().values()))
        in_flight = TASKS_IN_FLIGHT_PER_THREAD * threads
        bar = stack.enter_context(tqdm(total=total, unit=unit, desc=description, disable=not progress,
                                       dynamic_ncols=True))
        numbered = iter(enumerate(zip(tasks, keys)))
        futures: dict = {}

        def submit_next() -> bool:
            item = next(numbered, None)
            if item is None:
                return False
            number, (arguments, key) = item
            future = client.submit(function, *arguments, key=key, retries=TASK_RETRIES, pure=False)
            futures[future] = number
            pending.add(future)
            return True

        pending = as_completed([], loop=client.loop)
        try:
            for _ in range(in_flight):
                if not submit_next():
                    break
            for future in pending:
                number = futures.pop(future)
                result = future.result()
                future.release()
                bar.update(size(result))
                yield number, result
                submit_next()
        finally:
            if futures:
                client.cancel(list(futures), force=True)
