"""What a study takes, estimated before any work (as :mod:`vbi.preflight` does for one crossing): a block's memory
against a worker's share of this machine, and its store against the free space of the store's folder.

A block (``chunk_crossings`` crossings, one task) holds its time series, crossings x samples x channels of
:data:`vbi.study.series.SERIES_DTYPE` (samples: the store's, those of the slowest crossing), while it solves its
crossings one at a time with the solver's working set of one crossing at the slowest speed
(:func:`vbi.preflight.crossing_size`). The store holds each crossing's own samples of every channel (the NaN
padding after them the codec all but removes) and its labels.
"""

from __future__ import annotations

import math
import os
import shutil
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from vbi.execution import WORKER_BASE_BYTES
from vbi.study.series import BLOCK_ARRAYS, SERIES, SERIES_DTYPE
from vbi_common.errors import ScenarioError

if TYPE_CHECKING:
    from vbi.study.schema import Study

#: Most blocks (tasks, and chunks of each array a block writes) of a study: a run reads the completion mask, one
#: file per block, before it starts (about 0.3 ms a chunk, measured with zarr 3.1).
MAX_BLOCKS = 2**15
#: Crossings per block of a study that does not give ``chunk_crossings``: this, or more to stay within MAX_BLOCKS.
DEFAULT_CHUNK_CROSSINGS = 8
#: A block's time series arrays and a copy of each as Zarr encodes it (the peak measured 1.4 times the arrays, at
#: 32 crossings at 2 m/s and at 1,024 at 20 m/s).
BLOCK_ARRAY_COPIES = 2.0
#: A block may use this fraction of the machine's memory per core (a Dask worker of one thread is given the memory
#: per core, and Dask pauses it at 80 % of that: distributed.worker.memory.pause).
WORKER_MEMORY_FRACTION = 0.8
#: On disk per crossing besides its time series (labels, completion, error), at most.
LABEL_BYTES_PER_CROSSING = 128
#: The least a file takes on disk (a block of the file system): each chunk a block writes is one file.
FILE_BYTES = 4096
#: The store's files besides the blocks' (coordinates, ground truth, labels and the metadata of every array): 93 in
#: a store of one state.
STORE_BASE_FILES = 128


def worker_memory_bytes() -> float:
    """What one block may use: :data:`WORKER_MEMORY_FRACTION` of this machine's memory per core."""
    physical = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    return WORKER_MEMORY_FRACTION * physical / (os.cpu_count() or 1)


def free_bytes(folder: Path) -> int:
    """The space free for this user in ``folder``'s file system."""
    return shutil.disk_usage(folder).free


@dataclass(frozen=True)
class StudySize:
    """A study's sizes (:func:`study_size`)."""

    slowest_m_s: float
    #: the store's samples (the slowest, longest crossing's window at the sensor rate) and channels per sample
    samples: int
    channels: int
    #: bytes of one sample of every channel
    sample_bytes: int
    #: one crossing's solver working set at the slowest speed (the largest of its bridges and vehicles)
    crossing_bytes: float
    #: crossings of the largest block and its peak memory on a worker
    block_crossings: int
    block_bytes: float
    #: the store on disk, at most: every crossing's own samples of every channel and its labels, the files, and
    #: each (state, temperature) bridge's modes (frequency, damping, kind, shape at every point)
    store_bytes: float

    def block_bytes_for(self, crossings: int) -> float:
        """A worker's peak with a block of ``crossings``: itself, one crossing's working set, the block's arrays."""
        return WORKER_BASE_BYTES + self.crossing_bytes + \
            BLOCK_ARRAY_COPIES * crossings * self.samples * self.sample_bytes


def study_size(study: Study) -> StudySize:
    """The sizes of a study from its crossing scenarios and speeds alone (no model is built).

    Parameters
    ----------
    study : Study

    Returns
    -------
    StudySize
    """
    from vbi.measurement import sensor_sample_count
    from vbi.preflight import crossing_size
    from vbi_common.crossing import crossing_step_count
    from vehicle_sim.models import vehicle_from_config

    speeds = np.asarray(study.speeds_m_s, dtype=float)
    slowest = float(speeds.min())
    longest, crossing_bytes, vehicles, modes = None, 0.0, [], 0
    for key in study.model_keys():
        scenario = study.crossing_scenario(key)
        vehicle = vehicle_from_config(scenario.vehicle)
        vehicles.append(vehicle)
        modes = max(modes, scenario.bridge.modal_basis.modes)
        size = crossing_size(scenario, slowest, vehicle.tyre_x_offsets_m)
        crossing_bytes = max(crossing_bytes, size.memory_bytes)
        if longest is None or size.steps > longest[0]:
            longest = (size.steps, scenario, vehicle.tyre_x_offsets_m)
    _, scenario, offsets = longest
    decimation = study.scenario.sensor_decimation
    samples = np.array([sensor_sample_count(crossing_step_count(scenario, speed, offsets), decimation)
                        for speed in speeds])
    widths = {"point": len(study.scenario.sensor_points), "tyre": vehicles[0].tyre_x_offsets_m.size,
              "dof": len(vehicles[0].dof_names)}
    channels = sum(widths[third] for third, _, _ in SERIES.values())
    sample_bytes = channels * np.dtype(SERIES_DTYPE).itemsize
    count = study.crossing_count
    block = min(study.chunk_crossings, count)
    bridges = math.prod(len(study.levels[factor.name]) for factor in study.factors if factor.changes == "bridge")
    store = count * (float(samples.mean()) * sample_bytes + LABEL_BYTES_PER_CROSSING) + \
        (study.block_count * len(BLOCK_ARRAYS) + STORE_BASE_FILES) * FILE_BYTES + \
        bridges * modes * (widths["point"] + 3) * 8
    size = StudySize(slowest, int(samples.max()), channels, sample_bytes, crossing_bytes, block, 0.0, store)
    return replace(size, block_bytes=size.block_bytes_for(block))


def check_study_size(study: Study, source: str) -> StudySize:
    """A study's sizes, refused beyond what a run can hold.

    Parameters
    ----------
    study : Study
    source : str
        The study file, named in the message.

    Returns
    -------
    StudySize
        ``study.size``, which fits.

    Raises
    ------
    ScenarioError
        More than :data:`MAX_BLOCKS` blocks, or a block that does not fit a worker (:func:`worker_memory_bytes`),
        naming the field to change.
    """
    count, chunk = study.crossing_count, study.chunk_crossings
    least = -(-count // MAX_BLOCKS)
    if study.block_count > MAX_BLOCKS:
        raise ScenarioError(f"{source}: chunk_crossings: {chunk} makes {study.block_count:,} blocks of the {count:,} "
                            f"crossings, at most {MAX_BLOCKS:,} allowed (each is a task and a chunk of every array): "
                            f"give {least} or more, or leave it out")
    size = study.size
    limit = worker_memory_bytes()
    if size.block_bytes <= limit:
        return size
    per_crossing = size.block_bytes_for(1) - size.block_bytes_for(0)
    fit = int((limit - size.block_bytes_for(0)) // per_crossing)
    at = f"at the slowest speed, {size.slowest_m_s:g} m/s ({size.samples:,} samples of {size.channels} channels)"
    allowed = f"the {limit / 1e9:.3g} GB a worker may use ({WORKER_MEMORY_FRACTION:.0%} of this machine's memory " \
              "per core)"
    if fit < 1:
        raise ScenarioError(f"{source}: factors.speed_m_s: a block of one crossing {at} takes about "
                            f"{size.block_bytes_for(1) / 1e9:.3g} GB, more than {allowed}; raise the slowest speed")
    if fit < least:
        raise ScenarioError(f"{source}: crossings: {count:,} crossings need blocks of at least {least} (at most "
                            f"{MAX_BLOCKS:,} blocks), but {at} a block of more than {fit} does not fit "
                            f"{allowed}; run at most {fit * MAX_BLOCKS:,} crossings or raise the slowest speed")
    what = "chunk_crossings" if study.spec.chunk_crossings is not None else f"chunk_crossings (default {chunk})"
    raise ScenarioError(f"{source}: {what}: a block of {size.block_crossings:,} crossings {at} takes about "
                        f"{size.block_bytes / 1e9:.3g} GB, more than {allowed}; give chunk_crossings: {fit} or "
                        "fewer")


def check_store_space(study: Study, path: str | Path) -> StudySize:
    """A study's sizes, refused if its store does not fit the free space.

    Parameters
    ----------
    study : Study
    path : str or pathlib.Path
        The store (its nearest existing folder is measured).

    Returns
    -------
    StudySize
        ``study.size``, whose store fits.

    Raises
    ------
    ScenarioError
        The store (:attr:`StudySize.store_bytes`) exceeds the free space, naming ``crossings``.
    """
    folder = Path(path).absolute().parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    free = free_bytes(folder)
    size = study.size
    if size.store_bytes > free:
        raise ScenarioError(f"{study.path}: crossings: the store of {study.crossing_count:,} crossings takes up to "
                            f"{size.store_bytes / 1e9:.3g} GB ({size.store_bytes / study.crossing_count / 1e3:.3g} kB "
                            f"a crossing), more than the {free / 1e9:.3g} GB free in {folder}: run fewer crossings, "
                            "or give --out on a disk with room")
    return size
