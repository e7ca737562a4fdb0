"""The factor that changes the sensors: levels of sensor noise (``sensors.noise``), each crossing with its own
realisation."""

from __future__ import annotations

import json
from typing import Annotated

import numpy as np
from pydantic import Field, ValidationError

from vbi.study.factor import LEVEL_NAME, SCENARIO_LEVEL, CrossingRun, NamedFactor, NamedLevel, StudyContext, deep_merge
from vbi_common.scenario import SensorNoise, validation_error
from vbi_common.sensor_noise import noisy_quantities

#: Most noise levels of a study.
MAX_NOISE_LEVELS = 1000

#: NumPy's SeedSequence constants (numpy/random/bit_generator.pyx).
_SEED_INIT_A, _SEED_MULT_A, _SEED_INIT_B, _SEED_MULT_B = 0x43B0D7E5, 0x931E8875, 0x8B51F9DD, 0x58F38DED
_SEED_MIX_L, _SEED_MIX_R = 0xCA01F9DD, 0x4973F715


def crossing_noise_seeds(study_seed: int, level_seeds, crossings) -> np.ndarray:
    """The seeds of the crossings' noise realisations (each its ``sensors.noise.seed``).

    For crossing i of a level of seed s (0 for none) ``numpy.random.SeedSequence([study seed, s,
    i]).generate_state(1)[0]``, for every crossing at once (NumPy's mixing of three 32-bit words into a pool of
    four, then its first output word).

    Parameters
    ----------
    study_seed : int
        The study's ``seed``.
    level_seeds : array_like of int
        Each crossing's noise level seed.
    crossings : array_like of int
        The crossings' indices.

    Returns
    -------
    numpy.ndarray
        One int64 seed per crossing.
    """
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


def _level_noise(base: SensorNoise | None, changes: dict, where: str) -> SensorNoise:
    try:
        return SensorNoise.model_validate(deep_merge(base.model_dump() if base else {}, changes))
    except ValidationError as error:
        raise validation_error(error, where, "unknown key (a noise level has seed, displacement, velocity, "
                               "acceleration; each density, bias)", separator=".") from None


class NoiseFactor(NamedFactor):
    """``noise``: each level's sensor noise, ``null`` none or a mapping merged over the scenario's
    ``sensors.noise`` (``{}`` that noise as it is, zero if the scenario has none). Left out: one level,
    :data:`SCENARIO_LEVEL`, the scenario's own. Crossing i's realisation has the seed of
    :func:`crossing_noise_seeds` (label ``noise_seed``)."""

    name, plural, changes, level_noun = "noise", "noise levels", "noise", "a noise level name"
    parameters_description = "the level's sensors.noise, merged over the scenario's (JSON; null: noise-free)"

    def field(self):
        return dict[Annotated[str, Field(pattern=LEVEL_NAME)], dict | None] | None, \
            Field(None, min_length=1, max_length=MAX_NOISE_LEVELS)

    def parse(self, value: dict | None, context: StudyContext) -> tuple:
        base = context.scenario.sensors.noise
        if value is None:
            return (NamedLevel(SCENARIO_LEVEL, base),)
        return tuple(NamedLevel(name, None if changes is None else
                      _level_noise(base, changes, f"{context.source}: factors.noise.{name}"))
                     for name, changes in value.items())

    def parameters(self, value: SensorNoise | None) -> str:
        return json.dumps(None if value is None else value.model_dump())

    def apply(self, run: CrossingRun, level: NamedLevel, labels) -> CrossingRun:
        return run.with_changes(noise=level.value, noise_seed=int(labels["noise_seed"]))

    def labels(self, levels: tuple, crossings) -> dict:
        index = crossings.levels[self.name]
        level_seeds = np.array([0 if noise is None else noise.seed for _, noise in levels], dtype=np.int64)
        seeds = crossing_noise_seeds(crossings.study_seed, level_seeds[index], crossings.index)
        return {**super().labels(levels, crossings),
                "noise_seed": (seeds, None, "the seed of the crossing's noise (its sensors.noise.seed)")}

    def attributes(self, levels: tuple) -> dict:
        noisy = any(noisy_quantities(noise) for _, noise in levels)
        return {"noise": "displacement, velocity and acceleration as measured: each crossing's noise level "
                         "(noise_name, noise_parameters) with its seed (noise_seed) added" if noisy else
                         "none: the time series are noise-free",
                "series_include_noise": noisy}
