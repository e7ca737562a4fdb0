"""Running a study: its store made (or reopened to resume) and every block not complete run on the execution
layer (:mod:`vbi.execution`), Ctrl-C at any moment leaving a store that ``--resume`` finishes."""

from __future__ import annotations

import contextlib
import hashlib
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vbi.study.schema import Study
from vbi.study.size import check_store_space
from vbi.study.store import (
    check_store,
    completed_mask,
    create_store,
    end_run,
    pending_blocks,
    stored_array,
    write_run_id,
)
from vbi.study.task import BlockWriteFailure, dataset_block
from vbi_common.errors import InputError


@dataclass
class DatasetRun:
    """What :func:`run_study` did."""

    path: Path
    crossings: int
    completed: int
    failed: int
    solved: int
    skipped_blocks: int
    wall_s: float
    interrupted: bool
    errors: dict[int, str]
    #: crossings of the blocks run that are neither completed nor failed (a task that did not write; 0 normally)
    missing: int = 0

    @property
    def crossings_per_s(self) -> float:
        return self.solved / self.wall_s if self.wall_s > 0 else 0.0


def check_out(path: str | Path, resume: bool) -> Path:
    """The store path, checked before any work.

    Parameters
    ----------
    path : str or pathlib.Path
        The store folder (``--out``).
    resume : bool
        Whether an existing store is to be continued.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    InputError
        Its folder is not writable, or it exists without ``resume`` (or is not a folder).
    """
    from vbi_common.files import check_output_folder

    text = str(path)
    if not text.strip():
        raise InputError("--out: must name a store folder, got ''")
    path = Path(path)
    check_output_folder(path.parent if str(path.parent) else Path("."), "--out")
    if path.exists() and not resume:
        raise InputError(f"--out: {text} already exists; give --resume to continue it, or another path")
    if path.exists() and not path.is_dir():
        raise InputError(f"--out: {text} exists and is not a store folder")
    return path


def _create_store(study: Study, path: Path, progress: bool) -> None:
    """:func:`create_store` (its bars on a terminal with ``progress``, never without), which a Ctrl-C stops with
    nothing left behind: the writes still queued on zarr's I/O loop are cancelled and awaited (they would go on
    writing, then be destroyed pending at exit), and the ``.NAME.creating-*`` folder made is removed."""
    pattern = f".{path.name}.creating-*"
    before = set(path.parent.glob(pattern))
    try:
        create_store(study, path, progress=None if progress else False)
    except KeyboardInterrupt:
        from vbi.execution import sigint_deferred

        with sigint_deferred():  # one Ctrl-C is enough: the clean-up is bounded
            _cancel_zarr_io()
            for left in set(path.parent.glob(pattern)) - before:
                shutil.rmtree(left, ignore_errors=True)
        raise


def _cancel_zarr_io(timeout_s: float = 10.0) -> None:
    """Cancel every task on zarr's I/O event loop and wait (at most ``timeout_s``) for them to end."""
    import asyncio
    import concurrent.futures

    from zarr.core import sync

    loop = sync.loop[0]
    if loop is None or loop.is_closed() or not loop.is_running():
        return

    async def cancel_all():
        tasks = [task for task in asyncio.all_tasks() if task is not asyncio.current_task()]
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)

    concurrent.futures.wait([asyncio.run_coroutine_threadsafe(cancel_all(), loop)], timeout=timeout_s)


def _io_error(error: OSError, path: Path) -> InputError:
    reason = error.strerror or type(error).__name__
    return InputError(f"--out: cannot write {path}: {reason}{f' (errno {error.errno})' if error.errno else ''}; "
                      "make room (or fix the folder) and run again with --resume")


def _run_blocks(stack: contextlib.ExitStack, study: Study, path: Path, blocks: list[int], progress: bool,
                client) -> None:
    """Every block of ``blocks`` on ``client``'s cluster under a new run id (ended when ``stack`` closes)."""
    from vbi.execution import run_tasks

    store = str(path.resolve())
    run_id = write_run_id(path)
    stack.callback(end_run, path)
    tasks = ((study, store, block, run_id) for block in blocks)
    # the key names the study, the store and the run: two runs of one study into two stores (or one after the
    # other into one) on one cluster never share a task
    where = hashlib.sha256(store.encode()).hexdigest()[:12]
    keys = (f"vbi-dataset-{study.key}-{where}-{run_id[:12]}-block-{block}" for block in blocks)
    outcomes = stack.enter_context(contextlib.closing(run_tasks(
        dataset_block, tasks, keys, progress=progress, total=sum(len(study.block(b)) for b in blocks), size=len,
        description="dataset", unit="crossing", client=client, on_cancel=lambda: end_run(path))))
    for _, outcome in outcomes:
        if isinstance(outcome, BlockWriteFailure):
            raise InputError(f"--out: cannot write {path}: {outcome.message}; make room and run again with --resume")


def _outcome(study: Study, path: Path, blocks: list[int], interrupted: bool) -> tuple[int, dict[int, str], int]:
    """The store's completed crossings, failed ones (index -> error) and, of the blocks run, those neither."""
    if not (path / "zarr.json").exists():
        return 0, {}, 0
    store = str(path.resolve())
    mask = completed_mask(store)
    error_text = stored_array(store, "error", "its crossings' errors")
    errors = {int(i): str(error_text[i]) for i in np.flatnonzero(error_text != "")}
    missing = 0
    if not interrupted:  # every crossing of a block that ran is completed or names its error: never a gap
        ran = np.zeros(mask.size, dtype=bool)
        for block in blocks:
            span = study.block(block)
            ran[span.start:span.stop] = True
        missing = int(np.count_nonzero(ran & ~mask & (error_text == "")))
    return int(np.count_nonzero(mask)), errors, missing


@dataclass
class _Progress:
    """What a run has reached: the blocks it runs and the crossings completed before it."""

    blocks: list[int] = field(default_factory=list)
    before: int = 0


def _run(study: Study, path: Path, progress: bool, client, scheduler: str | None, workers: int | None,
         scheduler_timeout_s: float | None, reached: _Progress) -> None:
    """The store checked or made and its pending blocks run; the cluster reached before anything is written."""
    from vbi.execution import SCHEDULER_TIMEOUT_S, dask_client

    # closed before the store is read and the lock released: the tasks stopped, the cluster closed
    with contextlib.ExitStack() as stack:
        exists = path.exists()
        if exists:
            check_store(study, path)
        reached.blocks = pending_blocks(study, path) if exists else list(range(study.block_count))
        if not exists:
            check_store_space(study, path)  # before a cluster starts
        if reached.blocks and client is None:
            client = stack.enter_context(dask_client(scheduler, workers, scheduler_timeout_s or SCHEDULER_TIMEOUT_S))
        if not exists:
            _create_store(study, path, progress)
        reached.before = int(np.count_nonzero(completed_mask(str(path.resolve()))))
        if reached.blocks:
            _run_blocks(stack, study, path, reached.blocks, progress, client)


def run_study(study: Study, path: str | Path, scheduler: str | None = None, workers: int | None = None,
              resume: bool = False, progress: bool = True, client=None,
              scheduler_timeout_s: float | None = None) -> DatasetRun:
    """Create the study's store (or, with ``resume``, reopen the one the same study made; a missing one is
    created) and run every block not complete on the execution layer.

    Every run writes a new run id into the store and its tasks write only while the store names it
    (:func:`dataset_block`). Ctrl-C at any moment (cluster start, store creation, the run) returns with
    ``interrupted`` set, after the running tasks were told to stop and waited for (bounded) and before the lock is
    released; the store then holds what completed (counted from its mask), and ``resume`` finishes it.

    Parameters
    ----------
    study : Study
    path : str or pathlib.Path
        The store folder (``--out``).
    scheduler, workers : str, int, optional
        A Dask scheduler's address (``workers`` is then ignored); default a local cluster of ``workers``
        processes (default: this machine's cores).
    resume : bool
    progress : bool
        Progress bars on stderr.
    client : distributed.Client, optional
        A connected client, replacing ``scheduler`` and ``workers``.
    scheduler_timeout_s : float, optional
        How long the scheduler has to answer (default :data:`vbi.execution.SCHEDULER_TIMEOUT_S`).

    Returns
    -------
    DatasetRun

    Raises
    ------
    InputError
        A bad ``--out``, ``--scheduler`` or ``--workers``, a store of another study, or a store that cannot be
        written (a full disk), naming the option.
    """
    from vbi.execution import check_scheduler_address, check_workers, sigint_deferred
    from vbi_common.files import OutputLock

    start = time.perf_counter()
    path = check_out(path, resume)
    scheduler = None if scheduler is None else check_scheduler_address(scheduler)
    if workers is not None:
        check_workers(workers)
    reached, interrupted = _Progress(), False
    with contextlib.ExitStack() as locked:
        try:
            with sigint_deferred():  # a Ctrl-C while the lock is taken: raised once it is held, and caught here
                locked.enter_context(OutputLock(path, "--out"))
            _run(study, path, progress, client, scheduler, workers, scheduler_timeout_s, reached)
        except KeyboardInterrupt:
            interrupted = True
        except OSError as error:
            raise _io_error(error, path) from None
        completed, errors, missing = _outcome(study, path, reached.blocks, interrupted)
    solved = max(0, completed - reached.before) + len(errors)
    return DatasetRun(path, study.crossing_count, completed, len(errors), solved,
                      study.block_count - len(reached.blocks), time.perf_counter() - start, interrupted, errors,
                      missing)
