"""The factor that changes the vehicle: variants of the scenario's ``vehicle:`` (masses, suspensions, another
model) with the same tyres and DOFs (the store's ``tyre`` and ``dof`` dimensions)."""

from __future__ import annotations

import json
from typing import Annotated

import numpy as np
from pydantic import Field

from vbi.study.factor import LEVEL_NAME, SCENARIO_LEVEL, NamedFactor, NamedLevel, StudyContext, deep_merge
from vbi_common.errors import ScenarioError
from vbi_common.scenario import parse_scenario

#: Most vehicle levels of a study.
MAX_VEHICLES = 1000


def _tyres_and_dofs(config, where: str) -> tuple[list[str], list[str]]:
    from vehicle_sim.models import vehicle_from_config

    try:
        vehicle = vehicle_from_config(config)
    except ValueError as error:
        raise ScenarioError(f"{where}: {error}") from None
    return [tyre.name for tyre in vehicle.tyres], list(vehicle.dof_names)


class VehicleFactor(NamedFactor):
    """``vehicle``: each level's ``vehicle:`` merged over the scenario's (mappings key by key, lists replaced; a
    variant of another ``model`` replaces it), validated as that scenario. Left out: one level,
    :data:`SCENARIO_LEVEL`, the scenario's own."""

    name, plural, changes, level_noun = "vehicle", "vehicles", "vehicle", "a vehicle name"
    parameters_description = "the level's vehicle fields, merged over the scenario's (JSON)"

    def field(self):
        return dict[Annotated[str, Field(pattern=LEVEL_NAME)], dict] | None, \
            Field(None, min_length=1, max_length=MAX_VEHICLES)

    def parse(self, value: dict | None, context: StudyContext) -> tuple:
        base = context.scenario.model_dump()
        if value is None:
            return (NamedLevel(SCENARIO_LEVEL, base["vehicle"]),)
        tyres, dofs = _tyres_and_dofs(context.scenario.vehicle, f"{context.source}: vehicle")
        levels = []
        for name, changes in value.items():
            where = f"{context.source}: factors.vehicle.{name}"
            own = changes if changes.get("model", base["vehicle"]["model"]) != base["vehicle"]["model"] else \
                deep_merge(base["vehicle"], changes)
            variant = parse_scenario({**base, "vehicle": own}, where)
            own_tyres, own_dofs = _tyres_and_dofs(variant.vehicle, where)
            if (own_tyres, own_dofs) != (tyres, dofs):
                raise ScenarioError(f"{where}: its tyres {own_tyres} and DOFs {own_dofs} must be the scenario "
                                    f"vehicle's, {tyres} and {dofs} (the store's tyre and dof dimensions)")
            levels.append(NamedLevel(name, variant.model_dump()["vehicle"]))
        return tuple(levels)

    def parameters(self, value: dict) -> str:
        return json.dumps(value)

    def scenario(self, data: dict, level: NamedLevel) -> dict:
        return {**data, "vehicle": level.value}

    def coordinates(self, levels: tuple, given: bool) -> dict:
        models = np.array([value["model"] for _, value in levels], dtype=str)
        return {**super().coordinates(levels, given),
                "vehicle_model": (models, ("vehicle",), None, "the vehicle level's model (seven_dof, linear, ...)")}
