"""Running a timeline (``vbi monitor``): its store made (or reopened to resume) and every record not complete run
as a task on the execution layer of ``vbi dataset`` (:mod:`vbi.execution`: a local cluster or a scheduler), the
records computed apart and in parallel (:func:`vbi.monitor.record.solve_record`); Ctrl-C at any moment leaves a
store that ``--resume`` finishes."""

from __future__ import annotations

import contextlib
import hashlib
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vbi.monitor.model import TimelineModel
from vbi.monitor.record import solve_record
from vbi.monitor.store import (
    MONITOR_SERIES,
    check_store,
    check_store_space,
    create_store,
    pending_records,
)
from vbi.monitor.timeline import Timeline
from vbi.study.series import SERIES_DTYPE
from vbi.study.store import end_run, own_store, write_error, write_run_id
from vbi.study.task import BlockWriteFailure
from vbi_common.errors import InputError

_MODELS: OrderedDict = OrderedDict()
#: Timeline models a worker keeps (each task of a run needs the same one).
_MODEL_CACHE = 2


def timeline_model(timeline: Timeline) -> TimelineModel:
    """The timeline's model, built once per process (the last :data:`_MODEL_CACHE` kept)."""
    if timeline.key in _MODELS:
        _MODELS.move_to_end(timeline.key)
        return _MODELS[timeline.key]
    model = _MODELS[timeline.key] = TimelineModel(timeline)
    while len(_MODELS) > _MODEL_CACHE:
        _MODELS.popitem(last=False)
    return model


def monitor_record(timeline: Timeline, store: str, record: int, run_id: str | None = None):
    """The task: solve record ``record`` and write its chunk of every series, its statistics, then its completion,
    each only while the store is the run's (:func:`vbi.study.store.own_store`).

    Parameters
    ----------
    timeline : vbi.monitor.timeline.Timeline
    store : str
        The store's path.
    record : int
        The record.
    run_id : str, optional
        The run this task belongs to.

    Returns
    -------
    str or BlockWriteFailure or None
        "" when written, the record's error when it failed, None if the run ended, a
        :class:`vbi.study.task.BlockWriteFailure` if the store cannot be written.
    """
    import zarr

    from vbi_common.threads import one_blas_thread

    if not own_store(store, run_id):
        return None
    error = ""
    try:
        with one_blas_thread():
            model = timeline_model(timeline)
            series = solve_record(model, record)
    except Exception as failure:  # noqa: BLE001 (recorded in the store, reported by run_monitor)
        error, series = f"{type(failure).__name__}: {write_error(failure)}"[:500], None
    group = zarr.open_group(store, mode="r+")
    written = {"record_error": np.array([error])}
    if series is not None:
        rows = slice(series.first_sample, series.first_sample + series.displacement_m.shape[0])
        for name, values in zip(MONITOR_SERIES, (series.displacement_m, series.velocity_m_s,
                                                 series.acceleration_m_s2)):
            written[name] = (rows, values.astype(SERIES_DTYPE))
        written.update(record_start_s=np.array([series.start_step * timeline.time_step_s]),
                       record_groups=np.array([series.groups]), record_iterations=np.array([series.iterations]),
                       record_completed=np.array([True]))
    try:
        for name, values in written.items():
            if not own_store(store, run_id):
                return None
            region, values = values if isinstance(values, tuple) else (slice(record, record + 1), values)
            group[name][region] = values
    except OSError as failure:
        return BlockWriteFailure(f"{failure.strerror or type(failure).__name__} (errno {failure.errno})"
                                 if failure.errno else write_error(failure))
    return error


@dataclass
class MonitorRun:
    """What :func:`run_monitor` did."""

    path: Path
    records: int
    completed: int
    errors: dict[int, str]
    wall_s: float
    interrupted: bool
    solved: int = 0
    skipped: int = 0
    solved_s: float = 0.0

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second of the records solved by this run."""
        return self.solved_s / self.wall_s if self.wall_s > 0 else 0.0


@dataclass
class _Reached:
    """What a run has reached: the records it runs and those solved so far."""

    records: list[int] = field(default_factory=list)
    solved: int = 0


def _run_records(stack: contextlib.ExitStack, timeline: Timeline, path: Path, progress: bool, client,
                 reached: _Reached) -> None:
    """Every record of ``reached.records`` on ``client``'s cluster under a new run id (ended when ``stack``
    closes), counting those solved."""
    from vbi.execution import run_tasks

    records = reached.records
    if not records:
        return
    store = str(path.resolve())
    run_id = write_run_id(path)
    stack.callback(end_run, path)
    where = hashlib.sha256(store.encode()).hexdigest()[:12]
    keys = (f"vbi-monitor-{timeline.key}-{where}-{run_id[:12]}-record-{record}" for record in records)
    outcomes = stack.enter_context(contextlib.closing(run_tasks(
        monitor_record, ((timeline, store, record, run_id) for record in records), keys, progress=progress,
        total=len(records), description="monitor", unit="record", client=client, on_cancel=lambda: end_run(path))))
    for _, outcome in outcomes:
        if isinstance(outcome, BlockWriteFailure):
            raise InputError(f"--out: cannot write {path}: {outcome.message}; make room and run again with --resume")
        reached.solved += outcome is not None


def _run(model: TimelineModel, path: Path, progress: bool, client, cluster: tuple, reached: _Reached) -> None:
    """The store checked (resumed) or sized, the cluster reached (``cluster``: scheduler, workers, timeout) before
    the store is made, and its pending records run; the cluster closed before the lock is released."""
    from vbi.execution import SCHEDULER_TIMEOUT_S, dask_client

    timeline = model.timeline
    scheduler, workers, timeout_s = cluster
    with contextlib.ExitStack() as stack:
        exists = path.exists()
        if exists:
            check_store(timeline, path)
            reached.records = pending_records(path)
        else:
            check_store_space(timeline, path)
            reached.records = list(range(timeline.record_count))
        if reached.records and client is None:
            client = stack.enter_context(dask_client(scheduler, workers, timeout_s or SCHEDULER_TIMEOUT_S))
        if not exists:
            create_store(model, path)
        _run_records(stack, timeline, path, progress, client, reached)


def _outcome(path: Path) -> tuple[int, dict[int, str]]:
    """The store's completed records and failed ones (record -> error)."""
    from vbi.study.store import stored_array

    if not (path / "zarr.json").exists():
        return 0, {}
    completed = np.asarray(stored_array(path, "record_completed", "its completion mask"), dtype=bool)
    errors = stored_array(path, "record_error", "its records' errors")
    return int(completed.sum()), {int(i): str(errors[i]) for i in np.flatnonzero(errors != "")}


def run_monitor(timeline: Timeline, path: str | Path, scheduler: str | None = None, workers: int | None = None,
                resume: bool = False, progress: bool = True, client=None,
                scheduler_timeout_s: float | None = None) -> MonitorRun:
    """Make the timeline's store (or, with ``resume``, reopen the one it made) and solve every record not complete.

    The model is built and the store's size checked against the free space before a cluster starts or anything is
    written. Every run writes a new run id into the store and its tasks write only while the store names it;
    Ctrl-C at any moment returns with ``interrupted`` set, after the running tasks were told to stop.

    Parameters
    ----------
    timeline : vbi.monitor.timeline.Timeline
    path : str or pathlib.Path
        The store folder (``--out``).
    scheduler, workers : str, int, optional
        A Dask scheduler's address, or a local cluster of ``workers`` processes (default: the cores).
    resume : bool
    progress : bool
        A bar on stderr.
    client : distributed.Client, optional
        A connected client, replacing ``scheduler`` and ``workers``.
    scheduler_timeout_s : float, optional
        The scheduler's bound to answer.

    Returns
    -------
    MonitorRun

    Raises
    ------
    InputError
        A bad ``--out``, ``--scheduler`` or ``--workers``, a store of another timeline, or one that cannot be
        written.
    ScenarioError
        A timeline that cannot be solved (its groups, its vehicles), or a store too big for the disk.
    """
    from vbi.execution import check_scheduler_address, check_workers, sigint_deferred
    from vbi.study.run import check_out
    from vbi_common.files import OutputLock

    start = time.perf_counter()
    path = check_out(path, resume)
    scheduler = None if scheduler is None else check_scheduler_address(scheduler)
    workers = None if workers is None else check_workers(workers)
    model = timeline_model(timeline)
    interrupted, reached = False, _Reached()
    with contextlib.ExitStack() as locked:
        try:
            with sigint_deferred():
                locked.enter_context(OutputLock(path, "--out"))
            _run(model, path, progress, client, (scheduler, workers, scheduler_timeout_s), reached)
        except KeyboardInterrupt:
            interrupted = True
        except OSError as error:
            raise InputError(f"--out: cannot write {path}: {error.strerror or type(error).__name__}; make room (or "
                             "fix the folder) and run again with --resume") from None
        completed, errors = _outcome(path)
    return MonitorRun(path, timeline.record_count, completed, errors, time.perf_counter() - start, interrupted,
                      reached.solved, timeline.record_count - len(reached.records),
                      solved_s=reached.solved * timeline.spec.record_s)
