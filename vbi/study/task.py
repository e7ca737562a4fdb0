"""The block task of a study: solve a block's crossings one by one and write their region of every array of the
store, then mark them ``completed``."""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from vbi.measurement import accelerometer_offset_m_s2, measured_quantities, quantity_series, sensor_rows
from vbi.study.design import crossing_labels, crossing_run, model_key, study_crossings
from vbi.study.factor import CrossingRun
from vbi.study.series import ACCELERATION_INCLUDES_GRAVITY, BLOCK_ARRAYS, SERIES, SERIES_DTYPE
from vbi.study.store import own_store, write_error
from vbi_common.scenario import Scenario
from vbi_common.sensor_noise import sensor_noise

if TYPE_CHECKING:
    from vbi.study.schema import Study

_MODELS: OrderedDict = OrderedDict()
_MODEL_CACHE = 16
_STORES: OrderedDict = OrderedDict()
_STORE_CACHE = 4
_BLAS_LIMIT = None


@dataclass(frozen=True)
class BlockWriteFailure:
    """A block's outcome when its store could not be written (a full disk, ...): the operating system's error."""

    message: str

    def __len__(self) -> int:
        return 0


def crossing_model(study: Study, key: tuple[int, ...]):
    """The crossing model of a combination of the model factors' levels.

    Built by :func:`vbi.preflight.checked_crossing_model` once per process (the last :data:`_MODEL_CACHE` kept).

    Parameters
    ----------
    study : Study
    key : tuple of int
        The level index of each model factor (:meth:`Study.model_keys`).

    Returns
    -------
    vbi.coupling.CrossingModel
    """
    from vbi.preflight import checked_crossing_model

    cache_key = (study.key, tuple(key))
    if cache_key in _MODELS:
        _MODELS.move_to_end(cache_key)
        return _MODELS[cache_key]
    model = checked_crossing_model(study.crossing_scenario(key), study.model_source(key), study.speeds_m_s,
                                   speed_option="factors.speed_m_s")
    _MODELS[cache_key] = model
    while len(_MODELS) > _MODEL_CACHE:
        _MODELS.popitem(last=False)
    return model


def _sample_rows(result, run: CrossingRun, scenario: Scenario) -> dict[str, np.ndarray]:
    """A crossing's channels at the sensor rate (:func:`vbi.measurement.sensor_rows`): name -> (samples,
    channels). The point response is computed at the sensor samples only (row by row the same values as
    ``result.point_response()``) and measured as the bridge node's sensors are
    (:func:`vbi.measurement.measured_quantities`): the run's noise with ``sensors.noise.seed`` = its noise seed,
    without g (:data:`ACCELERATION_INCLUDES_GRAVITY`)."""
    from bridge_sim.response import point_response

    plan = result.plan
    rows = sensor_rows(np.arange(plan.sample_count), plan.own_step_count, scenario.sensor_decimation)
    response = point_response(result.model.modal_model, result.modal_states[rows], result.modal_forces[rows],
                              result.model.point_shapes)
    ids = [point.id for point in scenario.sensor_points]
    noise = None if run.noise is None else run.noise.model_copy(update={"seed": run.noise_seed})
    measured = measured_quantities(quantity_series(response), np.arange(rows.size),
                                   sensor_noise(noise, scenario.sensors.sample_rate_hz, ids, rows.size), ids,
                                   accelerometer_offset_m_s2(ACCELERATION_INCLUDES_GRAVITY))
    (accelerations,) = result.vehicle_accelerations.values()
    return {**measured, "tyre_loads": -result.tyre_loads_n[rows],
            "contact_displacement": result.deflection_under_tyres_m[rows],
            "vehicle_acceleration": accelerations[rows]}


def _store_arrays(study: Study, store: str) -> dict:
    """The arrays of the study's store at ``store`` that a block writes, and ``time_s``: opened (the consolidated
    metadata read) once per process, store and study (the last :data:`_STORE_CACHE` kept). The same study makes
    the same array metadata, so a store deleted and made again by it is written through the same arrays."""
    import zarr

    key = (store, study.key)
    if key in _STORES:
        _STORES.move_to_end(key)
        return _STORES[key]
    group = zarr.open_group(store, mode="r+")
    arrays = {name: group[name] for name in (*BLOCK_ARRAYS, "time_s")}
    _STORES[key] = arrays
    while len(_STORES) > _STORE_CACHE:
        _STORES.popitem(last=False)
    return arrays


def _solve_into(study: Study, model, run: CrossingRun, arrays: dict, row: int, samples: int) -> int:
    """Solve one crossing and write its channels into row ``row`` of ``arrays``; its sample count."""
    from vbi.coupling import solve_crossings

    (result,) = solve_crossings(model, [run.speed_m_s], seeds=[run.road_seed], road_surface="rough")
    channels = _sample_rows(result, run, study.scenario)
    count = next(iter(channels.values())).shape[0]
    if count > samples:
        raise RuntimeError(f"{count} samples, more than the store's {samples}")
    for name, values in channels.items():
        arrays[name][row, :count] = values
    return count


def _write_block(group: dict, region: slice, written: dict, store: str, run_id: str | None):
    """The block's arrays into ``region`` of the store (``completed`` last), each only while the store is the run's;
    None when done, ``[]`` when the run ended, a :class:`BlockWriteFailure` when the store cannot be written."""
    try:
        for name, values in written.items():
            if not own_store(store, run_id):
                return []
            group[name][region] = values
    except OSError as error:
        return BlockWriteFailure(f"{error.strerror or type(error).__name__} (errno {error.errno})"
                                 if error.errno else write_error(error))
    return None


def dataset_block(study: Study, store: str, block: int, run_id: str | None = None):
    """The task: solve block ``block``'s crossings and write them into the store.

    The crossings are solved one by one and their region of every time series written into the Zarr store
    (aligned to its chunks), then ``error`` and ``valid_samples``, then ``completed``. A crossing that fails is NaN,
    its error recorded and not completed. With a ``run_id``, the store is checked to be that run's
    (:func:`vbi.study.store.own_store`) before the block, before each crossing and before each array is written:
    a task of a run that ended (interrupted, its store removed or made again) stops and writes nothing.

    Parameters
    ----------
    study : Study
    store : str
        The store's path.
    block : int
        The block (:meth:`Study.block`).
    run_id : str, optional
        The run this task belongs to (:func:`vbi.study.store.write_run_id`).

    Returns
    -------
    list of (int, str) or BlockWriteFailure
        (crossing, error or "") per crossing; ``[]`` if the run ended; a :class:`BlockWriteFailure` if the store
        cannot be written (a full disk).
    """
    global _BLAS_LIMIT
    from vbi_common.threads import single_threaded_blas

    if _BLAS_LIMIT is None:
        _BLAS_LIMIT = single_threaded_blas()
    span = study.block(block)
    if not own_store(store, run_id):
        return []
    crossings = study_crossings(study, span.start, span.stop)
    labels = crossing_labels(study, crossings)
    group = _store_arrays(study, store)
    samples = group["time_s"].shape[0]
    arrays = {name: np.full((len(span), samples, group[name].shape[2]), np.nan, dtype=SERIES_DTYPE)
              for name in SERIES}
    valid = np.zeros(len(span), dtype=np.int64)
    errors = [""] * len(span)
    for row in range(len(span)):
        if not own_store(store, run_id):
            return []
        try:
            model = crossing_model(study, model_key(study, crossings, row))
            valid[row] = _solve_into(study, model, crossing_run(study, crossings, labels, row), arrays, row, samples)
        except Exception as error:  # noqa: BLE001 (recorded in the store, reported by run_study)
            for values in arrays.values():
                values[row] = np.nan
            valid[row] = 0
            message = (str(error).strip().splitlines() or [""])[0]
            errors[row] = f"{type(error).__name__}: {message}"[:500]
    written = {**arrays, "valid_samples": valid, "error": np.array(errors, dtype=str),
               "completed": np.array([not e for e in errors])}
    failure = _write_block(group, slice(span.start, span.stop), written, store, run_id)
    if failure is not None:
        return failure
    return [(int(index), error) for index, error in zip(crossings.index, errors)]
