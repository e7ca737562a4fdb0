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
