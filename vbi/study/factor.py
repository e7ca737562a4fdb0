"""What a study factor is: a named list of levels read from the study file's ``factors:``, what a level changes in
a crossing, and the labels (and per-level coordinates) it writes to the store.

The engine knows no factor by name: it iterates over the registry (:mod:`vbi.study.registry`), in its order.
A factor whose levels change the scenario (``changes`` "bridge" or "vehicle") defines the crossing model: one
model is built per combination of their levels. The others change the run of a crossing (``changes`` "motion":
speed, road; "noise": the sensors)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, Literal, NamedTuple

import numpy as np

from vbi_common.scenario import Scenario, SensorNoise

if TYPE_CHECKING:
    from vbi.study.design import Crossings

#: The level of a named factor the study file leaves out: the scenario's own (``vehicle:``, ``sensors.noise``).
SCENARIO_LEVEL = "scenario"
#: The pattern of a level's name (a state, a vehicle, a noise level).
LEVEL_NAME = r"^[A-Za-z0-9_.-]{1,64}$"

#: A label or coordinate as written: name -> (values, units, description), or with dimensions for a coordinate.
Labels = dict[str, tuple[np.ndarray, str | None, str | None]]
Coordinates = dict[str, tuple[np.ndarray, tuple[str, ...], str | None, str | None]]


@dataclass(frozen=True)
class CrossingRun:
    """What one crossing runs with besides its model: the vehicle's speed, the road profile's seed, and the sensor
    noise with the seed of its realisation (``noise`` None: noise-free)."""

    speed_m_s: float = float("nan")
    road_seed: int = 0
    noise: SensorNoise | None = None
    noise_seed: int = 0

    def with_changes(self, **changes) -> CrossingRun:
        """This run with the fields of ``changes`` replaced."""
        return replace(self, **changes)


@dataclass(frozen=True)
class StudyContext:
    """What a factor's levels are checked against: the study file (``source``), the study's seed, its base
    scenario (its road made rough) and the levels of the factors parsed before it (registry order)."""

    source: str
    seed: int
    scenario: Scenario
    levels: Mapping[str, tuple]


def deep_merge(base: dict, changes: dict) -> dict:
    """``changes`` over ``base``: mappings merged key by key, everything else (lists too) replaced."""
    merged = dict(base)
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = deep_merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def ints_are_numbers(value):
    """15 means 15.0 (YAML has no float literal without a point)."""
    if isinstance(value, list):
        return [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value]
    return value


def distinct(value):
    """The levels, refused if two are equal."""
    if value is not None and len(set(value)) != len(value):
        raise ValueError("levels must be distinct")
    return value


class NamedLevel(NamedTuple):
    """A level of a :class:`NamedFactor`: its name and its value."""

    name: str
    value: object


class Factor:
    """A study factor. Subclasses set the class attributes and override what their levels change.

    Attributes
    ----------
    name : str
        Its key under the study file's ``factors:``.
    plural : str
        Its levels in a message ("states": "2 states x 3 temperatures").
    changes : {"bridge", "vehicle", "motion", "noise"}
        What a level changes: the bridge or the vehicle of the crossing's scenario (and so its model), its motion
        (:meth:`apply`), or its sensors (:meth:`apply`).
    level_noun : str
        A level's name in a message ("a state name"), for factors whose levels are named.
    """

    name: str = ""
    plural: str = ""
    changes: Literal["bridge", "vehicle", "motion", "noise"] = "motion"
    level_noun: str = "a level name"

    def field(self) -> tuple[Any, Any]:
        """The schema of the factor's value in the study file: (annotation, pydantic ``Field``)."""
        raise NotImplementedError

    def count(self, value: object) -> int:
        """The number of levels of the study file's (validated) ``value``, before they are parsed."""
        return 1 if value is None else len(value)

    def parse(self, value: object, context: StudyContext) -> tuple:
        """The factor's levels from its validated ``value`` (None: left out of the file).

        Raises
        ------
        ScenarioError
            A level that contradicts the scenario or another factor, naming the field.
        """
        raise NotImplementedError

    def names(self, levels: tuple) -> list[str] | None:
        """The levels' names (the store's coordinate of this factor), or None for unnamed levels."""
        return None

    def dimension(self, levels: tuple, given: bool) -> str | None:
        """The store's dimension of this factor's levels (the ground truth's axis), or None."""
        return None

    def scenario(self, data: dict, level: object) -> dict:
        """The scenario mapping ``data`` changed by ``level`` (factors that change the bridge or the vehicle)."""
        return data

    def apply(self, run: CrossingRun, level: object, labels: Mapping[str, object]) -> CrossingRun:
        """The crossing's ``run`` changed by ``level`` (``labels``: the crossing's labels, by name)."""
        return run

    def speeds_m_s(self, levels: tuple, speeds_m_s: list[float]) -> list[float]:
        """The speeds a crossing may run at, given those of the factors before it."""
        return speeds_m_s

    def labels(self, levels: tuple, crossings: Crossings) -> Labels:
        """The labels of ``crossings`` this factor writes: name -> (per-crossing values, units, description)."""
        return {}

    def coordinates(self, levels: tuple, given: bool) -> Coordinates:
        """The per-level arrays this factor writes: name -> (values, dimensions, units, description)."""
        return {}

    def attributes(self, levels: tuple) -> dict:
        """The store attributes this factor writes."""
        return {}


class NamedFactor(Factor):
    """A factor of named levels (a mapping ``name: changes`` in the study file): each level a :class:`NamedLevel`;
    it writes the labels ``NAME_name`` and ``NAME_index`` and the coordinates ``NAME`` (the names) and
    ``NAME_parameters`` (each level's :meth:`parameters`, JSON)."""

    parameters_description: str = ""

    def names(self, levels: tuple) -> list[str]:
        return [name for name, _ in levels]

    def dimension(self, levels: tuple, given: bool) -> str | None:
        return self.name

    def parameters(self, value: object) -> str:
        """A level's value as the store's ``NAME_parameters`` holds it (JSON)."""
        raise NotImplementedError

    def labels(self, levels: tuple, crossings: Crossings) -> Labels:
        index = crossings.levels[self.name]
        return {f"{self.name}_name": (np.asarray(self.names(levels), dtype=str)[index], None, None),
                f"{self.name}_index": (index, None, None)}

    def coordinates(self, levels: tuple, given: bool) -> Coordinates:
        names = np.array(self.names(levels), dtype=str)
        parameters = np.array([self.parameters(value) for _, value in levels], dtype=str)
        return {self.name: (names, (self.name,), None, None),
                f"{self.name}_parameters": (parameters, (self.name,), None, self.parameters_description)}
