"""A study's crossings: the full factorial of its factors' levels, or a seeded sample of them, and their labels
(each factor's :meth:`~vbi.study.factor.Factor.labels`)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from vbi.study.factor import CrossingRun, Labels

if TYPE_CHECKING:
    from vbi.study.schema import Study

#: Sampled crossings: crossing i's levels are row i % SAMPLE_ROWS of one generator's draw (:func:`study_crossings`).
SAMPLE_ROWS = 1024


@dataclass(frozen=True)
class Crossings:
    """A range of a study's crossings: their indices and, per factor, each crossing's level index (with the
    factors' levels and the study's seed, which the labels derive from)."""

    index: np.ndarray
    levels: dict[str, np.ndarray]
    factor_levels: Mapping[str, tuple]
    study_seed: int


def study_crossings(study: Study, start: int = 0, stop: int | None = None) -> Crossings:
    """Crossings ``start`` to ``stop`` of a study.

    The full factorial in registry order (the first factor slowest: state, temperature, vehicle, speed, road
    profile, noise level), or crossing i's levels drawn (uniformly): row i % :data:`SAMPLE_ROWS` of
    ``default_rng([seed, i // SAMPLE_ROWS]).integers(0, levels, (SAMPLE_ROWS, factors))`` (levels: each factor's
    count in that order).

    Parameters
    ----------
    study : Study
    start, stop : int
        The range of crossings (``stop`` None: to the last).

    Returns
    -------
    Crossings
    """
    stop = study.crossing_count if stop is None else stop
    index = np.arange(start, stop, dtype=np.int64)
    sizes = np.array(study.sizes)
    if study.spec.crossings == "full_factorial":
        levels = np.stack(np.unravel_index(index, tuple(sizes)), axis=1) if index.size else \
            np.zeros((0, sizes.size), int)
    else:
        rows = [np.random.default_rng([study.spec.seed, group]).integers(0, sizes, (SAMPLE_ROWS, sizes.size))
                for group in range(start // SAMPLE_ROWS, -(-stop // SAMPLE_ROWS))]
        first = start // SAMPLE_ROWS * SAMPLE_ROWS
        levels = np.concatenate(rows)[start - first:stop - first] if rows else np.zeros((0, sizes.size), np.int64)
    return Crossings(index, {factor.name: levels[:, column].astype(np.int64)
                             for column, factor in enumerate(study.factors)}, study.levels, study.spec.seed)


def crossing_labels(study: Study, crossings: Crossings) -> Labels:
    """The labels of ``crossings``: ``crossing`` and each factor's (:meth:`Factor.labels`).

    Parameters
    ----------
    study : Study
    crossings : Crossings

    Returns
    -------
    dict
        Name -> (values, units, description).
    """
    labels: Labels = {"crossing": (crossings.index, None, None)}
    for factor in study.factors:
        labels.update(factor.labels(study.levels[factor.name], crossings))
    return labels


def crossing_run(study: Study, crossings: Crossings, labels: Labels, row: int) -> CrossingRun:
    """What crossing ``row`` of ``crossings`` runs with: each factor's level applied in registry order."""
    run = CrossingRun()
    values = {name: column[row] for name, (column, _, _) in labels.items()}
    for factor in study.factors:
        run = factor.apply(run, study.levels[factor.name][int(crossings.levels[factor.name][row])], values)
    return run


def model_key(study: Study, crossings: Crossings, row: int) -> tuple[int, ...]:
    """The crossing model of crossing ``row``: its level indices of the model factors."""
    return tuple(int(crossings.levels[factor.name][row]) for factor in study.model_factors)
