"""The Zarr (v3) store of a study: made whole (coordinates, labels, ground truth and attributes, the time series
NaN) beside its path and renamed into place, checked and reopened to resume, and fenced by a run id so that only
the tasks of the run writing it write."""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import uuid
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from vbi.study.design import crossing_labels, study_crossings
from vbi.study.series import ACCELERATION_INCLUDES_GRAVITY, SERIES, SERIES_COMPRESSOR, SERIES_DTYPE
from vbi.study.size import check_store_space
from vbi_common.errors import InputError

if TYPE_CHECKING:
    from vbi.study.schema import Study

#: The labels (written once, when the store is made) are chunked in whole blocks of about this many crossings.
LABEL_CHUNK_CROSSINGS = 2**18
#: Seconds the store's creation runs before it shows its progress bars.
PROGRESS_DELAY_S = 1.0
#: Format version of the store (attribute ``vbi_store``). 2: sampled labels by SAMPLE_ROWS, labels chunked by
#: LABEL_CHUNK_CROSSINGS, the ground truth per temperature level.
STORE_FORMAT = 2
#: The file of a store that names the run writing it (:func:`vbi.study.run.run_study`): its tasks write only while
#: it does.
RUN_ID_FILE = "vbi_run_id"


def write_error(error: BaseException) -> str:
    """The first line of ``error`` (at most 200 characters)."""
    return (str(error).strip().splitlines() or [type(error).__name__])[0][:200]


def own_store(store: str, run_id: str | None) -> bool:
    """The store at ``store`` is still the one of run ``run_id`` (always, without a run id): its
    :data:`RUN_ID_FILE` names it. A store removed, made again by another run, or whose run was interrupted is not."""
    if run_id is None:
        return True
    try:
        return (Path(store) / RUN_ID_FILE).read_text() == run_id
    except OSError:
        return False


def write_run_id(store: Path) -> str:
    """A new run id written to the store's :data:`RUN_ID_FILE` (replaced atomically): the run's own tasks write."""
    run_id = uuid.uuid4().hex
    temporary = store / f".{RUN_ID_FILE}-{run_id[:8]}"
    temporary.write_text(run_id)
    os.replace(temporary, store / RUN_ID_FILE)
    return run_id


def end_run(store: Path) -> None:
    """The store belongs to no run any more: a task still running writes nothing (:func:`own_store`)."""
    with contextlib.suppress(OSError):
        (store / RUN_ID_FILE).unlink()


def _sample_count(study: Study, model, speed_m_s: float) -> int:
    """The sensor samples of a crossing of ``model`` at ``speed_m_s`` (its own window)."""
    from vbi.measurement import sensor_sample_count
    from vbi_common.crossing import plan_traffic

    own = plan_traffic(model.scenario, model.motions(speed_m_s)).own_step_count
    return sensor_sample_count(own, study.scenario.sensor_decimation)


def _ground_truth(study: Study, progress: bool | None = None) -> dict:
    """Every crossing model built (a bad one fails before anything is written) and, of what the crossings ran
    with: per combination of the bridge factors' levels the bridge's modes (frequencies, damping, kinds, shapes at
    the points); per combination of the vehicle factors' levels its static tyre loads; the longest crossing's (at
    the slowest speed) sample count and times. A bar on stderr (tqdm's ``disable``: None on a terminal only) from
    :data:`PROGRESS_DELAY_S` on."""
    from tqdm import tqdm

    from vbi.ground_truth import modal_ground_truth
    from vbi.preflight import checked_crossing_model
    from vbi_common.crossing import plan_traffic

    factors = study.model_factors
    axes = {kind: [i for i, factor in enumerate(factors) if factor.changes == kind] for kind in ("bridge", "vehicle")}
    slowest = min(study.speeds_m_s)
    truths, static_loads, samples, times = {}, {}, 0, None
    total = math.prod(len(study.levels[factor.name]) for factor in factors)
    with tqdm(total=total, unit="model", desc="models", delay=PROGRESS_DELAY_S, dynamic_ncols=True,
              disable=None if progress is None else not progress) as bar:
        for key in study.model_keys():
            model = checked_crossing_model(study.crossing_scenario(key), study.model_source(key), study.speeds_m_s,
                                           speed_option="factors.speed_m_s")
            bar.update()
            bridge = tuple(key[i] for i in axes["bridge"])
            if bridge not in truths:
                truths[bridge] = modal_ground_truth(model.modal_model, study.scenario.sensor_points,
                                                    model.bridge_model_name)
            static_loads.setdefault(tuple(key[i] for i in axes["vehicle"]),
                                    np.asarray(model.vehicle.static_tyre_loads_n, dtype=float))
            count = _sample_count(study, model, slowest)
            if count > samples:
                plan = plan_traffic(model.scenario, model.motions(slowest))
                samples = count
                times = plan.times_s[: plan.own_step_count + 1][:: study.scenario.sensor_decimation]
    return {"truths": [truths[k] for k in sorted(truths)], "samples": samples, "times": times,
            "tyres": model.tyre_names(), "dofs": list(model.vehicle.dof_names),
            "static_loads": [static_loads[k] for k in sorted(static_loads)]}


def whole_array(group, name: str, values, dims: tuple[str, ...], units: str | None = None,
                description: str | None = None):
    """An array of a store in one chunk, its dimensions named, with its units and description."""
    values = np.asarray(values)
    created = group.create_array(name, shape=values.shape, dtype=values.dtype if values.dtype.kind != "U" else str,
                                 chunks=values.shape or (1,), dimension_names=dims)
    if values.size:
        created[...] = values
    created.attrs.update({key: text for key, text in (("units", units), ("description", description)) if text})
    return created


def _padded(values, modes: int) -> np.ndarray:
    """``values`` (modes first) padded with NaN to ``modes``."""
    values = np.asarray(values, dtype=float)
    out = np.full((modes,) + values.shape[1:], np.nan)
    out[: values.shape[0]] = values
    return out


def _dimensions(study: Study, kind: str) -> tuple[tuple[str, ...], tuple[int, ...]]:
    """The store dimensions of the model factors of ``kind`` ("bridge", "vehicle") and their sizes."""
    dims = [(factor.dimension(study.levels[factor.name], factor.name in study.given), len(study.levels[factor.name]))
            for factor in study.model_factors if factor.changes == kind]
    return tuple(d for d, _ in dims if d), tuple(n for d, n in dims if d)


def _write_coordinates(group, study: Study, truth: dict) -> None:
    """The store's coordinates: samples, points, modes, tyres, DOFs, times and each factor's."""
    points = study.scenario.sensor_points
    modes = max(len(t["frequencies_hz"]) for t in truth["truths"])
    whole_array(group, "sample", np.arange(truth["samples"], dtype=np.int64), ("sample",))
    whole_array(group, "point", np.array([p.id for p in points], dtype=np.int64), ("point",))
    whole_array(group, "point_x_m", np.array([p.x_m for p in points]), ("point",), "m")
    whole_array(group, "point_y_m", np.array([p.y_m for p in points]), ("point",), "m")
    whole_array(group, "mode", np.arange(1, modes + 1, dtype=np.int64), ("mode",))
    whole_array(group, "tyre", np.array(truth["tyres"], dtype=str), ("tyre",))
    whole_array(group, "dof", np.array(truth["dofs"], dtype=str), ("dof",))
    whole_array(group, "time_s", np.asarray(truth["times"], dtype=float), ("sample",), "s",
           "sample time from the crossing's start (its first axle on the deck)")
    for factor in study.factors:
        coordinates = factor.coordinates(study.levels[factor.name], factor.name in study.given)
        for name, (values, dims, units, description) in coordinates.items():
            whole_array(group, name, values, dims, units, description)


def _write_truth(group, study: Study, truth: dict) -> None:
    """The ground truth of what ran: the modes of each bridge (per level of the bridge factors) and each
    vehicle's static tyre loads (per level of the vehicle factors)."""
    modes = max(len(t["frequencies_hz"]) for t in truth["truths"])
    bridge, shape = _dimensions(study, "bridge")
    ran = f"per {' and '.join(bridge)}"

    def per_bridge(values):
        values = np.stack(values)
        return values.reshape(shape + values.shape[1:])

    truths = truth["truths"]
    whole_array(group, "state_frequencies_hz", per_bridge([_padded(t["frequencies_hz"], modes) for t in truths]),
           (*bridge, "mode"), "Hz", f"natural frequencies of the bridge the crossings ran on, {ran}")
    whole_array(group, "state_damping_ratios", per_bridge([_padded(t["damping_ratios"], modes) for t in truths]),
           (*bridge, "mode"), "1")
    whole_array(group, "state_mode_shapes", per_bridge([_padded(np.asarray(t["shapes_at_points"]).T, modes)
                                                   for t in truths]),
           (*bridge, "mode", "point"), "1", "mass-normalised mode shape at the points")
    whole_array(group, "state_mode_kinds", per_bridge([np.array(list(t["kinds"]) + [""] * (modes - len(t["kinds"])),
                                                           dtype=str) for t in truths]), (*bridge, "mode"))
    vehicle, shape = _dimensions(study, "vehicle")
    loads = np.stack(truth["static_loads"])
    whole_array(group, "vehicle_static_tyre_loads", loads.reshape(shape + loads.shape[1:]), (*vehicle, "tyre"), "N",
           "static tyre load of the vehicle level at rest, down positive (the loads sum to its weight)")


def _write_labels(group, study: Study, progress: bool | None) -> None:
    """Every crossing's labels, computed and written in chunks of whole blocks (about
    :data:`LABEL_CHUNK_CROSSINGS` crossings each: the client holds one chunk of labels at a time)."""
    from tqdm import tqdm

    count, chunk = study.crossing_count, study.chunk_crossings
    step = min(max(1, LABEL_CHUNK_CROSSINGS // chunk) * chunk, count)
    arrays = {}
    with tqdm(total=count, unit="crossing", desc="labels", delay=PROGRESS_DELAY_S, dynamic_ncols=True,
              disable=None if progress is None else not progress) as bar:
        for start in range(0, count, step):
            stop = min(start + step, count)
            labels = crossing_labels(study, study_crossings(study, start, stop))
            for name, (values, units, description) in labels.items():
                if name not in arrays:
                    arrays[name] = group.create_array(name, shape=(count,), chunks=(step,),
                                                      dtype=str if values.dtype.kind == "U" else values.dtype,
                                                      dimension_names=("crossing",))
                    arrays[name].attrs.update({key: text for key, text in (("units", units),
                                                                           ("description", description)) if text})
                arrays[name][start:stop] = values
            bar.update(stop - start)


def _create_series(group, study: Study, truth: dict) -> None:
    """The per-crossing arrays, chunked by block: the time series NaN, nothing valid, completed or failed."""
    count, chunk, samples = study.crossing_count, study.chunk_crossings, truth["samples"]
    widths = {"point": len(study.scenario.sensor_points), "tyre": len(truth["tyres"]), "dof": len(truth["dofs"])}
    for name, (third, units, description) in SERIES.items():
        created = group.create_array(name, shape=(count, samples, widths[third]), dtype=SERIES_DTYPE,
                                     chunks=(chunk, samples, widths[third]), fill_value=np.nan,
                                     compressors=[SERIES_COMPRESSOR], dimension_names=("crossing", "sample", third))
        created.attrs.update({"units": units, "description": description})
    for name, dtype, fill, description in (
            ("valid_samples", np.int64, 0, "samples of the crossing's own window; later samples are NaN"),
            ("completed", bool, False, "the crossing's arrays are written (the completion mask)"),
            ("error", str, "", "empty, or why the crossing failed (it is then not completed)")):
        group.create_array(name, shape=(count,), dtype=dtype, chunks=(chunk,), fill_value=fill,
                           dimension_names=("crossing",)).attrs.update({"description": description})


def store_attributes(study: Study) -> dict:
    """The store's attributes: its format, the study and scenario it comes from, the software, the sensors."""
    from vbi.ground_truth import scenario_record, software_record

    attributes = {"vbi_store": STORE_FORMAT, "study": study.text, "study_file": str(study.path),
                  "scenario": scenario_record(study.scenario)["yaml"],
                  "scenario_content_hash": study.scenario.content_hash(), "software": json.dumps(software_record()),
                  "study_key": study.key, "sample_rate_hz": study.scenario.sensors.sample_rate_hz,
                  "series_dtype": np.dtype(SERIES_DTYPE).name}
    for factor in study.factors:
        attributes.update(factor.attributes(study.levels[factor.name]))
    attributes["acceleration_includes_gravity"] = ACCELERATION_INCLUDES_GRAVITY
    attributes["description"] = study.spec.description
    return attributes


def create_store(study: Study, path: str | Path, progress: bool | None = None) -> Path:
    """A new store for the study: coordinates, labels, ground truth and attributes, the time series NaN.

    Its size is checked against the free space first (:func:`vbi.study.size.check_store_space`), then every model
    is built (a bad one fails before anything is written); the store is made beside ``path`` and renamed into
    place, so ``path`` only ever holds a whole store.

    Parameters
    ----------
    study : Study
    path : str or pathlib.Path
        The store folder (it must not exist).
    progress : bool, optional
        Bars on stderr for the models and the labels (None: on a terminal), shown from :data:`PROGRESS_DELAY_S` on.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    ScenarioError
        The store does not fit the free space, or a crossing model cannot be built.
    """
    path = Path(path)
    check_store_space(study, path)
    truth = _ground_truth(study, progress)

    def fill(group) -> None:
        group.attrs.update(store_attributes(study))
        _write_coordinates(group, study, truth)
        _write_truth(group, study, truth)
        _write_labels(group, study, progress)
        _create_series(group, study, truth)

    return create_whole(path, fill)


def create_whole(path: Path, fill) -> Path:
    """A Zarr v3 store written by ``fill(group)`` beside ``path`` (``.NAME.creating-*``), its metadata consolidated,
    then renamed into place: ``path`` only ever holds a whole store, and a failure (or a Ctrl-C) leaves nothing.

    Parameters
    ----------
    path : pathlib.Path
        The store folder (it must not exist).
    fill : callable
        Writes the store's arrays and attributes into the zarr group it is given.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    import zarr

    temporary = path.with_name(f".{path.name}.creating-{uuid.uuid4().hex[:8]}")
    try:
        group = zarr.open_group(str(temporary), mode="w-", zarr_format=3)
        fill(group)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            zarr.consolidate_metadata(str(temporary))
        os.rename(temporary, path)
    except BaseException:
        shutil.rmtree(temporary, ignore_errors=True)
        raise
    return path


def check_store(study: Study, path: str | Path) -> None:
    """Refuse a store this study did not make.

    Raises
    ------
    InputError
        ``path`` is not a dataset store, or was made from another study text or scenario content (naming
        ``--resume``).
    """
    import zarr

    try:
        group = zarr.open_group(str(path), mode="r")
        attributes = dict(group.attrs)
    except Exception as error:  # noqa: BLE001
        raise InputError(f"--resume: {path} is not a dataset store ({type(error).__name__})") from None
    if attributes.get("vbi_store") != STORE_FORMAT:
        raise InputError(f"--resume: {path} is not a vbi dataset store (format {attributes.get('vbi_store')!r})")
    if attributes.get("study") != study.text:
        raise InputError(f"--resume: {path} was made from another study (its study text differs from "
                         f"{study.path}); give the same study or a new --out")
    if attributes.get("scenario_content_hash") != study.scenario.content_hash():
        raise InputError(f"--resume: {path} was made from another version of the scenario {study.spec.scenario!r}")


def completed_mask(path: str | Path) -> np.ndarray:
    """The store's ``completed`` array (:func:`stored_array`).

    Parameters
    ----------
    path : str or pathlib.Path

    Returns
    -------
    numpy.ndarray of bool
    """
    return np.asarray(stored_array(path, "completed", "its completion mask"), dtype=bool)


def stored_array(path: str | Path, name: str, what: str) -> np.ndarray:
    """The store's array ``name``.

    Raises
    ------
    InputError
        The array is unreadable (a damaged chunk), naming ``--resume`` and ``what``.
    """
    import zarr

    try:
        return zarr.open_group(str(path), mode="r")[name][...]
    except Exception as error:  # noqa: BLE001 (whatever zarr or its codec raises on damaged bytes)
        raise InputError(f"--resume: {path}: {what} ({name}) is unreadable ({type(error).__name__}: "
                         f"{write_error(error)[:120]}); the store is damaged: remove it and run the study "
                         "again") from None


def pending_blocks(study: Study, path: str | Path) -> list[int]:
    """The blocks with a crossing not completed.

    Parameters
    ----------
    study : Study
    path : str or pathlib.Path
        Its store.

    Returns
    -------
    list of int
    """
    completed = completed_mask(path)
    done = np.zeros(study.block_count * study.chunk_crossings, dtype=bool)
    done[: completed.size] = completed
    done[completed.size:] = True
    return [int(b) for b in np.flatnonzero(~done.reshape(study.block_count, -1).all(axis=1))]
