"""The Zarr (v3) store of a timeline (docs/monitoring.md, "The store"): the continuous sensor series (time, point),
one record to a chunk, and the ground truth of what happened — every vehicle with its static axle loads, every
state interval with its temperature and modes, every event. Made whole (the series NaN) beside its path and
renamed into place; a record's task writes its chunk, then its completion, only while the store names its run
(:func:`vbi.study.store.own_store`)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from vbi.monitor.model import TimelineModel
from vbi.monitor.timeline import Timeline
from vbi.study.series import ACCELERATION_INCLUDES_GRAVITY, SERIES, SERIES_COMPRESSOR, SERIES_DTYPE
from vbi.study.store import whole_array
from vbi_common.errors import InputError, ScenarioError

#: Format version of a monitoring store (attribute ``vbi_monitor_store``).
MONITOR_STORE_FORMAT = 1
#: The sensor series of a timeline: the dataset's names, units and descriptions (:data:`vbi.study.series.SERIES`).
MONITOR_SERIES = ("displacement", "velocity", "acceleration")
#: Bytes on disk per record besides its series (its completion, error and statistics; the chunk files), at most.
RECORD_OVERHEAD_BYTES = 64 * 1024
#: Bytes of the ground truth per vehicle and per state interval, at most (float64 columns and strings).
TRUTH_BYTES_PER_ROW = 1024


def store_bytes(timeline: Timeline) -> int:
    """The store's size on disk at most: every sample of every series uncompressed, the truth and the records."""
    points = len(timeline.scenario.sensor_points)
    series = timeline.sample_count * points * len(MONITOR_SERIES) * np.dtype(SERIES_DTYPE).itemsize
    spec = timeline.spec
    vehicles = sum(np.mean(flow.hourly_rates) for flow in spec.traffic_flow) * spec.duration_s / 3600.0
    vehicles += len(spec.scheduled)
    interval_s = spec.temperature.interval_s if spec.temperature is not None else spec.duration_s
    intervals = spec.duration_s / interval_s + len(spec.events) + 1
    return int(series + timeline.sample_count * 8 + (vehicles + intervals) * TRUTH_BYTES_PER_ROW
               + timeline.record_count * RECORD_OVERHEAD_BYTES)


def check_store_space(timeline: Timeline, path: str | Path) -> int:
    """The store's size, refused (before any work) if it does not fit the free space of its folder.

    Raises
    ------
    ScenarioError
        Naming ``duration_s``, the size and the free space.
    """
    from vbi.study.size import free_bytes

    folder = Path(path).absolute().parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    needed, free = store_bytes(timeline), free_bytes(folder)
    if needed > free:
        raise ScenarioError(f"{timeline.path}: duration_s: the store of {timeline.spec.duration_s:g} s takes up to "
                            f"{needed / 1e9:.3g} GB, more than the {free / 1e9:.3g} GB free in {folder}: a shorter "
                            "timeline, a lower sensors.sample_rate_hz, or --out on a disk with room")
    return needed


def _write_vehicles(group, model: TimelineModel) -> None:
    """Per vehicle: its entry, exit, lane, direction, speed, variant and static axle loads."""
    events = model.events
    variants = [str(variant) for variant in events.variant]
    axles = {name: model.static_axle_loads_n(name) for name in model.vehicles}
    width = max((loads.size for loads in axles.values()), default=1)
    loads = np.full((len(events), width), np.nan)
    for row, variant in enumerate(variants):
        loads[row, : axles[variant].size] = axles[variant]
    dims = ("vehicle_event",)
    whole_array(group, "vehicle_name", np.asarray(events.name, dtype=str), dims)
    whole_array(group, "entry_time_s", np.asarray(events.entry_time_s, dtype=float), dims, "s",
           "when the front axle reaches its entry end of the deck (x = 0 driving +x, x = L driving -x)")
    whole_array(group, "exit_time_s", np.array([m.exit_time_s for m in model.motions], dtype=float), dims, "s",
           "when the rear axle leaves the deck")
    whole_array(group, "lane", np.asarray(events.flow_index, dtype=np.int64), dims, None,
           "the traffic_flow entry the vehicle came from (-1: scheduled)")
    whole_array(group, "lane_offset_m", np.asarray(events.lane_offset_m, dtype=float), dims, "m",
           "deck y of the tyres on the vehicle's y = 0 side")
    whole_array(group, "direction", np.asarray(events.direction, dtype=str), dims)
    whole_array(group, "speed_m_s", np.asarray(events.speed_m_s, dtype=float), dims, "m/s")
    whole_array(group, "variant", np.asarray(variants, dtype=str), dims)
    whole_array(group, "axle_count", np.array([axles[v].size for v in variants], dtype=np.int64), dims)
    whole_array(group, "static_axle_loads_n", loads, ("vehicle_event", "axle"), "N",
           "static load of each axle at rest, front first, down positive (NaN beyond the vehicle's axles)")


def _write_states(group, model: TimelineModel) -> None:
    """Per state interval: its times, deck temperature, modulus factor, structure and modes; per event its time."""
    timeline, states = model.timeline, model.states
    dt, end_s = timeline.time_step_s, timeline.spec.duration_s
    intervals = states.intervals
    dims = ("state_interval",)
    whole_array(group, "interval_start_s", np.array([i.start_step * dt for i in intervals]), dims, "s")
    whole_array(group, "interval_end_s", np.array([min(i.stop_step * dt, end_s) for i in intervals]), dims, "s")
    whole_array(group, "deck_c", np.array([i.deck_c for i in intervals]), dims, "degC",
           "the deck temperature held over the interval")
    whole_array(group, "modulus_factor", np.array([i.modulus_factor for i in intervals]), dims, "1", "E(T) / E")
    whole_array(group, "state", np.array([i.structure for i in intervals], dtype=np.int64), dims, None,
           "the structure: 0 the scenario's damage, j that of event j")
    names = ["initial"] + [f"event_{j + 1}" for j in range(len(timeline.spec.events))]
    whole_array(group, "state_name", np.array([names[i.structure] for i in intervals], dtype=str), dims)
    frequencies = np.array([states.model(index).modal_frequencies_hz for index in range(len(intervals))])
    ratios = np.array([states.model(index).damping_ratios for index in range(len(intervals))])
    whole_array(group, "state_frequencies_hz", frequencies, ("state_interval", "mode"), "Hz",
           "natural frequencies of the bridge over the interval (the eigenproblem's)")
    whole_array(group, "state_damping_ratios", ratios, ("state_interval", "mode"), "1")
    events = timeline.spec.events
    whole_array(group, "event_time_s", np.array([event.time_s for event in events], dtype=float), ("event",), "s")
    damage = [json.dumps([region.model_dump() for region in event.damage]) for event in events]
    whole_array(group, "event_damage", np.array(damage, dtype=str), ("event",), None,
                "the deck's damage from the event on (JSON)")


def _write_series(group, timeline: Timeline) -> None:
    """The time axis, the points, the series (NaN) and the records' arrays."""
    points = timeline.scenario.sensor_points
    samples, per_record = timeline.sample_count, timeline.samples_per_record
    time_s = np.arange(samples) / timeline.sample_rate_hz
    created = group.create_array("time_s", shape=(samples,), dtype=float, chunks=(per_record,),
                                 dimension_names=("time",))
    created[...] = time_s
    created.attrs.update({"units": "s", "description": "time from the timeline's start"})
    whole_array(group, "point", np.array([p.id for p in points], dtype=np.int64), ("point",))
    whole_array(group, "point_x_m", np.array([p.x_m for p in points]), ("point",), "m")
    whole_array(group, "point_y_m", np.array([p.y_m for p in points]), ("point",), "m")
    for name in MONITOR_SERIES:
        _, units, description = SERIES[name]
        created = group.create_array(name, shape=(samples, len(points)), dtype=SERIES_DTYPE,
                                     chunks=(per_record, len(points)), fill_value=np.nan,
                                     compressors=[SERIES_COMPRESSOR], dimension_names=("time", "point"))
        created.attrs.update({"units": units, "description": description, "coordinates": "time_s"})
    records = timeline.record_count  # a chunk per record: the records' tasks write apart
    for name, dtype, fill, description in (
            ("record_completed", bool, False, "the record's samples are written (the completion mask)"),
            ("record_error", str, "", "empty, or why the record failed"),
            ("record_start_s", float, np.nan, "where the record's computation started, the bridge at rest"),
            ("record_groups", np.int64, 0, "coupled groups of vehicles the record solved"),
            ("record_iterations", np.int64, 0, "iterations of Figure 4 over its groups")):
        group.create_array(name, shape=(records,), dtype=dtype, chunks=(1,), fill_value=fill,
                           dimension_names=("record",)).attrs.update({"description": description})


def store_attributes(model: TimelineModel) -> dict:
    """The store's attributes: its format, the timeline and scenario, the software, the sensors, g, the seams."""
    from vbi.ground_truth import scenario_record, software_record

    timeline = model.timeline
    return {"vbi_monitor_store": MONITOR_STORE_FORMAT, "timeline": timeline.text, "timeline_file": str(timeline.path),
            "timeline_key": timeline.key, "scenario": scenario_record(timeline.scenario)["yaml"],
            "scenario_content_hash": timeline.scenario.content_hash(), "software": json.dumps(software_record()),
            "sample_rate_hz": timeline.sample_rate_hz, "record_s": timeline.spec.record_s,
            "duration_s": timeline.spec.duration_s, "series_dtype": np.dtype(SERIES_DTYPE).name,
            "acceleration_includes_gravity": ACCELERATION_INCLUDES_GRAVITY,
            "warmup_s": model.states.warmup_steps() * timeline.time_step_s,
            "description": timeline.spec.description}


def create_store(model: TimelineModel, path: str | Path) -> Path:
    """A new store for the timeline: the truth, the attributes, the series NaN; made beside ``path`` and renamed
    into place, so ``path`` only ever holds a whole store.

    Parameters
    ----------
    model : vbi.monitor.model.TimelineModel
    path : str or pathlib.Path
        The store folder (it must not exist).

    Returns
    -------
    pathlib.Path
    """
    from vbi.study.store import create_whole

    def fill(group) -> None:
        group.attrs.update(store_attributes(model))
        _write_series(group, model.timeline)
        _write_vehicles(group, model)
        _write_states(group, model)

    return create_whole(Path(path), fill)


def check_store(timeline: Timeline, path: str | Path) -> None:
    """Refuse a store this timeline did not make.

    Raises
    ------
    InputError
        Not a monitoring store, or made from another timeline text or scenario content (naming ``--resume``).
    """
    import zarr

    try:
        attributes = dict(zarr.open_group(str(path), mode="r").attrs)
    except Exception as error:  # noqa: BLE001
        raise InputError(f"--resume: {path} is not a monitoring store ({type(error).__name__})") from None
    if attributes.get("vbi_monitor_store") != MONITOR_STORE_FORMAT:
        raise InputError(f"--resume: {path} is not a vbi monitoring store")
    if attributes.get("timeline") != timeline.text or attributes.get("timeline_key") != timeline.key:
        raise InputError(f"--resume: {path} was made from another timeline (or another version of its scenario) "
                         f"than {timeline.path}; give the same timeline or a new --out")


def pending_records(path: str | Path) -> list[int]:
    """The records not completed.

    Raises
    ------
    InputError
        The completion mask is unreadable (a damaged store), naming ``--resume``.
    """
    from vbi.study.store import stored_array

    completed = np.asarray(stored_array(path, "record_completed", "its completion mask"), dtype=bool)
    return [int(record) for record in np.flatnonzero(~completed)]
