"""What travels with the data: the scenario as loaded, the run's parameters, the software version and the bridge
state's modal ground truth, as the key-value records a log (MCAP Metadata) or an export (metadata.json) carries.

Every value is a string (MCAP Metadata holds strings): the scenario as YAML, everything else as JSON.
"""

from __future__ import annotations

import json
from importlib import metadata

import numpy as np
import yaml

from vbi_common.scenario import Scenario

SCENARIO, RUN, SOFTWARE, GROUND_TRUTH = "vbi.scenario", "vbi.run", "vbi.software", "vbi.ground_truth"


def software_record() -> dict[str, str]:
    try:
        version = metadata.version("vbi")
    except metadata.PackageNotFoundError:
        version = "unknown"
    return {"name": "vbi", "version": version}


def scenario_record(scenario: Scenario) -> dict[str, str]:
    """The validated scenario, every default filled in, as YAML, with its content hash."""
    return {"name": scenario.name, "content_hash": scenario.content_hash(),
            "yaml": yaml.safe_dump(scenario.model_dump(mode="json"), sort_keys=False)}


def modal_ground_truth(model, points, bridge_model: str) -> dict:
    """The state's modes: frequencies (Hz), damping ratios, kinds and mass-normalised shapes at the sensor points
    (points x modes), with the model that produced them."""
    shapes = model.shapes([p.x_m for p in points], [p.y_m for p in points])
    return {"bridge_model": bridge_model, "frequencies_hz": np.asarray(model.modal_frequencies_hz).tolist(),
            "damping_ratios": np.asarray(model.damping_ratios).tolist(), "kinds": list(model.kinds),
            "point_ids": [p.id for p in points], "shapes_at_points": shapes.tolist()}


def json_record(values: dict) -> dict[str, str]:
    """Key-value strings: each value as JSON."""
    return {key: json.dumps(value) for key, value in values.items()}


def decoded(records: dict[str, dict[str, str]]) -> dict[str, dict]:
    """The records of a log back as values: the scenario's YAML parsed, JSON values decoded."""
    result = {}
    for name, data in records.items():
        if name == SCENARIO:
            result[name] = {**data, "yaml": yaml.safe_load(data["yaml"])}
        elif name in (RUN, GROUND_TRUTH):
            result[name] = {key: json.loads(value) for key, value in data.items()}
        else:
            result[name] = dict(data)
    return result


def _shown(value) -> str:
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(f"{v:g}" for v in value) + "]"
    return f"{value:g}" if isinstance(value, float) else str(value)


def _points_difference(points, baseline_points) -> str | None:
    if len(points) != len(baseline_points):
        return f"{len(points)} sensor points against {len(baseline_points)}"
    for mine, theirs in zip(points, baseline_points):
        if (mine.id, mine.x_m, mine.y_m) != (theirs.id, theirs.x_m, theirs.y_m):
            return (f"sensor point {mine.id} at ({mine.x_m:g}, {mine.y_m:g}) m against point {theirs.id} at "
                    f"({theirs.x_m:g}, {theirs.y_m:g}) m")
    return None


def baseline_differences(scenario: Scenario, baseline: Scenario) -> tuple[list[str], list[str]]:
    """What separates a state from the baseline it is compared with (``vbi modes --baseline``): the deck's
    geometry and the sensor points, which make the comparison meaningless (first list), and the other deck data,
    which change the frequencies beside the state (second list). Each entry names the field, the scenario's value
    first."""
    deck, other = scenario.bridge, baseline.bridge
    refused = [f"bridge.{name} {_shown(getattr(deck, name))} against {_shown(getattr(other, name))}"
               for name in ("span_lengths_m", "width_m") if getattr(deck, name) != getattr(other, name)]
    points = _points_difference(scenario.sensor_points, baseline.sensor_points)
    if points and not refused:
        refused.append(points)
    noted = [f"bridge.{name} {_shown(getattr(deck, name))} against {_shown(getattr(other, name))}"
             for name in ("thickness_m", "youngs_modulus_pa", "poisson_ratio", "orthotropy", "mass_per_area_kg_m2")
             if getattr(deck, name) != getattr(other, name)]
    basis, base = deck.modal_basis, other.modal_basis
    if basis != base:
        noted.append(f"bridge.modal_basis {basis.longitudinal_terms} x {basis.transverse_terms} terms, {basis.modes} "
                     f"modes against {base.longitudinal_terms} x {base.transverse_terms}, {base.modes} (--terms IxJ "
                     "solves both in one basis)")
    return refused, noted
