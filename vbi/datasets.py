"""Monitoring datasets: labelled populations of crossings over bridge states, temperatures, vehicles, speeds,
road profiles and sensor noise levels, written to one Zarr (v3) store by tasks on the execution layer
(:mod:`vbi.execution`).

A study file (:class:`StudyFile`, read by :func:`load_study`) names a base scenario and the factors; its
crossings (:func:`study_crossings`) are the full factorial or a seeded sample. :func:`create_store` writes the
store's coordinates, labels and ground truth with every time series NaN; :func:`dataset_block` (the task) solves
one chunk of crossings and writes their region of every array itself, then marks them ``completed``;
:func:`run_study` runs the blocks not yet complete. Layout: docs/datasets.md.

Each crossing is solved alone (one speed, one road seed, its own state's and vehicle's model, its own noise seed),
so the arrays do not depend on how the crossings are grouped or on the number of workers.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import time
import uuid
import warnings
from collections import OrderedDict
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from vbi.study_size import (
    DEFAULT_CHUNK_CROSSINGS,
    MAX_BLOCKS,
    StudySize,
    check_store_space,
    check_study_size,
    study_size,
)
from vbi_common.choices import SENSOR_QUANTITIES
from vbi_common.errors import InputError, ScenarioError
from vbi_common.input_files import read_yaml_file
from vbi_common.scenario import Scenario, SensorNoise, _format_error, parse_scenario
from vbi_common.scenario_limits import MAX_SEED, MAX_SPEED_M_S, MIN_SPEED_M_S
from vbi_common.sensor_noise import sensor_noise

#: Most crossings of a study (a store of about 1.7 TB at the paper's scenario at 15-30 m/s; its size is checked
#: against the free space before the store is made, :func:`check_store_space`).
MAX_CROSSINGS = 10**7
#: Sampled crossings: crossing i's levels are row i % SAMPLE_ROWS of one generator's draw (:func:`study_crossings`).
SAMPLE_ROWS = 1024
#: The labels (written once, when the store is made) are chunked in whole blocks of about this many crossings.
LABEL_CHUNK_CROSSINGS = 2**18
#: Seconds the store's creation runs before it shows its progress bars.
PROGRESS_DELAY_S = 1.0
#: Most bridge states, temperature levels, speeds and (state, temperature) bridges of a study: each bridge's
#: modal model is built once when the store is created.
MAX_STATES = 1000
MAX_TEMPERATURES = 1000
MAX_SPEEDS = 10_000
MAX_BRIDGES = 1000
MAX_NOISE_LEVELS = 1000
MAX_VEHICLES = 1000
#: Most (state, temperature, vehicle) crossing models of a study (each built once when the store is created).
MAX_MODELS = 1000
#: The level of a study without a ``noise`` (``vehicle``) factor: the scenario's own ``sensors.noise``
#: (``vehicle:``).
SCENARIO_LEVEL = "scenario"
MAX_CHUNK_CROSSINGS = 4096
#: Format version of the store (attribute ``vbi_store``). 2: sampled labels by SAMPLE_ROWS, labels chunked by
#: LABEL_CHUNK_CROSSINGS, the ground truth per temperature level.
STORE_FORMAT = 2
#: dtype of the time series (crossing, sample, ...): float32 halves the store (7 significant digits, far below
#: any sensor's noise); times and ground truth are float64.
SERIES_DTYPE = np.float32
#: Codec of the time series: Blosc LZ4 with byte shuffle, faster to write and smaller than Zarr's default zstd
#: (bench/README.md: codecs measured).
SERIES_COMPRESSOR = {"name": "blosc", "configuration": {"cname": "lz4", "clevel": 5, "shuffle": "shuffle"}}
#: The per-crossing time series: name -> (third dimension, units, description).
SERIES = {
    "displacement": ("point", "m", "deck displacement at the point, up positive"),
    "velocity": ("point", "m/s", "deck velocity at the point, up positive"),
    "acceleration": ("point", "m/s2", "deck acceleration at the point, up positive, without g"),
    "tyre_loads": ("tyre", "N", "tyre-road contact force, down positive (on the deck or, off it, on the road)"),
    "contact_displacement": ("tyre", "m", "deck displacement under the tyre (drive-by contact-point response)"),
    "vehicle_acceleration": ("dof", "m/s2 or rad/s2", "second derivative of the vehicle's DOFs"),
}

_STATE_NAME = r"^[A-Za-z0-9_.-]{1,64}$"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


Speed = Annotated[float, Field(allow_inf_nan=False)]
TemperatureC = Annotated[float, Field(ge=-100.0, le=100.0, allow_inf_nan=False)]


class Factors(_Strict):
    """What varies from crossing to crossing."""

    state: dict[Annotated[str, Field(pattern=_STATE_NAME)], dict] = Field(min_length=1, max_length=MAX_STATES)
    speed_m_s: list[Speed] = Field(min_length=1, max_length=MAX_SPEEDS)
    road_profiles: int = Field(ge=1, le=MAX_SEED)
    temperature_c: list[TemperatureC] | None = Field(None, min_length=1, max_length=MAX_TEMPERATURES)
    noise: dict[Annotated[str, Field(pattern=_STATE_NAME)], dict | None] | None = Field(
        None, min_length=1, max_length=MAX_NOISE_LEVELS)
    vehicle: dict[Annotated[str, Field(pattern=_STATE_NAME)], dict] | None = Field(
        None, min_length=1, max_length=MAX_VEHICLES)

    @field_validator("speed_m_s", "temperature_c", mode="before")
    @classmethod
    def _ints_are_numbers(cls, value):
        """15 means 15.0 (YAML has no float literal without a point)."""
        if isinstance(value, list):
            return [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value]
        return value

    @field_validator("speed_m_s", "temperature_c")
    @classmethod
    def _distinct(cls, value):
        if value is not None and len(set(value)) != len(value):
            raise ValueError("levels must be distinct")
        return value

    @field_validator("speed_m_s")
    @classmethod
    def _speeds(cls, value):
        for speed in value:
            if not MIN_SPEED_M_S <= speed <= MAX_SPEED_M_S:
                raise ValueError(f"each speed must be {MIN_SPEED_M_S:g} to {MAX_SPEED_M_S:g} m/s, got {speed:g}")
        return value


class StudyFile(_Strict):
    """The study file as written (docs/datasets.md)."""

    scenario: str = Field(min_length=1)
    description: str = ""
    seed: int = Field(0, ge=0, le=MAX_SEED)
    crossings: Literal["full_factorial"] | Annotated[int, Field(ge=1, le=MAX_CROSSINGS)] = "full_factorial"
    factors: Factors
    chunk_crossings: int | None = Field(None, ge=1, le=MAX_CHUNK_CROSSINGS)

    @field_validator("crossings", mode="before")
    @classmethod
    def _crossings(cls, value):
        if value == "full_factorial" or (isinstance(value, int) and not isinstance(value, bool)):
            if isinstance(value, int) and not 1 <= value <= MAX_CROSSINGS:
                raise ValueError(f"a number of sampled crossings must be 1 to {MAX_CROSSINGS:,}, got {value}")
            return value
        raise ValueError(f"must be full_factorial or a positive integer (crossings sampled from the factors), got "
                         f"{value!r}")


@dataclass(frozen=True)
class Study:
    """A validated study: its file, text and content, the base scenario, each (state, temperature) bridge's
    scenario (the state merged over the scenario's ``bridge:``, the temperature on ``bridge.temperature``), each
    noise level's sensor noise (None: noise-free) and each vehicle level's ``vehicle:`` (the variant merged over the
    scenario's, validated)."""

    path: Path
    text: str
    spec: StudyFile
    scenario: Scenario
    states: dict[str, Scenario]
    temperatures_c: tuple[float, ...] | None
    bridges: dict[tuple[str, int], Scenario] = field(repr=False)
    noises: dict[str, SensorNoise | None]
    vehicles: dict[str, dict]

    @property
    def state_names(self) -> list[str]:
        return list(self.states)

    @property
    def vehicle_names(self) -> list[str]:
        return list(self.vehicles)

    def crossing_scenario(self, state: str, temperature_index: int, vehicle: str) -> Scenario:
        """The scenario of a (state, temperature, vehicle) crossing: the bridge's with the vehicle level's
        ``vehicle:`` (the bridge's own without a ``vehicle`` factor)."""
        bridge = self.bridges[state, temperature_index]
        if self.spec.factors.vehicle is None:
            return bridge
        return _with_vehicle(bridge, self.vehicles[vehicle], f"{self.path}: factors.vehicle.{vehicle}")

    @property
    def noise_names(self) -> list[str]:
        return list(self.noises)

    @property
    def speeds_m_s(self) -> list[float]:
        return list(self.spec.factors.speed_m_s)

    @property
    def temperature_levels(self) -> int:
        return 1 if self.temperatures_c is None else len(self.temperatures_c)

    @property
    def crossing_count(self) -> int:
        factors = self.spec.factors
        if self.spec.crossings != "full_factorial":
            return int(self.spec.crossings)
        return len(self.states) * self.temperature_levels * len(self.vehicles) * len(factors.speed_m_s) * \
            factors.road_profiles * len(self.noises)

    @property
    def chunk_crossings(self) -> int:
        """The file's ``chunk_crossings``, else :data:`DEFAULT_CHUNK_CROSSINGS` or the fewest that keep the study
        within :data:`MAX_BLOCKS` blocks."""
        if self.spec.chunk_crossings is not None:
            return self.spec.chunk_crossings
        return max(DEFAULT_CHUNK_CROSSINGS, -(-self.crossing_count // MAX_BLOCKS))

    @cached_property
    def size(self) -> StudySize:
        return study_size(self)

    @property
    def block_count(self) -> int:
        return -(-self.crossing_count // self.chunk_crossings)

    def block(self, number: int) -> range:
        """The crossings of block ``number`` (one Zarr chunk, one task)."""
        start = number * self.chunk_crossings
        return range(start, min(start + self.chunk_crossings, self.crossing_count))

    @cached_property
    def key(self) -> str:
        """A short digest of the study's content and its scenario: the prefix of its task keys."""
        import hashlib

        digest = hashlib.sha256(self.text.encode())
        digest.update(self.scenario.content_hash().encode())
        return digest.hexdigest()[:16]


def _deep_merge(base: dict, changes: dict) -> dict:
    """``changes`` over ``base``: mappings merged key by key, everything else (lists too) replaced."""
    merged = dict(base)
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = _deep_merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def _study_error(error: ValidationError, source: str) -> ScenarioError:
    details = error.errors(include_url=False)
    first = _format_error(details[0])
    if first.startswith(("factors.state.", "factors.speed_m_s.", "factors.temperature_c.", "factors.noise.",
                         "factors.vehicle.")) and details[0]["type"] == "string_pattern_mismatch":
        what = {"noise": "a noise level name", "vehicle": "a vehicle name"}.get(first.split(".")[1], "a state name")
        first = first.split(":", 1)[0].replace(".[key]", "") + f": {what} must match [A-Za-z0-9_.-]{{1,64}}"
    first = first.replace("unknown key (not part of the scenario schema)", "unknown key (not part of the study schema)")
    more = f" (and {len(details) - 1} more problem(s))" if len(details) > 1 else ""
    return ScenarioError(f"{source}: {first}{more}")


def _scenario_path(study_path: Path, text: str) -> Path:
    """The study's scenario: relative to the study file, or a name in msg_config/."""
    path = Path(text)
    if not path.is_absolute():
        path = study_path.resolve().parent / path
    if not path.exists():
        from vbi_common.conventions import config_dir

        try:
            candidate = config_dir() / Path(text).name
        except ScenarioError:
            candidate = None
        if candidate is not None and candidate.exists():
            return candidate
    return path


def parse_study(data: object, text: str, path: Path) -> Study:
    """Validate a study mapping read from ``path`` (its ``text`` kept); ScenarioError naming the field."""
    from vbi_common.scenario import load_scenario

    source = str(path)
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: the study must be a YAML mapping, got {type(data).__name__}")
    try:
        spec = StudyFile.model_validate(data)
    except ValidationError as error:
        raise _study_error(error, source) from None
    scenario_path = _scenario_path(path, spec.scenario)
    try:
        scenario = load_scenario(scenario_path)
    except ScenarioError as error:
        raise ScenarioError(f"{source}: scenario: {error}") from None
    if scenario.traffic is not None or scenario.vehicle is None:
        raise ScenarioError(f"{source}: scenario: {scenario_path} has a traffic; a study needs a scenario with one "
                            "vehicle: (its speeds are the factor speed_m_s)")
    if scenario.road.surface == "csv":
        raise ScenarioError(f"{source}: scenario: {scenario_path} has road.surface csv (one measured profile); a "
                            "study generates rough roads (factors.road_profiles): use smooth or rough")
    try:
        scenario = parse_scenario(_deep_merge(scenario.model_dump(), {"road": {"surface": "rough"}}), source)
    except ScenarioError as error:
        raise ScenarioError(f"{source}: scenario: its road cannot be made rough ({error})") from None
    factors = spec.factors
    last_seed = spec.seed + factors.road_profiles - 1
    if last_seed > MAX_SEED:
        raise ScenarioError(f"{source}: factors.road_profiles: the last profile's seed {last_seed:,} (seed + "
                            f"road_profiles - 1) is above {MAX_SEED:,}")
    levels = 1 if factors.temperature_c is None else len(factors.temperature_c)
    if len(factors.state) * levels > MAX_BRIDGES:
        raise ScenarioError(f"{source}: factors: {len(factors.state)} states x {levels} temperatures is "
                            f"{len(factors.state) * levels:,} bridges, at most {MAX_BRIDGES:,} allowed")
    noises = _noise_levels(scenario, factors.noise, source)
    vehicles = _vehicle_levels(scenario, factors.vehicle, source)
    if len(factors.state) * levels * len(vehicles) > MAX_MODELS:
        raise ScenarioError(f"{source}: factors: {len(factors.state)} states x {levels} temperatures x "
                            f"{len(vehicles)} vehicles is {len(factors.state) * levels * len(vehicles):,} crossing "
                            f"models, at most {MAX_MODELS:,} allowed")
    if spec.crossings == "full_factorial":
        count = len(factors.state) * levels * len(vehicles) * len(factors.speed_m_s) * factors.road_profiles * \
            len(noises)
        if count > MAX_CROSSINGS:
            raise ScenarioError(f"{source}: crossings: the full factorial holds {count:,} crossings, at most "
                                f"{MAX_CROSSINGS:,} allowed (sample fewer: crossings: N)")
    base = scenario.model_dump()
    states, bridges = {}, {}
    points = [p.model_dump() for p in scenario.sensor_points]
    for name, changes in factors.state.items():
        where = f"{source}: factors.state.{name}"
        try:
            bridge = _deep_merge(base["bridge"], changes)
        except (TypeError, AttributeError):
            raise ScenarioError(f"{where}: must be a mapping of bridge fields") from None
        state = parse_scenario({**base, "bridge": bridge}, where)
        if [p.model_dump() for p in state.sensor_points] != points:
            raise ScenarioError(f"{where}: its sensor points differ from the scenario's (the default points follow "
                                "the spans); give sensors.points in the scenario")
        states[name] = state
        if factors.temperature_c is not None:
            _check_temperature(state, changes, factors.temperature_c, where)
        for level in range(levels):
            if factors.temperature_c is None:
                bridges[name, level] = state
                continue
            deck = {"temperature": {"deck_c": factors.temperature_c[level]}}
            bridges[name, level] = parse_scenario({**base, "bridge": _deep_merge(bridge, deck)},
                                                  f"{where} at temperature_c {factors.temperature_c[level]:g}")
        if levels > 1 and len({bridges[name, level].bridge.temperature.modulus_factor for level in range(levels)}) == 1:
            raise ScenarioError(f"{where}: bridge.temperature.modulus_coefficient_per_c = 0: its {levels} "
                                "factors.temperature_c levels give identical bridges (E does not change with the "
                                "temperature); give it a coefficient (in the state or the scenario's "
                                "bridge.temperature), or leave out temperature_c")
    temperatures = None if factors.temperature_c is None else tuple(factors.temperature_c)
    study = Study(path, text, spec, scenario, states, temperatures, bridges, noises, vehicles)
    check_study_size(study, source)
    return study


def _check_temperature(state: Scenario, changes: dict, levels: list[float], where: str) -> None:
    """A state's own ``bridge.temperature.deck_c`` is refused beside a ``temperature_c`` factor unless it is the
    factor's only level: the factor sets every state's deck temperature (and replaces the scenario's)."""
    deck_c = state.bridge.temperature.deck_c
    if "deck_c" in changes.get("temperature", {}) and set(levels) != {deck_c}:
        shown = ", ".join(f"{level:g}" for level in levels[:5]) + (", ..." if len(levels) > 5 else "")
        raise ScenarioError(f"{where}: bridge.temperature.deck_c = {deck_c:g} contradicts factors.temperature_c "
                            f"[{shown}], which sets every state's deck temperature: leave deck_c out of the state, "
                            "or leave out temperature_c")


def _with_vehicle(scenario: Scenario, vehicle: dict, source: str) -> Scenario:
    """The scenario with another ``vehicle:`` (a validated vehicle mapping)."""
    return parse_scenario({**scenario.model_dump(), "vehicle": vehicle}, source)


def _vehicle_levels(scenario: Scenario, variants: dict | None, source: str) -> dict[str, dict]:
    """Each vehicle level's ``vehicle:``: a variant merged over the scenario's (mappings key by key, lists replaced;
    a variant of another ``model`` replaces it) and validated as that scenario, with the scenario vehicle's tyre and
    DOF names (the store's ``tyre`` and ``dof`` dimensions). Without the factor one level, :data:`SCENARIO_LEVEL`:
    the scenario's own."""
    from vehicle_sim.models import vehicle_from_config

    base = scenario.model_dump()
    if variants is None:
        return {SCENARIO_LEVEL: base["vehicle"]}

    def names(config, where):
        try:
            vehicle = vehicle_from_config(config)
        except ValueError as error:
            raise ScenarioError(f"{where}: {error}") from None
        return [tyre.name for tyre in vehicle.tyres], list(vehicle.dof_names)

    tyres, dofs = names(scenario.vehicle, f"{source}: vehicle")
    vehicles = {}
    for name, changes in variants.items():
        where = f"{source}: factors.vehicle.{name}"
        own = changes if changes.get("model", base["vehicle"]["model"]) != base["vehicle"]["model"] else \
            _deep_merge(base["vehicle"], changes)
        variant = parse_scenario({**base, "vehicle": own}, where)
        own_tyres, own_dofs = names(variant.vehicle, where)
        if (own_tyres, own_dofs) != (tyres, dofs):
            raise ScenarioError(f"{where}: its tyres {own_tyres} and DOFs {own_dofs} must be the scenario vehicle's, "
                                f"{tyres} and {dofs} (the store's tyre and dof dimensions)")
        vehicles[name] = variant.model_dump()["vehicle"]
    return vehicles


def _noise_levels(scenario: Scenario, levels: dict | None, source: str) -> dict[str, SensorNoise | None]:
    """Each noise level's sensor noise: ``null`` none, a mapping merged over the scenario's ``sensors.noise`` (``{}``
    that noise as it is, zero if the scenario has none). Without the factor one level, :data:`SCENARIO_LEVEL`."""
    base = scenario.sensors.noise
    if levels is None:
        return {SCENARIO_LEVEL: base}
    noises = {}
    for name, changes in levels.items():
        if changes is None:
            noises[name] = None
            continue
        try:
            noises[name] = SensorNoise.model_validate(_deep_merge(base.model_dump() if base else {}, changes))
        except ValidationError as error:
            details = error.errors(include_url=False)
            first = _format_error(details[0]).replace(
                "unknown key (not part of the scenario schema)",
                "unknown key (a noise level has seed, displacement, velocity, acceleration; each density, bias)")
            more = f" (and {len(details) - 1} more problem(s))" if len(details) > 1 else ""
            raise ScenarioError(f"{source}: factors.noise.{name}.{first}{more}") from None
    return noises


def crossing_noise_seeds(study_seed: int, level_seeds, crossings) -> np.ndarray:
    """The seeds of the crossings' noise realisations (each its ``sensors.noise.seed``): for crossing i of a level
    of seed s (0 for none) ``numpy.random.SeedSequence([study seed, s, i]).generate_state(1)[0]``, for every
    crossing at once (NumPy's mixing of three 32-bit words into a pool of four, then its first output word)."""
    words = [np.full(np.shape(crossings), study_seed, dtype=np.uint32), np.asarray(level_seeds, dtype=np.uint32),
             np.asarray(crossings, dtype=np.uint32)]
    constant = _SEED_INIT_A

    def hashmix(value):
        nonlocal constant
        value = value ^ np.uint32(constant)
        constant = constant * _SEED_MULT_A & 0xFFFFFFFF
        value = value * np.uint32(constant)
        return value ^ (value >> np.uint32(16))

    pool = [hashmix(word) for word in words] + [hashmix(np.zeros_like(words[0]))]
    for source in range(4):
        for target in range(4):
            if source != target:
                mixed = np.uint32(_SEED_MIX_L) * pool[target] - np.uint32(_SEED_MIX_R) * hashmix(pool[source])
                pool[target] = mixed ^ (mixed >> np.uint32(16))
    value = (pool[0] ^ np.uint32(_SEED_INIT_B)) * np.uint32(_SEED_INIT_B * _SEED_MULT_B & 0xFFFFFFFF)
    return (value ^ (value >> np.uint32(16))).astype(np.int64)


#: NumPy's SeedSequence constants (numpy/random/bit_generator.pyx).
_SEED_INIT_A, _SEED_MULT_A, _SEED_INIT_B, _SEED_MULT_B = 0x43B0D7E5, 0x931E8875, 0x8B51F9DD, 0x58F38DED
_SEED_MIX_L, _SEED_MIX_R = 0xCA01F9DD, 0x4973F715


def load_study(path: str | Path) -> Study:
    """Read and validate a study file; every problem a one-line ScenarioError naming the file and the field."""
    path = Path(path)
    text, data = read_yaml_file(path, "study")
    return parse_study(data, text, path)


@dataclass(frozen=True)
class Crossings:
    """The labels of a range of a study's crossings (arrays, one entry per crossing)."""

    index: np.ndarray
    state_index: np.ndarray
    temperature_index: np.ndarray
    speed_m_s: np.ndarray
    seed: np.ndarray
    temperature_c: np.ndarray
    state_names: list[str]
    noise_index: np.ndarray
    noise_seed: np.ndarray
    noise_names: list[str]
    vehicle_index: np.ndarray
    vehicle_names: list[str]

    @property
    def state_name(self) -> np.ndarray:
        return np.asarray(self.state_names, dtype=str)[self.state_index]

    @property
    def noise_name(self) -> np.ndarray:
        return np.asarray(self.noise_names, dtype=str)[self.noise_index]

    @property
    def vehicle_name(self) -> np.ndarray:
        return np.asarray(self.vehicle_names, dtype=str)[self.vehicle_index]

    def __len__(self) -> int:
        return self.index.size


def study_crossings(study: Study, start: int = 0, stop: int | None = None) -> Crossings:
    """Crossings ``start``..``stop`` of the study: the full factorial in the order state (slowest), temperature,
    vehicle, speed, road profile, noise level (fastest); or crossing i's levels drawn (uniformly): row
    i % :data:`SAMPLE_ROWS` of ``default_rng([seed, i // SAMPLE_ROWS]).integers(0, levels, (SAMPLE_ROWS, 6))``
    (levels: each factor's count in that order). Each crossing's noise seed is :func:`crossing_noise_seeds`."""
    factors = study.spec.factors
    stop = study.crossing_count if stop is None else stop
    index = np.arange(start, stop, dtype=np.int64)
    sizes = np.array([len(study.states), study.temperature_levels, len(study.vehicles), len(factors.speed_m_s),
                      factors.road_profiles, len(study.noises)])
    if study.spec.crossings == "full_factorial":
        levels = np.stack(np.unravel_index(index, tuple(sizes)), axis=1) if index.size else np.zeros((0, 6), int)
    else:
        rows = [np.random.default_rng([study.spec.seed, group]).integers(0, sizes, (SAMPLE_ROWS, sizes.size))
                for group in range(start // SAMPLE_ROWS, -(-stop // SAMPLE_ROWS))]
        first = start // SAMPLE_ROWS * SAMPLE_ROWS
        levels = np.concatenate(rows)[start - first:stop - first] if rows else np.zeros((0, 6), np.int64)
    state, temperature, vehicle, speed, profile, noise = levels.T
    level_seeds = np.array([0 if level is None else level.seed for level in study.noises.values()], dtype=np.int64)
    noise_seeds = crossing_noise_seeds(study.spec.seed, level_seeds[noise], index)
    names = study.state_names
    if study.temperatures_c is None:
        temperatures = np.array([study.states[n].bridge.temperature.deck_c for n in names])[state]
    else:
        temperatures = np.asarray(study.temperatures_c)[temperature]
    return Crossings(index, state.astype(np.int64), temperature.astype(np.int64),
                     np.asarray(factors.speed_m_s, dtype=float)[speed],
                     (study.spec.seed + profile).astype(np.int64), temperatures.astype(float), names,
                     noise.astype(np.int64), noise_seeds, study.noise_names, vehicle.astype(np.int64),
                     study.vehicle_names)


# --- the models, per process -------------------------------------------------------------------------------

_MODELS: OrderedDict = OrderedDict()
_MODEL_CACHE = 16
_BLAS_LIMIT = None


def crossing_model(study: Study, state_index: int, temperature_index: int, vehicle_index: int = 0):
    """The crossing model of a (state, temperature) bridge with a vehicle level, built by
    :func:`checked_crossing_model` once per process (the last :data:`_MODEL_CACHE` kept)."""
    from vbi.preflight import checked_crossing_model

    name, vehicle = study.state_names[state_index], study.vehicle_names[vehicle_index]
    key = (study.key, name, temperature_index, vehicle)
    if key in _MODELS:
        _MODELS.move_to_end(key)
        return _MODELS[key]
    scenario = study.crossing_scenario(name, temperature_index, vehicle)
    model = checked_crossing_model(scenario, f"{study.path}: factors.state.{name}", study.speeds_m_s,
                                   speed_option="factors.speed_m_s")
    _MODELS[key] = model
    while len(_MODELS) > _MODEL_CACHE:
        _MODELS.popitem(last=False)
    return model


def _sample_count(study: Study, model, speed_m_s: float) -> int:
    from vbi_common.crossing import plan_traffic

    own = plan_traffic(model.scenario, model.motions(speed_m_s)).own_step_count
    return own // study.scenario.sensor_decimation + 1


def _sample_rows(result, decimation: int) -> dict[str, np.ndarray]:
    """A crossing's channels at the sensor rate: name -> (samples, channels); the point response computed at the
    sensor samples only (row by row the same values as ``result.point_response()``)."""
    from bridge_sim.response import point_response

    response = point_response(result.model.modal_model, result.modal_states[::decimation],
                              result.modal_forces[::decimation], result.model.point_shapes)
    (accelerations,) = result.vehicle_accelerations.values()
    return {
        "displacement": response.displacement_m,
        "velocity": response.velocity_m_s,
        "acceleration": response.acceleration_m_s2,
        "tyre_loads": -result.tyre_loads_n[::decimation],
        "contact_displacement": result.deflection_under_tyres_m[::decimation],
        "vehicle_acceleration": accelerations[::decimation],
    }


def _measured(channels: dict[str, np.ndarray], noise: SensorNoise | None, seed: int,
              scenario: Scenario) -> dict[str, np.ndarray]:
    """The sensor channels as the sensors measure them: :func:`sensor_noise` with ``sensors.noise.seed`` = ``seed``
    added to the displacement, velocity and acceleration; a quantity with density and bias 0 is left exact."""
    if noise is None:
        return channels
    ids = [point.id for point in scenario.sensor_points]
    count = channels["displacement"].shape[0]
    series = sensor_noise(noise.model_copy(update={"seed": seed}), scenario.sensors.sample_rate_hz, ids, count)
    measured = dict(channels)
    for quantity in SENSOR_QUANTITIES:
        spec = getattr(noise, quantity)
        if spec.density or spec.bias:
            measured[quantity] = channels[quantity] + np.stack([series[i, quantity] for i in ids], axis=1)
    return measured


_STORES: OrderedDict = OrderedDict()
_STORE_CACHE = 4
#: The arrays a block writes.
_BLOCK_ARRAYS = (*SERIES, "valid_samples", "error", "completed")


#: The file of a store that names the run writing it (:func:`run_study`): its tasks write only while it does.
RUN_ID_FILE = "vbi_run_id"


@dataclass(frozen=True)
class BlockWriteFailure:
    """A block's outcome when its store could not be written (a full disk, ...): the operating system's error."""

    message: str

    def __len__(self) -> int:
        return 0


def _own_store(store: str, run_id: str | None) -> bool:
    """The store at ``store`` is still the one of run ``run_id`` (always, without a run id): its
    :data:`RUN_ID_FILE` names it. A store removed, made again by another run, or whose run was interrupted is not."""
    if run_id is None:
        return True
    try:
        return (Path(store) / RUN_ID_FILE).read_text() == run_id
    except OSError:
        return False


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
    arrays = {name: group[name] for name in (*_BLOCK_ARRAYS, "time_s")}
    _STORES[key] = arrays
    while len(_STORES) > _STORE_CACHE:
        _STORES.popitem(last=False)
    return arrays


def dataset_block(study: Study, store: str, block: int, run_id: str | None = None) -> list[tuple[int, str]]:
    """The task: solve block ``block``'s crossings one by one and write their region of every time series into
    the Zarr store at ``store`` (aligned to its chunks), then ``error`` and ``valid_samples``, then ``completed``.
    A crossing that fails is NaN, its error recorded and not completed. Returns (crossing, error or ""). With a
    ``run_id``, the store is checked to be that run's (:func:`_own_store`) before the block, before each crossing
    and before each array is written: a task of a run that ended (interrupted, its store removed or made again)
    stops and writes nothing (returns ``[]``). A store that cannot be written (a full disk) gives a
    :class:`BlockWriteFailure`."""
    global _BLAS_LIMIT
    from vbi.coupling import solve_crossings
    from vbi_common.threads import single_threaded_blas

    if _BLAS_LIMIT is None:
        _BLAS_LIMIT = single_threaded_blas()
    span = study.block(block)
    if not _own_store(store, run_id):
        return []
    crossings = study_crossings(study, span.start, span.stop)
    group = _store_arrays(study, store)
    samples = group["time_s"].shape[0]
    decimation = study.scenario.sensor_decimation
    arrays = {name: np.full((len(span), samples, group[name].shape[2]), np.nan, dtype=SERIES_DTYPE)
              for name in SERIES}
    valid = np.zeros(len(span), dtype=np.int64)
    errors = [""] * len(span)
    outcomes = []
    for row in range(len(span)):
        if not _own_store(store, run_id):
            return []
        try:
            model = crossing_model(study, int(crossings.state_index[row]), int(crossings.temperature_index[row]),
                                   int(crossings.vehicle_index[row]))
            (result,) = solve_crossings(model, [float(crossings.speed_m_s[row])], seeds=[int(crossings.seed[row])],
                                        road_surface="rough")
            noise = study.noises[study.noise_names[int(crossings.noise_index[row])]]
            channels = _measured(_sample_rows(result, decimation), noise, int(crossings.noise_seed[row]),
                                 study.scenario)
            count = next(iter(channels.values())).shape[0]
            if count > samples:
                raise RuntimeError(f"{count} samples, more than the store's {samples}")
            for name, values in channels.items():
                arrays[name][row, :count] = values
            valid[row] = count
        except Exception as error:  # noqa: BLE001 (recorded in the store, reported by run_study)
            for values in arrays.values():
                values[row] = np.nan
            valid[row] = 0
            message = (str(error).strip().splitlines() or [""])[0]
            errors[row] = f"{type(error).__name__}: {message}"[:500]
        outcomes.append((int(crossings.index[row]), errors[row]))
    region = slice(span.start, span.stop)
    written = {**arrays, "valid_samples": valid, "error": np.array(errors, dtype=str),
               "completed": np.array([not e for e in errors])}
    try:
        for name, values in written.items():  # completed last
            if not _own_store(store, run_id):
                return []
            group[name][region] = values
    except OSError as error:
        return BlockWriteFailure(f"{error.strerror or type(error).__name__} (errno {error.errno})"
                                 if error.errno else _write_error(error))
    return outcomes


def _write_error(error: BaseException) -> str:
    return (str(error).strip().splitlines() or [type(error).__name__])[0][:200]


# --- the store -------------------------------------------------------------------------------------------

def _ground_truth(study: Study, progress: bool | None = None) -> dict:
    """Every (state, temperature, vehicle) crossing model built (a bad one fails before anything is written) and,
    of what the crossings ran with: per state and temperature level (its own temperature without the factor) the
    bridge's modes (frequencies, damping, kinds, shapes at the points); per vehicle level its static tyre loads;
    the longest crossing's (at the slowest speed) sample count and times. A bar on stderr (tqdm's ``disable``:
    None on a terminal only) from :data:`PROGRESS_DELAY_S` on."""
    from tqdm import tqdm

    from vbi.ground_truth import modal_ground_truth
    from vbi.preflight import checked_crossing_model
    from vbi_common.crossing import plan_traffic

    points = study.scenario.sensor_points
    slowest = min(study.speeds_m_s)
    truths, static_loads = [], {}
    samples, times = 0, None
    total = len(study.states) * study.temperature_levels * len(study.vehicles)
    with tqdm(total=total, unit="model", desc="models", delay=PROGRESS_DELAY_S, dynamic_ncols=True,
              disable=None if progress is None else not progress) as bar:
        for name in study.state_names:
            row = []
            for level in range(study.temperature_levels):
                for vehicle in study.vehicle_names:
                    where = f"{study.path}: factors.state.{name}" if study.spec.factors.vehicle is None else \
                        f"{study.path}: factors.vehicle.{vehicle} (state {name})"
                    model = checked_crossing_model(study.crossing_scenario(name, level, vehicle), where,
                                                   study.speeds_m_s, speed_option="factors.speed_m_s")
                    bar.update()
                    if len(row) == level:
                        row.append(modal_ground_truth(model.modal_model, points, model.bridge_model_name))
                    static_loads.setdefault(vehicle, np.asarray(model.vehicle.static_tyre_loads_n, dtype=float))
                    count = _sample_count(study, model, slowest)
                    if count > samples:
                        plan = plan_traffic(model.scenario, model.motions(slowest))
                        samples = count
                        times = plan.times_s[: plan.own_step_count + 1][:: study.scenario.sensor_decimation]
            truths.append(row)
    return {"truths": truths, "samples": samples, "times": times, "tyres": model.tyre_names(),
            "dofs": list(model.vehicle.dof_names), "static_loads": [static_loads[v] for v in study.vehicle_names]}


def _padded(rows: list, width: int, fill=np.nan) -> np.ndarray:
    out = np.full((len(rows), width) + np.asarray(rows[0]).shape[1:], fill, dtype=float)
    for index, row in enumerate(rows):
        row = np.asarray(row, dtype=float)
        out[index, : row.shape[0]] = row
    return out


def _noisy(study: Study) -> bool:
    """Some crossing's series include sensor noise (a noise level with a density or bias)."""
    return any(noise is not None and any(getattr(noise, q).density or getattr(noise, q).bias
                                         for q in SENSOR_QUANTITIES) for noise in study.noises.values())


def store_attributes(study: Study) -> dict:
    from vbi.ground_truth import scenario_record, software_record

    return {"vbi_store": STORE_FORMAT, "study": study.text, "study_file": str(study.path),
            "scenario": scenario_record(study.scenario)["yaml"],
            "scenario_content_hash": study.scenario.content_hash(), "software": json.dumps(software_record()),
            "study_key": study.key, "sample_rate_hz": study.scenario.sensors.sample_rate_hz,
            "series_dtype": np.dtype(SERIES_DTYPE).name,
            "noise": "displacement, velocity and acceleration as measured: each crossing's noise level "
                     "(noise_name, noise_parameters) with its seed (noise_seed) added" if _noisy(study) else
                     "none: the time series are noise-free",
            "series_include_noise": _noisy(study),
            "acceleration_includes_gravity": False,  # a of `acceleration`; the logs' Imu streams carry a + g
            "description": study.spec.description}


def create_store(study: Study, path: str | Path, progress: bool | None = None) -> Path:
    """A new store at ``path`` for the study: coordinates, labels, ground truth and attributes, the time series
    NaN and nothing completed. Its size is checked against the free space first (:func:`check_store_space`), then
    every model is built (:func:`_ground_truth`: a bad one fails before anything is written); the store is made
    beside ``path`` and renamed into place, so ``path`` only ever holds a whole store. ``progress``: bars on
    stderr for the models and the labels (None: on a terminal), shown from :data:`PROGRESS_DELAY_S` on."""
    import zarr

    path = Path(path)
    check_store_space(study, path)
    truth = _ground_truth(study, progress)
    count, chunk, samples = study.crossing_count, study.chunk_crossings, truth["samples"]
    points = study.scenario.sensor_points
    rows = truth["truths"]  # per state, per temperature level
    modes = max(len(t["frequencies_hz"]) for row in rows for t in row)
    temporary = path.with_name(f".{path.name}.creating-{uuid.uuid4().hex[:8]}")
    try:
        group = zarr.open_group(str(temporary), mode="w-", zarr_format=3)
        group.attrs.update(store_attributes(study))

        def array(name, values, dims, units=None, description=None):
            values = np.asarray(values)
            created = group.create_array(name, shape=values.shape, dtype=values.dtype if values.dtype.kind != "U"
                                         else str, chunks=values.shape or (1,), dimension_names=dims)
            if values.size:
                created[...] = values
            created.attrs.update({key: text for key, text in (("units", units), ("description", description))
                                  if text})
            return created

        array("sample", np.arange(samples, dtype=np.int64), ("sample",))
        array("point", np.array([p.id for p in points], dtype=np.int64), ("point",))
        array("point_x_m", np.array([p.x_m for p in points]), ("point",), "m")
        array("point_y_m", np.array([p.y_m for p in points]), ("point",), "m")
        array("state", np.array(study.state_names, dtype=str), ("state",))
        array("mode", np.arange(1, modes + 1, dtype=np.int64), ("mode",))
        array("tyre", np.array(truth["tyres"], dtype=str), ("tyre",))
        array("dof", np.array(truth["dofs"], dtype=str), ("dof",))
        array("time_s", np.asarray(truth["times"], dtype=float), ("sample",), "s", "sample time from the crossing's "
              "start (its first axle on the deck)")
        array("state_parameters", np.array([json.dumps(study.spec.factors.state[n]) for n in study.state_names],
                                           dtype=str), ("state",), description="the state's bridge fields (JSON)")
        array("noise", np.array(study.noise_names, dtype=str), ("noise",))
        array("noise_parameters", np.array([json.dumps(None if n is None else n.model_dump())
                                            for n in study.noises.values()], dtype=str), ("noise",),
              description="the level's sensors.noise, merged over the scenario's (JSON; null: noise-free)")
        array("vehicle", np.array(study.vehicle_names, dtype=str), ("vehicle",))
        array("vehicle_model", np.array([study.vehicles[v]["model"] for v in study.vehicle_names], dtype=str),
              ("vehicle",), description="the vehicle level's model (seven_dof, linear, ...)")
        array("vehicle_parameters", np.array([json.dumps(study.vehicles[v]) for v in study.vehicle_names],
                                             dtype=str), ("vehicle",),
              description="the level's vehicle fields, merged over the scenario's (JSON)")
        array("vehicle_static_tyre_loads", np.stack(truth["static_loads"]), ("vehicle", "tyre"), "N",
              "static tyre load of the vehicle level at rest, down positive (the loads sum to its weight)")
        # the ground truth of what ran: per state, and per temperature level with the factor
        levels = study.temperatures_c is not None
        bridge = ("state", "temperature") if levels else ("state",)
        ran = "at each temperature level" if levels else "at the state's own deck temperature (temperature_c)"

        def per_bridge(per_level):
            values = np.stack([per_level(row) for row in rows])
            return values if levels else values[:, 0]

        if levels:
            array("temperature", np.asarray(study.temperatures_c), ("temperature",), "degC")
        array("state_frequencies_hz", per_bridge(lambda row: _padded([t["frequencies_hz"] for t in row], modes)),
              (*bridge, "mode"), "Hz", f"natural frequencies of the bridge the state's crossings ran on, {ran}")
        array("state_damping_ratios", per_bridge(lambda row: _padded([t["damping_ratios"] for t in row], modes)),
              (*bridge, "mode"), "1")
        array("state_mode_shapes", per_bridge(lambda row: _padded([np.asarray(t["shapes_at_points"]).T
                                                                   for t in row], modes)),
              (*bridge, "mode", "point"), "1", "mass-normalised mode shape at the points")
        array("state_mode_kinds", per_bridge(lambda row: np.array([list(t["kinds"]) + [""] * (modes - len(t["kinds"]))
                                                                   for t in row], dtype=str)), (*bridge, "mode"))
        _write_labels(group, study, progress)
        per_crossing = (chunk,)
        for name, (third, units, description) in SERIES.items():
            width = {"point": len(points), "tyre": len(truth["tyres"]), "dof": len(truth["dofs"])}[third]
            created = group.create_array(name, shape=(count, samples, width), dtype=SERIES_DTYPE,
                                         chunks=(chunk, samples, width), fill_value=np.nan,
                                         compressors=[SERIES_COMPRESSOR], dimension_names=("crossing", "sample", third))
            created.attrs.update({"units": units, "description": description})
        group.create_array("valid_samples", shape=(count,), dtype=np.int64, chunks=per_crossing, fill_value=0,
                           dimension_names=("crossing",)).attrs.update(
            {"description": "samples of the crossing's own window; later samples are NaN"})
        group.create_array("completed", shape=(count,), dtype=bool, chunks=per_crossing, fill_value=False,
                           dimension_names=("crossing",)).attrs.update(
            {"description": "the crossing's arrays are written (the completion mask)"})
        group.create_array("error", shape=(count,), dtype=str, chunks=per_crossing, fill_value="",
                           dimension_names=("crossing",)).attrs.update(
            {"description": "empty, or why the crossing failed (it is then not completed)"})
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            zarr.consolidate_metadata(str(temporary))
        os.rename(temporary, path)
    except BaseException:
        shutil.rmtree(temporary, ignore_errors=True)
        raise
    return path


def _labels(study: Study, crossings: Crossings) -> dict:
    """The labels of a range of crossings: name -> (values, units, description)."""
    labels = {
        "crossing": (crossings.index, None, None),
        "state_name": (crossings.state_name, None, None),
        "state_index": (crossings.state_index, None, None),
        "speed_m_s": (crossings.speed_m_s, "m/s", None),
        "seed": (crossings.seed, None, "road profile seed"),
        "temperature_c": (crossings.temperature_c, "degC", "deck temperature"),
        "noise_name": (crossings.noise_name, None, None),
        "noise_index": (crossings.noise_index, None, None),
        "noise_seed": (crossings.noise_seed, None, "the seed of the crossing's noise (its sensors.noise.seed)"),
        "vehicle_name": (crossings.vehicle_name, None, None),
        "vehicle_index": (crossings.vehicle_index, None, None),
    }
    if study.temperatures_c is not None:
        labels["temperature_index"] = (crossings.temperature_index, None, "index of temperature_c in temperature")
    return labels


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
            for name, (values, units, description) in _labels(study, study_crossings(study, start, stop)).items():
                if name not in arrays:
                    arrays[name] = group.create_array(name, shape=(count,), chunks=(step,),
                                                      dtype=str if values.dtype.kind == "U" else values.dtype,
                                                      dimension_names=("crossing",))
                    arrays[name].attrs.update({key: text for key, text in (("units", units),
                                                                           ("description", description)) if text})
                arrays[name][start:stop] = values
            bar.update(stop - start)


def check_store(study: Study, path: str | Path) -> None:
    """InputError unless ``path`` is a store this study made (the same study text and scenario content)."""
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
    """The store's ``completed`` array (:func:`stored_array`)."""
    return np.asarray(stored_array(path, "completed", "its completion mask"), dtype=bool)


def stored_array(path: str | Path, name: str, what: str) -> np.ndarray:
    """The store's array ``name``; InputError naming ``--resume`` and ``what`` should it be unreadable (a damaged
    chunk)."""
    import zarr

    try:
        return zarr.open_group(str(path), mode="r")[name][...]
    except Exception as error:  # noqa: BLE001 (whatever zarr or its codec raises on damaged bytes)
        raise InputError(f"--resume: {path}: {what} ({name}) is unreadable ({type(error).__name__}: "
                         f"{_write_error(error)[:120]}); the store is damaged: remove it and run the study "
                         "again") from None


def pending_blocks(study: Study, path: str | Path) -> list[int]:
    """The blocks with a crossing not completed."""
    completed = completed_mask(path)
    done = np.zeros(study.block_count * study.chunk_crossings, dtype=bool)
    done[: completed.size] = completed
    done[completed.size:] = True
    return [int(b) for b in np.flatnonzero(~done.reshape(study.block_count, -1).all(axis=1))]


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
    """The store path checked before any work: its folder writable; an existing path refused without resume."""
    from vbi_common.files import check_output_folder

    text = str(path)
    if not text.strip():
        raise InputError("--out: must name a store folder, got ''")
    path = Path(path)
    check_output_folder(path.parent if str(path.parent) else Path("."), "--out")
    if path.exists() and not resume:
        raise InputError(f"--out: {text} already exists; give --resume to continue its study, or another path")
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


def _write_run_id(store: Path) -> str:
    """A new run id written to the store's :data:`RUN_ID_FILE` (replaced atomically): the run's own tasks write."""
    run_id = uuid.uuid4().hex
    temporary = store / f".{RUN_ID_FILE}-{run_id[:8]}"
    temporary.write_text(run_id)
    os.replace(temporary, store / RUN_ID_FILE)
    return run_id


def _end_run(store: Path) -> None:
    """The store belongs to no run any more: a task still running writes nothing (:func:`_own_store`)."""
    with contextlib.suppress(OSError):
        (store / RUN_ID_FILE).unlink()


def _io_error(error: OSError, path: Path) -> InputError:
    reason = error.strerror or type(error).__name__
    return InputError(f"--out: cannot write {path}: {reason}{f' (errno {error.errno})' if error.errno else ''}; "
                      "make room (or fix the folder) and run again with --resume")


def run_study(study: Study, path: str | Path, scheduler: str | None = None, workers: int | None = None,
              resume: bool = False, progress: bool = True, client=None,
              scheduler_timeout_s: float | None = None) -> DatasetRun:
    """Create the study's store at ``path`` (or, with ``resume``, reopen the one the same study made; a missing
    one is created) and run every block not complete on the execution layer (:func:`vbi.execution.run_tasks`;
    ``workers`` is ignored with ``scheduler``, which must answer within ``scheduler_timeout_s``; ``client``, a
    connected Client, replaces both). Every run writes a new run id into the store and its tasks write only while
    the store names it (:func:`dataset_block`). Ctrl-C at any moment (cluster start, store creation, the run)
    returns with ``interrupted`` set, after the running tasks were told to stop and waited for (bounded) and
    before the lock is released; the store then holds what completed (counted from its mask), and ``resume``
    finishes it. A store that cannot be written (a full disk) is an InputError naming ``--out``."""
    from vbi.execution import SCHEDULER_TIMEOUT_S, check_scheduler_address, check_workers, dask_client, run_tasks
    from vbi_common.files import OutputLock

    start = time.perf_counter()
    path = check_out(path, resume)
    if scheduler is not None:
        scheduler = check_scheduler_address(scheduler)
    if workers is not None:
        check_workers(workers)
    store = str(path.resolve())
    blocks: list[int] = []
    before = 0
    interrupted = False
    with OutputLock(path, "--out"):
        try:
            # closed before the store is read and the lock released: the tasks stopped, the cluster closed
            with contextlib.ExitStack() as stack:
                exists = path.exists()
                if exists:
                    check_store(study, path)
                blocks = pending_blocks(study, path) if exists else list(range(study.block_count))
                if not exists:
                    check_store_space(study, path)  # before a cluster starts
                if blocks and client is None:  # reach the cluster before anything is written
                    client = stack.enter_context(dask_client(scheduler, workers,
                                                             scheduler_timeout_s or SCHEDULER_TIMEOUT_S))
                if not exists:
                    _create_store(study, path, progress)
                before = int(np.count_nonzero(completed_mask(store)))
                if blocks:
                    run_id = _write_run_id(path)
                    stack.callback(_end_run, path)
                    tasks = ((study, store, block, run_id) for block in blocks)
                    # the key names the study, the store and the run: two runs of one study into two stores (or
                    # one after the other into one) on one cluster never share a task
                    where = hashlib.sha256(store.encode()).hexdigest()[:12]
                    keys = (f"vbi-dataset-{study.key}-{where}-{run_id[:12]}-block-{block}" for block in blocks)
                    outcomes = stack.enter_context(contextlib.closing(run_tasks(
                        dataset_block, tasks, keys, progress=progress,
                        total=sum(len(study.block(b)) for b in blocks), size=len, description="dataset",
                        unit="crossing", client=client, on_cancel=lambda: _end_run(path))))
                    for _, outcome in outcomes:
                        if isinstance(outcome, BlockWriteFailure):
                            raise InputError(f"--out: cannot write {path}: {outcome.message}; make room and run "
                                             "again with --resume")
        except KeyboardInterrupt:
            interrupted = True
        except OSError as error:
            raise _io_error(error, path) from None
        exists = (path / "zarr.json").exists()
        mask = completed_mask(store) if exists else np.zeros(0, dtype=bool)
        completed = int(np.count_nonzero(mask))
        errors, missing = {}, 0
        if exists:
            error_text = stored_array(store, "error", "its crossings' errors")
            errors = {int(i): str(error_text[i]) for i in np.flatnonzero(error_text != "")}
            if not interrupted:  # every crossing of a block that ran is completed or names its error: never a gap
                ran = np.zeros(mask.size, dtype=bool)
                for block in blocks:
                    span = study.block(block)
                    ran[span.start:span.stop] = True
                missing = int(np.count_nonzero(ran & ~mask & (error_text == "")))
    solved = max(0, completed - before) + len(errors)
    return DatasetRun(path, study.crossing_count, completed, len(errors), solved, study.block_count - len(blocks),
                      time.perf_counter() - start, interrupted, errors, missing)
