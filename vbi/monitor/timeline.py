"""A timeline file read and validated into a :class:`Timeline` (docs/monitoring.md): its schema
(:mod:`vbi.monitor.timeline_schema`), then what needs the scenario — the variants built, every lane on the deck,
whole sensor samples per record, the ambient band below the solver's Nyquist frequency, the damage on the deck —
each problem one line naming the file and the field."""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from vbi.monitor.timeline_schema import TimelineFile
from vbi.study.factor import deep_merge
from vbi.study.schema import named_scenario
from vbi_common.bridge_schema import Bridge
from vbi_common.choices import GENERATED_ROAD_SURFACES
from vbi_common.errors import ScenarioError
from vbi_common.input_files import read_yaml_file
from vbi_common.scenario import Scenario, _format_error, parse_scenario, validation_error
from vbi_common.vehicle_schema import VehicleConfig

#: Most vehicles a timeline's flows may bring on average (each is a crossing to solve).
MAX_TIMELINE_VEHICLES = 10**6
#: How close to a whole number of solver steps or sensor samples a duration must be (relative).
WHOLE_TOLERANCE = 1e-9


@dataclass(frozen=True)
class Timeline:
    """A validated timeline: the file as written, its scenario and its variants' vehicles.

    Attributes
    ----------
    path : pathlib.Path
        The timeline file.
    text : str
        Its text (a resumed store must come from the same text).
    spec : vbi.monitor.timeline_schema.TimelineFile
        The file's content.
    scenario : vbi_common.scenario.Scenario
        Its scenario: the deck, road, sensors and solver.
    variants : dict
        Variant name -> its vehicle (:class:`vbi_common.vehicle_schema.VehicleConfig`).
    """

    path: Path
    text: str
    spec: TimelineFile
    scenario: Scenario
    variants: dict[str, VehicleConfig]

    @property
    def key(self) -> str:
        """A hash of the timeline's text and its scenario's content: a store belongs to one timeline."""
        return hashlib.sha256((self.text + self.scenario.content_hash()).encode()).hexdigest()[:16]

    @property
    def time_step_s(self) -> float:
        return self.scenario.solver.time_step_s

    @property
    def sample_rate_hz(self) -> float:
        return self.scenario.sensors.sample_rate_hz

    @property
    def decimation(self) -> int:
        """Solver steps per sensor sample."""
        return self.scenario.sensor_decimation

    @property
    def samples_per_record(self) -> int:
        return int(round(self.spec.record_s * self.sample_rate_hz))

    @property
    def sample_count(self) -> int:
        """Sensor samples of the whole timeline (t = 0 to the last before ``duration_s``)."""
        return int(round(self.spec.duration_s * self.sample_rate_hz))

    @property
    def record_count(self) -> int:
        return math.ceil(self.sample_count / self.samples_per_record)

    def record_samples(self, record: int) -> range:
        """The sensor samples of record ``record``."""
        first = record * self.samples_per_record
        return range(first, min(first + self.samples_per_record, self.sample_count))

    @property
    def profile_path(self) -> Path | None:
        """The temperature profile CSV, relative to the timeline file."""
        temperature = self.spec.temperature
        if temperature is None or temperature.profile_csv is None:
            return None
        path = Path(temperature.profile_csv)
        return path if path.is_absolute() else self.path.resolve().parent / path

    def step(self, time_s: float) -> int:
        """The solver step nearest ``time_s`` (events and state intervals switch there)."""
        return int(round(time_s / self.time_step_s))


def _whole(value: float, unit: float, where: str, what: str, source: str) -> None:
    count = value / unit
    if abs(count - round(count)) > WHOLE_TOLERANCE * max(1.0, count) or round(count) < 1:
        raise ScenarioError(f"{source}: {where} must be a whole number of {what} ({unit:g} s), got {value:.12g}")


def _vehicle_file(timeline_path: Path, text: str) -> Path:
    """A variant's vehicle file: relative to the timeline, the project (``msg_config/vehicles/...``) or
    msg_config/vehicles/."""
    from vbi_common.conventions import config_dir

    path = Path(text)
    if path.is_absolute():
        return path
    candidates = [timeline_path.resolve().parent / path]
    try:
        config = config_dir()
        candidates += [config.parent / path, config / "vehicles" / path.name]
    except ScenarioError:
        pass
    return next((candidate for candidate in candidates if candidate.is_file()), candidates[0])


def _variant(name: str, value, scenario: Scenario, path: Path, source: str) -> VehicleConfig:
    """A variant's vehicle: a file's ``vehicle:``, or a mapping (merged over the scenario's vehicle of the same
    model, else whole), validated as a scenario's vehicle."""
    where = f"{source}: vehicles.{name}"
    if isinstance(value, str):
        file = _vehicle_file(path, value)
        try:
            _, data = read_yaml_file(file, "vehicle")
        except ScenarioError as error:
            raise ScenarioError(f"{where}: {error}") from None
        if not isinstance(data, dict) or not isinstance(data.get("vehicle"), dict):
            raise ScenarioError(f"{where}: {file} must hold a vehicle: mapping (msg_config/vehicles/README.md)")
        value = data["vehicle"]
    base = scenario.model_dump()
    own = value
    if base.get("vehicle") and value.get("model", base["vehicle"]["model"]) == base["vehicle"]["model"]:
        own = deep_merge(base["vehicle"], value)
    data = {**base, "vehicle": own, "traffic": None, "crossing": {**base["crossing"], "right_tyre_offset_m": 0.0}}
    return parse_scenario(data, where).vehicle


def _check_lanes(spec: TimelineFile, variants: dict[str, VehicleConfig], width_m: float, source: str) -> None:
    """Every variant that may drive a lane keeps its tyres on the deck there."""
    lanes = [(f"traffic_flow[{i}]", flow.lane_offset_m, [n for n, p in flow.mix.items() if p > 0])
             for i, flow in enumerate(spec.traffic_flow)]
    lanes += [(f"scheduled[{i}]", vehicle.lane_offset_m, [vehicle.variant]) for i, vehicle in enumerate(spec.scheduled)]
    for where, offset, names in lanes:
        for name in names:
            far_side = offset + variants[name].track_width_m
            if far_side > width_m:
                raise ScenarioError(
                    f"{source}: {where}.lane_offset_m + the track width of {name!r} = {far_side:g} m puts its tyres "
                    f"off the deck; must be at most bridge.width_m = {width_m:g} m")


def _check_events(spec: TimelineFile, bridge: Bridge, source: str) -> None:
    """Every event's damage validated on the scenario's deck."""
    data = bridge.model_dump()
    for index, event in enumerate(spec.events):
        try:
            Bridge.model_validate({**data, "damage": [region.model_dump() for region in event.damage]})
        except ValidationError as error:
            detail = error.errors(include_url=False)[0]
            raise ScenarioError(f"{source}: events[{index}]: {_format_error(detail)}") from None


def _check_sizes(spec: TimelineFile, scenario: Scenario, source: str) -> None:
    """Whole steps and samples, the ambient band below Nyquist, and a bounded number of vehicles."""
    dt, rate = scenario.solver.time_step_s, scenario.sensors.sample_rate_hz
    _whole(spec.record_s, 1.0 / rate, "record_s", "sensor samples", source)
    _whole(spec.duration_s, 1.0 / rate, "duration_s", "sensor samples", source)
    if spec.temperature is not None:
        _whole(spec.temperature.interval_s, dt, "temperature.interval_s", "solver steps", source)
    if spec.ambient is not None:
        nyquist = 0.5 / dt
        if spec.ambient.band_hz[1] >= nyquist:
            raise ScenarioError(f"{source}: ambient.band_hz: the upper edge must be below the solver's Nyquist "
                                f"frequency 1 / (2 solver.time_step_s) = {nyquist:g} Hz, got "
                                f"{spec.ambient.band_hz[1]:g}")
    expected = sum(np.mean(flow.hourly_rates) for flow in spec.traffic_flow) * spec.duration_s / 3600.0
    if expected + len(spec.scheduled) > MAX_TIMELINE_VEHICLES:
        raise ScenarioError(f"{source}: traffic_flow: the flows bring about {expected:,.0f} vehicles over "
                            f"duration_s; at most {MAX_TIMELINE_VEHICLES:,} allowed (a shorter timeline or lower "
                            "rates)")


def _check_profile(timeline: Timeline, source: str) -> None:
    """A temperature profile read, covering the timeline, with a positive modulus over its range."""
    from vbi.monitor.temperature import PROFILE_FIELD, check_profile_covers, load_temperature_profile
    from vbi.monitor.timeline_schema import check_modulus_factor

    if timeline.profile_path is None:
        return
    try:
        profile = load_temperature_profile(timeline.profile_path)
        check_profile_covers(profile, timeline.spec.duration_s)
        for deck_c in (float(profile.deck_c.min()), float(profile.deck_c.max())):
            check_modulus_factor(timeline.spec.temperature, deck_c)
    except (ScenarioError, ValueError) as error:
        message = str(error)
        field = "" if message.startswith(f"{PROFILE_FIELD}: ") else f"{PROFILE_FIELD}: "
        raise ScenarioError(f"{source}: {field}{message}") from None


def _scenario(spec: TimelineFile, path: Path, source: str) -> Scenario:
    found, scenario = named_scenario(path, spec.scenario, source)
    if scenario.traffic is not None:
        raise ScenarioError(f"{source}: scenario: {found} has a traffic:; a timeline's vehicles come from its "
                            "traffic_flow and scheduled (give a scenario with one vehicle: or none)")
    if scenario.road.surface not in GENERATED_ROAD_SURFACES:
        raise ScenarioError(f"{source}: scenario: {found} has road.surface {scenario.road.surface} (one measured "
                            f"profile); a timeline's road is one surface over every lane: use "
                            f"{' or '.join(GENERATED_ROAD_SURFACES)}")
    return scenario


def _spec(data: object, source: str) -> TimelineFile:
    """The file's content as its schema, or its first problem in one line."""
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: the timeline must be a YAML mapping, got {type(data).__name__}")
    try:
        return TimelineFile.model_validate(data)
    except ValidationError as error:
        raise validation_error(error, source, "unknown key (not part of the timeline schema)") from None


def parse_timeline(data: object, text: str, path: Path) -> Timeline:
    """Validate a timeline mapping read from a file.

    Parameters
    ----------
    data : object
        The file's content (YAML).
    text : str
        The file's text.
    path : pathlib.Path
        The file (its scenario and vehicle files are found relative to it).

    Returns
    -------
    Timeline

    Raises
    ------
    ScenarioError
        One line naming the file and the first bad field.
    """
    source = str(path)
    spec = _spec(data, source)
    scenario = _scenario(spec, path, source)
    _check_sizes(spec, scenario, source)
    variants = {name: _variant(name, value, scenario, path, source) for name, value in spec.vehicles.items()}
    _check_lanes(spec, variants, scenario.bridge.width_m, source)
    _check_events(spec, scenario.bridge, source)
    timeline = Timeline(path, text, spec, scenario, variants)
    _check_profile(timeline, source)
    return timeline


def load_timeline(path: str | Path) -> Timeline:
    """Read a timeline file (docs/monitoring.md; a bounded regular file, YAML 1.2, no duplicate keys) and validate
    it (:func:`parse_timeline`, whose ScenarioError it raises, as for a file that cannot be read)."""
    path = Path(path)
    text, data = read_yaml_file(path, "timeline")
    return parse_timeline(data, text, path)
