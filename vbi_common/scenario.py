"""The scenario: one typed, validated description of a vehicle–bridge run, and its loading.

Every parameter of the model (paper §3.1 and Appendix A) is read from a YAML scenario file through
:func:`load_scenario`; the physics core, the ROS nodes and the CLI all take a :class:`Scenario`.
Bad input raises :class:`ScenarioError` with one line naming the file, the field and what is allowed.
The bridge's and the vehicles' models are in :mod:`vbi_common.bridge_schema` and :mod:`vbi_common.vehicle_schema`,
the file and YAML reading in :mod:`vbi_common.input_files`, the limits in :mod:`vbi_common.scenario_limits`.

Coordinates: x along the bridge (0 at the first simply supported end, +x the travel direction), y across
it (0 at the right border seen by a vehicle driving in +x), z up. Deflections are positive upwards (§2.1).
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path
from typing import Literal, get_args

from pydantic import Field, ValidationError, field_validator, model_validator

from vbi_common.bridge_schema import Bridge, Damping
from vbi_common.choices import ROAD_CLASS, ROAD_SURFACE
from vbi_common.errors import ScenarioError
from vbi_common.input_files import read_yaml_file
from vbi_common.scenario_limits import (
    MAX_ENTRY_TIME_S,
    MAX_NOISE,
    MAX_SEED,
    MAX_SPEED_M_S,
    MAX_TRAFFIC_VEHICLES,
    MIN_SPEED_M_S,
)
from vbi_common.schema_types import FiniteFloat, NonNegativeFloat, PositiveFloat, Strict
from vbi_common.vehicle_schema import VehicleConfig

#: The name of a scenario's single ``vehicle:`` (its streams are under /vehicle/NAME/...).
SINGLE_VEHICLE_NAME = "vehicle"
#: A token of a ROS 2 topic name as rmw_validate_full_topic_name accepts it (letters, digits and _, not starting with a
#: digit), lower-case here, as the scenario's names are.
ROS_NAME_TOKEN = re.compile(r"^[a-z_][a-z0-9_]*$")


class TrafficVehicle(Strict):
    """One vehicle of the traffic: its model, lane, direction, entry time and speed.

    ``lane_offset_m`` is the y of the tyres on the vehicle's y = 0 side (its right side driving in +x, its left
    driving in -x); ``entry_time_s`` is when its first axle reaches its entry end of the deck (x = 0 for +x,
    x = L for -x), on the scenario's time axis."""

    name: str = Field(min_length=1, max_length=64)
    vehicle: VehicleConfig
    lane_offset_m: NonNegativeFloat = 1.0
    direction: Literal["+x", "-x"] = "+x"
    entry_time_s: float = Field(0.0, ge=0.0, le=MAX_ENTRY_TIME_S, allow_inf_nan=False)
    speed_m_s: float = Field(ge=MIN_SPEED_M_S, le=MAX_SPEED_M_S, allow_inf_nan=False)

    @field_validator("name")
    @classmethod
    def _ros_token(cls, value: str) -> str:
        """The name is a token of the vehicle's topics (/vehicle/NAME/..., /vbi/lockstep/NAME/...)."""
        if not ROS_NAME_TOKEN.match(value):
            raise ValueError(f"{value!r} is not a ROS topic token (it names the vehicle's topics): lower-case letters, "
                             "digits and _, starting with a letter or _")
        return value


class Crossing(Strict):
    """How the vehicle crosses (§3.2): right tyres at a lateral offset from the right border."""

    right_tyre_offset_m: NonNegativeFloat = 1.0
    approach_length_m: NonNegativeFloat = 0.0
    free_vibration_tail_s: NonNegativeFloat = 1.0


class Road(Strict):
    """Road surface: smooth, Gaussian roughness with the PSD of eq 16, or a measured profile from a CSV file.

    ``roughness_class`` is one of the paper's classes (§2.4: good, ordinary, damaged) or an ISO 8608 class
    A–H; ``roughness_coefficient_m_cycle`` overrides the class's coefficient a of eq 16. The cut-offs default
    to Figure 13 (gamma_0 = 0.015, gamma_J = 10 cycles/m).
    """

    surface: Literal[ROAD_SURFACE.choices] = ROAD_SURFACE.default
    roughness_class: Literal[ROAD_CLASS.choices] = ROAD_CLASS.default
    roughness_coefficient_m_cycle: PositiveFloat | None = None
    cutoff_low_cycles_m: PositiveFloat = 0.015
    cutoff_high_cycles_m: PositiveFloat = 10.0
    sample_spacing_m: PositiveFloat = 0.02
    seed: int = Field(0, ge=0, le=MAX_SEED)
    profile_csv: str | None = None

    @model_validator(mode="after")
    def _consistent(self) -> Road:
        if self.cutoff_low_cycles_m >= self.cutoff_high_cycles_m:
            raise ValueError(
                "cutoff_low_cycles_m must be below cutoff_high_cycles_m, got "
                f"{self.cutoff_low_cycles_m} >= {self.cutoff_high_cycles_m}"
            )
        nyquist_spacing = 0.5 / self.cutoff_high_cycles_m
        if self.sample_spacing_m > nyquist_spacing * (1 + 1e-12):
            raise ValueError(
                f"sample_spacing_m must be at most 1 / (2 cutoff_high_cycles_m) = {nyquist_spacing:g} m, "
                f"got {self.sample_spacing_m:g}"
            )
        if self.surface == "csv" and not self.profile_csv:
            raise ValueError("surface 'csv' needs profile_csv, the path of a CSV file with x_m,left_m,right_m")
        return self


class SensorPoint(Strict):
    """A virtual sensor on the deck (vertical displacement, velocity, acceleration)."""

    id: int = Field(ge=1)
    x_m: FiniteFloat
    y_m: FiniteFloat


class NoiseSpec(Strict):
    """White noise of a virtual sensor: density in units/sqrt(Hz) (sigma = density sqrt(rate / 2)) and a bias, both
    at most 1e3 units (SI: m, m/s, m/s^2), so that every noisy sample stays finite."""

    density: float = Field(0.0, ge=0, le=MAX_NOISE, allow_inf_nan=False)
    bias: float = Field(0.0, ge=-MAX_NOISE, le=MAX_NOISE, allow_inf_nan=False)


class SensorNoise(Strict):
    """Seeded sensor noise per quantity (the same seed gives the same noise, whatever the window size)."""

    seed: int = Field(0, ge=0, le=MAX_SEED)
    displacement: NoiseSpec = NoiseSpec()
    velocity: NoiseSpec = NoiseSpec()
    acceleration: NoiseSpec = NoiseSpec()


class Sensors(Strict):
    """Virtual sensor points; by default points 1–9 of Figure 6 (see :func:`default_sensor_points`).

    Samples are taken every ``1 / sample_rate_hz`` from the solver's samples, so the rate must divide the solver
    rate 1 / solver.time_step_s."""

    points: list[SensorPoint] | None = None
    sample_rate_hz: PositiveFloat = 200.0
    noise: SensorNoise | None = None


class Solver(Strict):
    """Time discretisation and the tolerance of the iterative procedure of Figure 4."""

    time_step_s: PositiveFloat = 0.001
    tolerance: PositiveFloat = 1.0e-6
    max_iterations: int = Field(50, ge=1)
    window_steps: int = Field(0, ge=0)


class Scenario(Strict):
    """A complete scenario: bridge, vehicle, crossing, road, sensors and solver settings."""

    name: str = Field(min_length=1)
    description: str = ""
    bridge: Bridge
    vehicle: VehicleConfig | None = None
    traffic: list[TrafficVehicle] | None = Field(None, min_length=1, max_length=MAX_TRAFFIC_VEHICLES)
    crossing: Crossing = Crossing()
    road: Road = Road()
    sensors: Sensors = Sensors()
    solver: Solver = Solver()

    @model_validator(mode="after")
    def _points_on_deck(self) -> Scenario:
        length, width = self.bridge.length_m, self.bridge.width_m
        for index, point in enumerate(self.sensors.points or []):
            if not (0.0 <= point.x_m <= length):
                raise ValueError(f"sensors.points[{index}].x_m must be in [0, {length:g}] m, got {point.x_m:g}")
            if not (0.0 <= point.y_m <= width):
                raise ValueError(f"sensors.points[{index}].y_m must be in [0, {width:g}] m, got {point.y_m:g}")
        ratio = 1.0 / (self.solver.time_step_s * self.sensors.sample_rate_hz)
        if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-6 * ratio:
            raise ValueError(
                f"sensors.sample_rate_hz must divide the solver rate 1 / solver.time_step_s = "
                f"{1.0 / self.solver.time_step_s:g} Hz, got {self.sensors.sample_rate_hz:g}"
            )
        ids = [point.id for point in self.sensors.points or []]
        if len(set(ids)) != len(ids):
            raise ValueError("sensors.points ids must be unique")
        if self.vehicle is None and self.traffic is None:
            raise ValueError("vehicle: Field required (one vehicle, its speed from the command line), or traffic: a "
                             "list of vehicles with their speeds")
        if self.vehicle is not None and self.traffic is not None:
            raise ValueError("traffic: give either vehicle (one vehicle) or traffic (a list of vehicles), not both")
        if self.vehicle is not None:
            left_track = self.crossing.right_tyre_offset_m + self.vehicle.track_width_m
            if left_track > width:
                raise ValueError(
                    f"crossing.right_tyre_offset_m + the vehicle's trackwidth = {left_track:g} m puts the left tyres "
                    f"off the deck; must be at most bridge.width_m = {width:g} m"
                )
            return self
        names = [entry.name for entry in self.traffic]
        if len(set(names)) != len(names):
            raise ValueError(f"traffic names must be unique, got {', '.join(names)}")
        for index, entry in enumerate(self.traffic):
            far_side = entry.lane_offset_m + entry.vehicle.track_width_m
            if far_side > width:
                raise ValueError(
                    f"traffic[{index}].lane_offset_m + the vehicle's trackwidth = {far_side:g} m puts tyres of "
                    f"{entry.name!r} off the deck; must be at most bridge.width_m = {width:g} m"
                )
        return self

    def vehicles(self, speed_m_s: float | None = None) -> list[TrafficVehicle]:
        """The vehicles that cross: the traffic, or the single vehicle (named :data:`SINGLE_VEHICLE_NAME`, +x,
        entering at t = 0, its right tyres at ``crossing.right_tyre_offset_m``) at ``speed_m_s``."""
        if self.traffic is not None:
            return list(self.traffic)
        if speed_m_s is None:
            raise ScenarioError("the scenario has one vehicle and no traffic: its speed must be given")
        return [TrafficVehicle.model_construct(
            name=SINGLE_VEHICLE_NAME, vehicle=self.vehicle, lane_offset_m=self.crossing.right_tyre_offset_m,
            direction="+x", entry_time_s=0.0, speed_m_s=float(speed_m_s))]

    @property
    def sensor_points(self) -> list[SensorPoint]:
        """The scenario's points, or the default points 1–9 of Figure 6."""
        if self.sensors.points is not None:
            return list(self.sensors.points)
        return default_sensor_points(self.bridge)

    @property
    def sensor_decimation(self) -> int:
        """Solver samples per sensor sample."""
        return int(round(1.0 / (self.solver.time_step_s * self.sensors.sample_rate_hz)))

    def content_hash(self) -> str:
        """SHA-256 of the validated content: two nodes agree on a scenario iff the hashes agree."""
        return hashlib.sha256(self.model_dump_json().encode()).hexdigest()


def default_sensor_points(bridge: Bridge) -> list[SensorPoint]:
    """Points 1–9 as read from Figure 6: mid-span of each span at three transverse positions.

    Per span s (s = 0, 1, 2, ...), point 3s+1 lies on the right border (y = 0, the edge nearest the
    vehicle's right tyres), point 3s+2 on the centreline (y = b/2) and point 3s+3 on the far border (y = b).
    """
    points = []
    supports = bridge.support_positions_m
    for span_index in range(len(bridge.span_lengths_m)):
        x_mid = 0.5 * (supports[span_index] + supports[span_index + 1])
        for offset, y in enumerate((0.0, 0.5 * bridge.width_m, bridge.width_m)):
            points.append(SensorPoint(id=3 * span_index + offset + 1, x_m=x_mid, y_m=y))
    return points


def _union_tags(union, key: str) -> set[str]:
    """The tags of a discriminated union's members (left out of an error's location: ``bridge.damping.ratio``)."""
    return {get_args(member.model_fields[key].annotation)[0] for member in get_args(get_args(union)[0])}


_UNION_TAGS = _union_tags(Damping, "kind") | _union_tags(VehicleConfig, "model")


def _format_location(location: tuple) -> str:
    text = ""
    for part in location:
        if isinstance(part, int):
            text += f"[{part}]"
        elif part in _UNION_TAGS:
            continue
        else:
            text += ("." if text else "") + str(part)
    return text or "(top level)"


def _format_error(error: dict) -> str:
    location = _format_location(error["loc"])
    message = error["msg"]
    if message.startswith("Value error, "):
        message = message[len("Value error, ") :]
    if error["type"] == "extra_forbidden":
        message = UNKNOWN_KEY
    elif error["type"] == "missing":
        message = "required field is missing"
    elif "input" in error and error["type"] not in ("value_error",):
        shown = repr(error["input"])
        message = f"{message}, got {shown if len(shown) <= 80 else shown[:77] + '...'}"
    return message if location == "(top level)" else f"{location}: {message}"


#: What :func:`_format_error` says of a key the schema does not know.
UNKNOWN_KEY = "unknown key (not part of the scenario schema)"


def validation_error(error: ValidationError, source: str, unknown_key: str = UNKNOWN_KEY,
                     separator: str = ": ") -> ScenarioError:
    """The first problem of a schema's ``error`` as one line: ``source``, the field and what it must be, and how
    many more problems there are; ``unknown_key`` says what an unknown key is not part of."""
    details = error.errors(include_url=False)
    first = _format_error(details[0]).replace(UNKNOWN_KEY, unknown_key)
    more = f" (and {len(details) - 1} more problem(s))" if len(details) > 1 else ""
    return ScenarioError(f"{source}{separator}{first}{more}")


def parse_scenario(data: object, source: str = "<scenario>") -> Scenario:
    """Validate a mapping as a scenario; raise ScenarioError naming the first bad field."""
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: the scenario must be a YAML mapping, got {type(data).__name__}")
    try:
        return Scenario.model_validate(data)
    except ValidationError as error:
        raise validation_error(error, source) from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario YAML file (eqs and data of §3.1 and Appendix A by default): a regular file of
    at most :data:`MAX_SCENARIO_BYTES` and :data:`MAX_YAML_NODES` nodes."""
    path = Path(path)
    _, data = read_yaml_file(path, "scenario")
    scenario = parse_scenario(data, str(path))
    csv_path = scenario.road.profile_csv
    if csv_path and not Path(csv_path).is_absolute():
        road = scenario.road.model_copy(update={"profile_csv": str((path.resolve().parent / csv_path).resolve())})
        scenario = scenario.model_copy(update={"road": road})
    return scenario


def with_sections(scenario: Scenario, **sections: dict) -> Scenario:
    """A copy of the scenario with whole top-level sections replaced (e.g. another vehicle model), validated."""
    data = scenario.model_dump()
    data.update(sections)
    return parse_scenario(data, f"scenario {scenario.name!r}")


def with_overrides(scenario: Scenario, **sections: dict) -> Scenario:
    """A copy of the scenario with some fields replaced, validated again (e.g. basis sizes from the CLI)."""
    data = scenario.model_dump()
    for section, values in sections.items():
        target = data
        keys = section.split(".")
        for key in keys:
            target = target[key]
        target.update(values)
    return parse_scenario(data, f"scenario {scenario.name!r}")
