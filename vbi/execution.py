"""One execution layer for the studies: tasks on Dask distributed, on this machine or on a cluster.

:func:`run_tasks` takes a top-level (picklable) task function and an iterable of argument tuples and yields each
task's (small) result as it completes. With no scheduler it starts a :class:`distributed.LocalCluster` on
127.0.0.1 (worker processes, one thread each, no dashboard, quiet logs; at most :func:`max_local_workers`) and
stops it at the end; with ``scheduler="tcp://HOST:PORT"`` it connects a :class:`distributed.Client` to that
cluster: whatever the endpoint (silent, not Dask, TLS without settings, no worker joining) the whole connection is
bounded by ``timeout_s`` and its failure is one :class:`InputError` naming it. Tasks carry deterministic keys and
``retries=2``, so the tasks of a killed worker are run again by Dask; at most a few tasks per worker thread are in
flight, so the client's memory is flat in the number of tasks. Leaving the iteration early (Ctrl-C, an error)
cancels what is pending, waits (bounded) until no worker still runs a cancelled task, and stops what this layer
started.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator

from vbi_common.errors import InputError

#: Seconds to wait for a scheduler given by address.
SCHEDULER_TIMEOUT_S = 10.0
#: Tasks in flight per worker thread.
TASKS_IN_FLIGHT_PER_THREAD = 4
#: Times Dask runs a task again after its worker died (or the task raised).
TASK_RETRIES = 2
#: Seconds without a worker on a scheduler after which a note says so (the wait goes on to the timeout).
NO_WORKER_NOTE_S = 3.0
#: Seconds that leaving :func:`run_tasks` early waits for the cancelled tasks still running on the workers.
DRAIN_TIMEOUT_S = 30.0
#: Most local worker processes per CPU of this machine.
MAX_WORKERS_PER_CPU = 4
#: A worker process before its first task, the solver imported (178-194 MiB measured, bench/README.md): what each
#: local worker is given at least, and what a dataset block's memory estimate starts from.
WORKER_BASE_BYTES = 250e6

#: The worker environment variable of Dask's nanny that the local cluster leaves unset (:func:`dask_client`): Dask
#: sets MALLOC_TRIM_THRESHOLD_=65536 in its workers, which turns glibc's dynamic mmap threshold off, and a
#: crossing's arrays are then mapped and unmapped each time, 1.4x slower (measured).
WORKER_MALLOC_KEY = "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_"
#: Dask's statistical profiler, off in the local cluster's workers (:func:`dask_client`): it samples each worker's
#: stack every 10 ms and keeps one call tree per second for the last distributed.admin.low-level-log-length (1000)
#: seconds, and the worker's memory then grows with the run's wall time for 17 minutes (measured: its trees were
#: 80 % of a worker's growth).
WORKER_PROFILE_KEY = "distributed.worker.profile.enabled"
#: The modules a Dask worker imports as it starts, calling their ``dask_setup(worker)`` (Dask's worker preload):
#: the local cluster's workers preload this module (:func:`dask_setup`).
WORKER_PRELOAD_KEY = "distributed.worker.preload"

_ADDRESS = re.compile(r"^(tcp|tls)://(\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.-]+):([0-9]{1,5})$")


def check_scheduler_address(address: str, option: str = "--scheduler") -> str:
    """A scheduler's address checked.

    Parameters
    ----------
    address : str
        ``tcp://HOST:PORT`` or ``tls://HOST:PORT``; a bare ``HOST:PORT`` gets ``tcp://``.
    option : str
        The option named in the message.

    Returns
    -------
    str
        The address with its scheme.

    Raises
    ------
    InputError
        It does not look like ``tcp://HOST:PORT`` (a port 1 to 65535).
    """
    text = address.strip()
    if "://" not in text:
        text = f"tcp://{text}"
    match = _ADDRESS.match(text)
    if not match or not 0 < int(match.group(3)) < 65536:
        raise InputError(f"{option}: must look like tcp://HOST:PORT, got {address!r}")
    return text


def max_local_workers() -> int:
    """Most worker processes of a local cluster on this machine: :data:`MAX_WORKERS_PER_CPU` per CPU, and no
    more than its memory holds at :data:`WORKER_BASE_BYTES` each."""
    memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    return max(1, min(MAX_WORKERS_PER_CPU * (os.cpu_count() or 1), int(memory // WORKER_BASE_BYTES)))


def check_workers(workers: int, option: str = "--workers") -> int:
    """A local cluster's worker count checked.

    Parameters
    ----------
    workers : int
    option : str
        The option named in the message.

    Returns
    -------
    int
        ``workers``.

    Raises
    ------
    InputError
        It is not an integer from 1 to :func:`max_local_workers`, naming ``option`` and the bound.
    """
    bound = max_local_workers()
    if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= bound:
        raise InputError(f"{option}: must be 1 to {bound} on this machine ({MAX_WORKERS_PER_CPU} per CPU of its "
                         f"{os.cpu_count() or 1}, {WORKER_BASE_BYTES / 1e6:.0f} MB of memory each), got {workers}")
    return workers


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
def _sigint_blocked_for_spawned_processes():
    """SIGINT blocked in this thread inside the block: the signal mask is inherited by the threads it starts and
    through fork and exec, so the local cluster's event-loop thread, which spawns the workers and respawns a dead
    one, gives each worker SIGINT blocked from its first instruction, until its preload ignores it
    (:func:`dask_setup`, which also discards one pending). A SIGINT meanwhile reaches this process when the block
    ends (the mask is restored). multiprocessing's resource tracker is started first: starting it unblocks SIGINT
    in the thread that does (``resource_tracker.ensure_running``), else the thread spawning the first worker."""
    from multiprocessing import resource_tracker

    resource_tracker.ensure_running()
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def dask_setup(worker) -> None:
    """Dask's preload hook, run by each worker of a local cluster as it starts (:data:`WORKER_PRELOAD_KEY`): the
    worker ignores SIGINT (blocked until then: :func:`_sigint_blocked_for_spawned_processes`), since a Ctrl-C at
    the terminal reaches the whole process group and it is the command's to handle (it cancels the tasks, waits
    for them and stops the cluster).

    Parameters
    ----------
    worker : distributed.Worker
        The worker starting (unused: the hook acts on its process).
    """
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextlib.contextmanager
def sigint_deferred():
    """A Ctrl-C inside the block raises KeyboardInterrupt when the block ends, so the block runs whole (main
    thread only). The workers a local cluster spawns block SIGINT from their start, then ignore it
    (:func:`_sigint_blocked_for_spawned_processes`, :func:`dask_setup`)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received = []
    with sigint_handler(lambda signum, frame: received.append(signum)):
        yield
    if received:
        raise KeyboardInterrupt


def _first_line(error: BaseException) -> str:
    return ((str(error).strip().splitlines() or [""])[0] or type(error).__name__)[:200]


async def _identity(address: str, timeout_s: float) -> object:
    """The reply of the endpoint at ``address`` to Dask's ``identity`` request."""
    from distributed.comm import connect
    from distributed.security import Security

    comm = await connect(address, timeout=timeout_s, **Security().get_connection_args("client"))
    try:
        await comm.write({"op": "identity"})
        return await comm.read()
    finally:
        comm.abort()


def _scheduler_identity(address: str, timeout_s: float) -> dict:
    """The identity of the Dask scheduler at ``address``, within ``timeout_s`` whatever the endpoint does (an
    endpoint that accepts and stays silent, answers HTTP or garbage, or a ``tls://`` one without Dask's TLS
    settings); else InputError naming it."""
    import asyncio

    try:
        reply = asyncio.run(asyncio.wait_for(_identity(address, timeout_s), timeout_s))
    except TimeoutError:
        raise InputError(f"--scheduler: cannot reach the Dask scheduler at {address} within {timeout_s:g} s (no "
                         "answer)") from None
    except OSError as error:
        raise InputError(f"--scheduler: cannot reach the Dask scheduler at {address} within {timeout_s:g} s "
                         f"({_first_line(error)})") from None
    except TypeError as error:
        if address.startswith("tls://") and "ssl" in str(error).lower():
            raise InputError(f"--scheduler: {address} is tls:// but Dask has no TLS settings (set "
                             "distributed.comm.tls.ca-file, .client.cert and .client.key)") from None
        raise InputError(f"--scheduler: {address} does not answer as a Dask scheduler ({type(error).__name__}: "
                         f"{_first_line(error)})") from None
    except Exception as error:  # noqa: BLE001 (whatever a non-Dask answer makes Dask's protocol raise)
        raise InputError(f"--scheduler: {address} does not answer as a Dask scheduler ({type(error).__name__}: "
                         f"{_first_line(error)})") from None
    if not isinstance(reply, dict) or reply.get("type") != "Scheduler":
        raise InputError(f"--scheduler: {address} answers but is not a Dask scheduler (its identity: "
                         f"{str(reply)[:100]!r})")
    return reply


def _wait_for_a_worker(client, address: str, deadline: float, timeout_s: float) -> None:
    """Until the cluster has a worker, bounded by ``deadline``: a note on stderr after :data:`NO_WORKER_NOTE_S`,
    InputError at the deadline."""
    if client.nthreads():
        return
    noted = False
    while True:
        remaining = deadline - time.monotonic()
        wait_s = remaining if noted else min(remaining, NO_WORKER_NOTE_S)
        try:
            client.wait_for_workers(1, timeout=max(0.01, wait_s))
            return
        except TimeoutError:
            if time.monotonic() >= deadline - 0.01:
                raise InputError(f"--scheduler: the Dask scheduler at {address} has no worker (none joined within "
                                 f"{timeout_s:g} s); start workers (dask worker {address}) or give a longer "
                                 "--scheduler-timeout-s") from None
            if not noted:
                print(f"vbi: note: the Dask scheduler at {address} has no worker yet; waiting up to "
                      f"{timeout_s:g} s (--scheduler-timeout-s) for one", file=sys.stderr, flush=True)
                noted = True


def _scheduler_client(address: str, timeout_s: float):
    """A Client connected to the scheduler at ``address`` that has a worker, all within ``timeout_s``."""
    from distributed import Client

    deadline = time.monotonic() + timeout_s
    _scheduler_identity(address, timeout_s)
    try:
        client = Client(address, timeout=max(0.1, deadline - time.monotonic()), set_as_default=False)
    except Exception as error:  # noqa: BLE001 (the scheduler went away or stalled after its identity)
        raise InputError(f"--scheduler: cannot connect to the Dask scheduler at {address} within {timeout_s:g} s "
                         f"({type(error).__name__}: {_first_line(error)})") from None
    try:
        _wait_for_a_worker(client, address, deadline, timeout_s)
    except BaseException:
        client.close(timeout=timeout_s)
        raise
    return client


@contextlib.contextmanager
def _resource_tracker_stopped():
    """multiprocessing's resource tracker stopped (and reaped) at the end of the block if it was started in it
    (the local cluster's spawned workers start it): else it exits only after this process, an orphan that
    outlives the command. The semaphores of the cluster's queues are released first (collected): a tracker stopped
    while they are still registered prints a leaked-semaphore warning."""
    import gc
    from multiprocessing import resource_tracker

    tracker = resource_tracker._resource_tracker
    running = getattr(tracker, "_fd", None) is not None
    try:
        yield
    finally:
        if not running and getattr(tracker, "_fd", None) is not None and hasattr(tracker, "_stop"):
            gc.collect()
            with contextlib.suppress(Exception):
                tracker._stop()


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None,
                timeout_s: float = SCHEDULER_TIMEOUT_S) -> Iterator:
    """A connected :class:`distributed.Client`, closed on exit with the local cluster it started.

    Parameters
    ----------
    scheduler : str, optional
        A Dask scheduler's address; without it a local cluster on 127.0.0.1 whose workers block SIGINT from their
        start, then ignore it (:func:`_sigint_blocked_for_spawned_processes`, :func:`dask_setup`).
    workers : int, optional
        The local cluster's worker processes (default: this machine's cores); ignored with a scheduler.
    timeout_s : float
        The bound of the whole connection to a scheduler.

    Yields
    ------
    distributed.Client

    Raises
    ------
    InputError
        The scheduler cannot be reached, is not a Dask scheduler, or has no worker within ``timeout_s``.
    """
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        client = _scheduler_client(check_scheduler_address(scheduler), timeout_s)
        try:
            yield client
        finally:
            client.close(timeout=timeout_s)
        return
    count = check_workers(min(os.cpu_count() or 1, max_local_workers()) if workers is None else workers)
    quiet = logging.getLogger("distributed")
    level = quiet.level
    quiet.setLevel(logging.ERROR)
    try:
        with _resource_tracker_stopped():  # after the cluster closed
            # a Ctrl-C while the cluster starts stops the command once it is up. The workers log nothing below
            # CRITICAL: a task's error reaches the client, and a heartbeat to a scheduler closing first is no error
            cluster = None
            try:
                with sigint_deferred(), _sigint_blocked_for_spawned_processes(), dask.config.set(
                        {WORKER_MALLOC_KEY: None, WORKER_PROFILE_KEY: False, WORKER_PRELOAD_KEY: [__name__]}):
                    cluster = LocalCluster(n_workers=count, threads_per_worker=1, processes=True, host="127.0.0.1",
                                           dashboard_address=None, silence_logs=logging.CRITICAL,
                                           # no dashboard; the scheduler's health routes on a free port, not 8787
                                           scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})
                client = Client(cluster, set_as_default=False)
                try:
                    yield client
                finally:
                    client.close()
            finally:
                if cluster is not None:
                    cluster.close()
    finally:
        quiet.setLevel(level)


def run_tasks(function: Callable, tasks: Iterable[tuple], keys: Iterable[str], scheduler: str | None = None,
              workers: int | None = None, progress: bool = True, total: int | None = None,
              size: Callable[[object], int] = lambda result: 1, description: str = "tasks", unit: str = "task",
              client=None, on_cancel: Callable[[], None] | None = None) -> Iterator[tuple[int, object]]:
    """``function(*arguments)`` for every tuple of ``tasks`` on Dask, yielded as the tasks complete.

    At most :data:`TASKS_IN_FLIGHT_PER_THREAD` tasks per worker thread are in flight, each with the matching key
    of ``keys`` and :data:`TASK_RETRIES` retries. Left early, the tasks not done are cancelled, ``on_cancel()`` is
    called (e.g. to tell the running ones to stop) and the workers are waited for (:func:`wait_cancelled`) until
    none runs them.

    Parameters
    ----------
    function : callable
        A top-level (picklable) function.
    tasks : iterable of tuple
        Its arguments, task by task.
    keys : iterable of str
        The tasks' keys: unique and deterministic.
    scheduler, workers
        The cluster (:func:`dask_client`), unless ``client`` (a connected Client) is given.
    progress : bool
        A progress bar on stderr that advances by ``size(result)`` towards ``total`` (``unit``, ``description``).
    total, size, description, unit, client, on_cancel
        See above.

    Yields
    ------
    tuple of (int, object)
        The task's number and its result, in the order the tasks complete.
    """
    from tqdm import tqdm

    with contextlib.ExitStack() as stack:
        if client is None:
            client = stack.enter_context(dask_client(scheduler, workers))
        in_flight = TASKS_IN_FLIGHT_PER_THREAD * max(1, sum(client.nthreads().values()))
        bar = stack.enter_context(tqdm(total=total, unit=unit, desc=description, disable=not progress,
                                       dynamic_ncols=True))
        submitted = _Submitted(client, function, iter(enumerate(zip(tasks, keys))))
        try:
            for _ in range(in_flight):
                if not submitted.next():
                    break
            for future in submitted.pending:
                number = submitted.futures.pop(future)
                result = future.result()
                future.release()
                bar.update(size(result))
                yield number, result
                submitted.next()
        finally:
            if submitted.futures:
                keys_left = [future.key for future in submitted.futures]
                with sigint_deferred():  # one Ctrl-C is enough: the wait is bounded
                    client.cancel(list(submitted.futures), force=True)
                    if on_cancel is not None:
                        on_cancel()
                    wait_cancelled(client, keys_left)


class _Submitted:
    """The tasks of :func:`run_tasks` submitted so far: their futures (to their task numbers), completing into
    ``pending``."""

    def __init__(self, client, function: Callable, numbered: Iterator):
        from distributed import as_completed

        self.client, self.function, self.numbered = client, function, numbered
        self.futures: dict = {}
        self.pending = as_completed([], loop=client.loop)

    def next(self) -> bool:
        """Submit the next task; whether there was one."""
        item = next(self.numbered, None)
        if item is None:
            return False
        number, (arguments, key) = item
        future = self.client.submit(self.function, *arguments, key=key, retries=TASK_RETRIES, pure=False)
        self.futures[future] = number
        self.pending.add(future)
        return True


def _executing(keys: list[str], dask_worker=None) -> list[str]:
    """The ``keys`` this worker is executing (cancelled ones too: a cancelled task runs to its end)."""
    wanted = set(keys)
    return [state.key for state in (*dask_worker.state.executing, *dask_worker.state.long_running)
            if state.key in wanted]


def wait_cancelled(client, keys: list[str], timeout_s: float = DRAIN_TIMEOUT_S) -> bool:
    """Wait until no worker of ``client``'s cluster executes a task of ``keys`` (Dask cannot stop a running task:
    cancelled, it runs to its end).

    Parameters
    ----------
    client : distributed.Client
    keys : list of str
    timeout_s : float
        The longest wait.

    Returns
    -------
    bool
        Whether none does.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            running = client.run(_executing, list(keys), on_error="ignore")
        except Exception:  # noqa: BLE001 (a cluster that went away runs nothing)
            return True
        if not any(running.values()):
            return True
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
