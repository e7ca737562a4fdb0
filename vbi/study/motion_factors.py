"""The factors that change a crossing's motion: the vehicle's speed and the road profile under it."""

from __future__ import annotations

from typing import Annotated

import numpy as np
from pydantic import AfterValidator, BeforeValidator, Field

from vbi.study.factor import CrossingRun, Factor, StudyContext, distinct, ints_are_numbers
from vbi_common.errors import ScenarioError
from vbi_common.scenario_limits import MAX_SEED, MAX_SPEED_M_S, MIN_SPEED_M_S

#: Most speeds of a study.
MAX_SPEEDS = 10_000

Speed = Annotated[float, Field(allow_inf_nan=False)]


def _in_range(value: list[float]) -> list[float]:
    for speed in value:
        if not MIN_SPEED_M_S <= speed <= MAX_SPEED_M_S:
            raise ValueError(f"each speed must be {MIN_SPEED_M_S:g} to {MAX_SPEED_M_S:g} m/s, got {speed:g}")
    return value


class SpeedFactor(Factor):
    """``speed_m_s``: the vehicle's speed (required)."""

    name, plural, changes = "speed_m_s", "speeds", "motion"

    def field(self):
        return Annotated[list[Speed], BeforeValidator(ints_are_numbers), AfterValidator(distinct),
                         AfterValidator(_in_range)], Field(min_length=1, max_length=MAX_SPEEDS)

    def parse(self, value: list[float], context: StudyContext) -> tuple:
        return tuple(value)

    def apply(self, run: CrossingRun, level: float, labels) -> CrossingRun:
        return run.with_changes(speed_m_s=float(level))

    def speeds_m_s(self, levels: tuple, speeds_m_s: list[float]) -> list[float]:
        return list(levels)

    def labels(self, levels: tuple, crossings) -> dict:
        return {"speed_m_s": (np.asarray(levels, dtype=float)[crossings.levels[self.name]], "m/s", None)}


def road_seeds(seed: int, profiles: int, field: str = "road_profiles") -> range:
    """The seeds of ``profiles`` road profiles from ``seed``: ``seed`` to ``seed + profiles - 1`` (a study's and a
    campaign's).

    Parameters
    ----------
    seed : int
        The first profile's seed.
    profiles : int
        How many profiles.
    field : str
        The name of ``profiles`` in the message.

    Returns
    -------
    range

    Raises
    ------
    ValueError
        The last seed is above :data:`MAX_SEED` (the message names it and ``field``).
    """
    last_seed = seed + profiles - 1
    if last_seed > MAX_SEED:
        raise ValueError(f"the last profile's seed {last_seed:,} (seed + {field} - 1) is above {MAX_SEED:,}")
    return range(seed, seed + profiles)


class RoadProfilesFactor(Factor):
    """``road_profiles``: the number of rough road profiles, of seeds ``seed`` to ``seed + road_profiles - 1``
    (each level is its seed; required)."""

    name, plural, changes = "road_profiles", "road profiles", "motion"

    def field(self):
        return int, Field(ge=1, le=MAX_SEED)

    def count(self, value: int) -> int:
        return value

    def parse(self, value: int, context: StudyContext) -> tuple:
        try:
            return road_seeds(context.seed, value)
        except ValueError as error:
            raise ScenarioError(f"{context.source}: factors.road_profiles: {error}") from None

    def apply(self, run: CrossingRun, level: int, labels) -> CrossingRun:
        return run.with_changes(road_seed=int(level))

    def labels(self, levels: range, crossings) -> dict:
        return {"seed": ((levels.start + crossings.levels[self.name]).astype(np.int64), None, "road profile seed")}
