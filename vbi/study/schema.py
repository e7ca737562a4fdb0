"""The study file (docs/datasets.md): its schema, read and validated into a :class:`Study`, each factor of the
registry (:data:`vbi.study.registry.FACTORS`) parsing its own levels."""

from __future__ import annotations

import functools
import hashlib
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, create_model, field_validator

from vbi.study.factor import Factor, StudyContext, deep_merge
from vbi.study.size import DEFAULT_CHUNK_CROSSINGS, MAX_BLOCKS, StudySize, check_study_size, study_size
from vbi_common.errors import ScenarioError
from vbi_common.input_files import read_yaml_file
from vbi_common.scenario import Scenario, _format_error, load_scenario, parse_scenario
from vbi_common.scenario_limits import MAX_SEED

#: Most crossings of a study (a store of about 1.7 TB at the paper's scenario at 15-30 m/s; its size is checked
#: against the free space before the store is made, :func:`vbi.study.size.check_store_space`).
MAX_CROSSINGS = 10**7
#: Most (state, temperature) bridges and (state, temperature, vehicle) crossing models of a study (each built once
#: when the store is created).
MAX_BRIDGES = 1000
MAX_MODELS = 1000
MAX_CHUNK_CROSSINGS = 4096


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class StudyFile(_Strict):
    """The study file as written (docs/datasets.md); ``factors`` validated by :func:`factors_schema`."""

    scenario: str = Field(min_length=1)
    description: str = ""
    seed: int = Field(0, ge=0, le=MAX_SEED)
    crossings: Literal["full_factorial"] | Annotated[int, Field(ge=1, le=MAX_CROSSINGS)] = "full_factorial"
    factors: Any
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


@functools.cache
def factors_schema(factors: tuple[Factor, ...]) -> type[BaseModel]:
    """The schema of the study file's ``factors:``: one field per factor (:meth:`Factor.field`)."""
    return create_model("Factors", __base__=_Strict, **{factor.name: factor.field() for factor in factors})


@dataclass(frozen=True)
class Study:
    """A validated study: its file, text and content, the base scenario (its road rough), its factors (registry
    order) with their levels, and the names of the factors the file gives."""

    path: Path
    text: str
    spec: StudyFile
    scenario: Scenario
    factors: tuple[Factor, ...]
    levels: dict[str, tuple] = field(repr=False)
    given: frozenset[str]

    @property
    def sizes(self) -> tuple[int, ...]:
        """Each factor's number of levels, in registry order."""
        return tuple(len(self.levels[factor.name]) for factor in self.factors)

    @property
    def model_factors(self) -> list[Factor]:
        """The factors that change the scenario (its bridge or vehicle): one crossing model per combination."""
        return [factor for factor in self.factors if factor.changes in ("bridge", "vehicle")]

    def model_keys(self) -> Iterator[tuple[int, ...]]:
        """Every combination of the model factors' level indices, the last fastest."""
        return np.ndindex(*(len(self.levels[factor.name]) for factor in self.model_factors))

    def crossing_scenario(self, key: tuple[int, ...]) -> Scenario:
        """The scenario of the model ``key`` (:meth:`model_keys`): each model factor's level over the base."""
        data = self.scenario.model_dump()
        for factor, index in zip(self.model_factors, key):
            data = factor.scenario(data, self.levels[factor.name][index])
        return parse_scenario(data, self.model_source(key))

    def model_source(self, key: tuple[int, ...]) -> str:
        """The field a model's error names: its last named, given model factor's level (the others after it)."""
        named = [f"{factor.name}.{factor.names(self.levels[factor.name])[index]}"
                 for factor, index in zip(self.model_factors, key)
                 if factor.name in self.given and factor.names(self.levels[factor.name]) is not None]
        others = f" ({', '.join(name.replace('.', ' ', 1) for name in named[:-1])})" if len(named) > 1 else ""
        return f"{self.path}: factors.{named[-1]}{others}"

    @property
    def speeds_m_s(self) -> list[float]:
        """Every speed a crossing may run at (:meth:`Factor.speeds_m_s`)."""
        speeds: list[float] = []
        for factor in self.factors:
            speeds = factor.speeds_m_s(self.levels[factor.name], speeds)
        return speeds

    @property
    def crossing_count(self) -> int:
        if self.spec.crossings != "full_factorial":
            return int(self.spec.crossings)
        return math.prod(self.sizes)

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
        digest = hashlib.sha256(self.text.encode())
        digest.update(self.scenario.content_hash().encode())
        return digest.hexdigest()[:16]


def _study_error(error: ValidationError, source: str, factors: tuple[Factor, ...], within: tuple = ()) -> ScenarioError:
    """The first problem of ``error`` (at ``within`` in the study file) as one line naming the field."""
    details = [{**detail, "loc": (*within, *detail["loc"])} for detail in error.errors(include_url=False)]
    first = _format_error(details[0])
    nouns = {f"factors.{factor.name}.": factor.level_noun for factor in factors}
    noun = next((noun for prefix, noun in nouns.items() if first.startswith(prefix)), None)
    if noun is not None and details[0]["type"] == "string_pattern_mismatch":
        first = first.split(":", 1)[0].replace(".[key]", "") + f": {noun} must match [A-Za-z0-9_.-]{{1,64}}"
    first = first.replace("unknown key (not part of the scenario schema)", "unknown key (not part of the study schema)")
    more = f" (and {len(details) - 1} more problem(s))" if len(details) > 1 else ""
    return ScenarioError(f"{source}: {first}{more}")


def scenario_path(study_path: Path, text: str) -> Path:
    """The scenario a study (or timeline) file names: relative to that file, or a name in msg_config/."""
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


def named_scenario(file_path: Path, text: str, source: str) -> tuple[Path, Scenario]:
    """The scenario a study or timeline file names (:func:`scenario_path`), loaded; its errors as the file's
    ``scenario:`` field's."""
    found = scenario_path(file_path, text)
    try:
        return found, load_scenario(found)
    except ScenarioError as error:
        raise ScenarioError(f"{source}: scenario: {error}") from None


def _base_scenario(spec: StudyFile, path: Path, source: str) -> Scenario:
    """The study's scenario, of one vehicle, its road made rough (the road profiles are a factor)."""
    found, scenario = named_scenario(path, spec.scenario, source)
    if scenario.traffic is not None or scenario.vehicle is None:
        raise ScenarioError(f"{source}: scenario: {found} has a traffic; a study needs a scenario with one "
                            "vehicle: (its speeds are the factor speed_m_s)")
    if scenario.road.surface == "csv":
        raise ScenarioError(f"{source}: scenario: {found} has road.surface csv (one measured profile); a "
                            "study generates rough roads (factors.road_profiles): use smooth or rough")
    try:
        return parse_scenario(deep_merge(scenario.model_dump(), {"road": {"surface": "rough"}}), source)
    except ScenarioError as error:
        raise ScenarioError(f"{source}: scenario: its road cannot be made rough ({error})") from None


def _check_counts(factors: tuple[Factor, ...], counts: dict[str, int], spec: StudyFile, source: str) -> None:
    """Refuse, before any level is parsed, more bridges, crossing models or full-factorial crossings than allowed."""
    for kinds, what, limit in ((("bridge",), "bridges", MAX_BRIDGES),
                               (("bridge", "vehicle"), "crossing models", MAX_MODELS)):
        chosen = [factor for factor in factors if factor.changes in kinds]
        total = math.prod(counts[factor.name] for factor in chosen)
        if total > limit:
            shown = " x ".join(f"{counts[factor.name]} {factor.plural}" for factor in chosen)
            raise ScenarioError(f"{source}: factors: {shown} is {total:,} {what}, at most {limit:,} allowed")
    count = math.prod(counts.values())
    if spec.crossings == "full_factorial" and count > MAX_CROSSINGS:
        raise ScenarioError(f"{source}: crossings: the full factorial holds {count:,} crossings, at most "
                            f"{MAX_CROSSINGS:,} allowed (sample fewer: crossings: N)")


def parse_study(data: object, text: str, path: Path) -> Study:
    """Validate a study mapping read from a file.

    Parameters
    ----------
    data : object
        The study file's content (YAML).
    text : str
        The file's text (kept in the store: a resumed store must come from the same text).
    path : pathlib.Path
        The file (its scenario is found relative to it).

    Returns
    -------
    Study
        The study of the factors of :data:`vbi.study.registry.FACTORS`, its sizes checked
        (:func:`vbi.study.size.check_study_size`).

    Raises
    ------
    ScenarioError
        One line naming the file and the first bad field.
    """
    from vbi.study.registry import FACTORS

    factors = tuple(FACTORS)
    source = str(path)
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: the study must be a YAML mapping, got {type(data).__name__}")
    try:
        spec = StudyFile.model_validate(data)
    except ValidationError as error:
        raise _study_error(error, source, factors) from None
    try:
        values = factors_schema(factors).model_validate(spec.factors)
    except ValidationError as error:
        raise _study_error(error, source, factors, ("factors",)) from None
    scenario = _base_scenario(spec, path, source)
    values = {factor.name: getattr(values, factor.name) for factor in factors}
    _check_counts(factors, {factor.name: factor.count(values[factor.name]) for factor in factors}, spec, source)
    levels: dict[str, tuple] = {}
    for factor in factors:
        levels[factor.name] = factor.parse(values[factor.name], StudyContext(source, spec.seed, scenario, levels))
    given = frozenset(name for name, value in values.items() if value is not None)
    study = Study(path, text, spec, scenario, factors, levels, given)
    check_study_size(study, source)
    return study


def load_study(path: str | Path) -> Study:
    """Read and validate a study file.

    Parameters
    ----------
    path : str or pathlib.Path
        The study YAML file (docs/datasets.md).

    Returns
    -------
    Study

    Raises
    ------
    ScenarioError
        One line naming the file and the field, for every problem.
    """
    path = Path(path)
    text, data = read_yaml_file(path, "study")
    return parse_study(data, text, path)
