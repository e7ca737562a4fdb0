"""The factors that change the bridge: its state (damage, boundary conditions, any ``bridge:`` field) and its
deck temperature (E(T) of ``bridge.temperature``, which shifts the natural frequencies)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Annotated

import numpy as np
from pydantic import AfterValidator, BeforeValidator, Field

from vbi.study.factor import (
    LEVEL_NAME,
    Factor,
    NamedFactor,
    NamedLevel,
    StudyContext,
    deep_merge,
    distinct,
    ints_are_numbers,
)
from vbi_common.errors import ScenarioError
from vbi_common.scenario import Scenario, parse_scenario

#: Most bridge states and temperature levels of a study: each (state, temperature) bridge's modal model is built
#: once when the store is created.
MAX_STATES = 1000
MAX_TEMPERATURES = 1000

TemperatureC = Annotated[float, Field(ge=-100.0, le=100.0, allow_inf_nan=False)]


@dataclass(frozen=True)
class StateLevel:
    """A bridge state: its ``bridge:`` fields as the study file gives them and the scenario they make."""

    changes: dict
    scenario: Scenario


class StateFactor(NamedFactor):
    """``state``: each level's ``bridge:`` fields merged over the scenario's (required)."""

    name, plural, changes, level_noun = "state", "states", "bridge", "a state name"
    parameters_description = "the state's bridge fields (JSON)"

    def field(self):
        return dict[Annotated[str, Field(pattern=LEVEL_NAME)], dict], Field(min_length=1, max_length=MAX_STATES)

    def parse(self, value: dict, context: StudyContext) -> tuple:
        base = context.scenario.model_dump()
        points = [p.model_dump() for p in context.scenario.sensor_points]
        levels = []
        for name, changes in value.items():
            where = f"{context.source}: factors.state.{name}"
            try:
                bridge = deep_merge(base["bridge"], changes)
            except (TypeError, AttributeError):
                raise ScenarioError(f"{where}: must be a mapping of bridge fields") from None
            state = parse_scenario({**base, "bridge": bridge}, where)
            if [p.model_dump() for p in state.sensor_points] != points:
                raise ScenarioError(f"{where}: its sensor points differ from the scenario's (the default points "
                                    "follow the spans); give sensors.points in the scenario")
            levels.append(NamedLevel(name, StateLevel(changes, state)))
        return tuple(levels)

    def parameters(self, value: StateLevel) -> str:
        return json.dumps(value.changes)

    def scenario(self, data: dict, level: NamedLevel) -> dict:
        return {**data, "bridge": deep_merge(data["bridge"], level.value.changes)}


class TemperatureFactor(Factor):
    """``temperature_c``: the deck temperature of every state (left out: each state's own, one level None)."""

    name, plural, changes = "temperature_c", "temperatures", "bridge"

    def field(self):
        return Annotated[list[TemperatureC] | None, BeforeValidator(ints_are_numbers), AfterValidator(distinct)], \
            Field(None, min_length=1, max_length=MAX_TEMPERATURES)

    def parse(self, value: list[float] | None, context: StudyContext) -> tuple:
        if value is None:
            return (None,)
        for name, state in context.levels["state"]:
            where = f"{context.source}: factors.state.{name}"
            _check_deck(state, value, where)
            base = state.scenario.model_dump()
            moduli = {parse_scenario(self.scenario(base, level), f"{where} at temperature_c {level:g}")
                      .bridge.temperature.modulus_factor for level in value}
            if len(value) > 1 and len(moduli) == 1:
                raise ScenarioError(f"{where}: bridge.temperature.modulus_coefficient_per_c = 0: its {len(value)} "
                                    "factors.temperature_c levels give identical bridges (E does not change with "
                                    "the temperature); give it a coefficient (in the state or the scenario's "
                                    "bridge.temperature), or leave out temperature_c")
        return tuple(value)

    def dimension(self, levels: tuple, given: bool) -> str | None:
        return "temperature" if given else None

    def scenario(self, data: dict, level: float | None) -> dict:
        if level is None:
            return data
        return {**data, "bridge": deep_merge(data["bridge"], {"temperature": {"deck_c": level}})}

    def labels(self, levels: tuple, crossings) -> dict:
        index = crossings.levels[self.name]
        if levels[0] is None:
            own = [state.scenario.bridge.temperature.deck_c for _, state in crossings.factor_levels["state"]]
            return {"temperature_c": (np.array(own)[crossings.levels["state"]].astype(float), "degC",
                                      "deck temperature")}
        return {"temperature_c": (np.asarray(levels)[index].astype(float), "degC", "deck temperature"),
                "temperature_index": (index, None, "index of temperature_c in temperature")}

    def coordinates(self, levels: tuple, given: bool) -> dict:
        return {"temperature": (np.asarray(levels), ("temperature",), "degC", None)} if given else {}


def _check_deck(state: StateLevel, levels: list[float], where: str) -> None:
    """A state's own ``bridge.temperature.deck_c`` is refused beside a ``temperature_c`` factor unless it is the
    factor's only level: the factor sets every state's deck temperature (and replaces the scenario's)."""
    deck_c = state.scenario.bridge.temperature.deck_c
    if "deck_c" in state.changes.get("temperature", {}) and set(levels) != {deck_c}:
        shown = ", ".join(f"{level:g}" for level in levels[:5]) + (", ..." if len(levels) > 5 else "")
        raise ScenarioError(f"{where}: bridge.temperature.deck_c = {deck_c:g} contradicts factors.temperature_c "
                            f"[{shown}], which sets every state's deck temperature: leave deck_c out of the state, "
                            "or leave out temperature_c")
