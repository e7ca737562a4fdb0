"""A new study factor is one Factor in one file: a toy factor defined here (it scales each crossing's speed),
registered, run in a tiny study; its labels reach the store and its effect reaches the crossings (the crossing at
15 m/s scaled by 2 is the one at 30 m/s, bit for bit)."""

from __future__ import annotations

from typing import Annotated

import numpy as np
import pytest
import yaml
from pydantic import Field

from test.conftest import PAPER_SCENARIO
from vbi.study.factor import CrossingRun, Factor, StudyContext


class SpeedScaleFactor(Factor):
    """``speed_scale``: each crossing's speed multiplied by the level (a motion factor)."""

    name, plural, changes = "speed_scale", "speed scales", "motion"

    def field(self):
        return list[Annotated[float, Field(gt=0.0, le=4.0)]] | None, Field(None, min_length=1)

    def parse(self, value: list[float] | None, context: StudyContext) -> tuple:
        return (1.0,) if value is None else tuple(value)

    def apply(self, run: CrossingRun, level: float, labels) -> CrossingRun:
        return run.with_changes(speed_m_s=run.speed_m_s * level)

    def speeds_m_s(self, levels: tuple, speeds_m_s: list[float]) -> list[float]:
        return [speed * level for level in levels for speed in speeds_m_s]

    def labels(self, levels: tuple, crossings) -> dict:
        scale = np.asarray(levels)[crossings.levels[self.name]]
        speeds = np.asarray(crossings.factor_levels["speed_m_s"])[crossings.levels["speed_m_s"]]
        return {"speed_scale": (scale, "1", "the crossing's speed factor"),
                "scaled_speed_m_s": (speeds * scale, "m/s", "the speed the crossing ran at")}


@pytest.fixture
def speed_scale(monkeypatch):
    """The registry with the toy factor after the others."""
    import vbi.study.registry

    monkeypatch.setattr(vbi.study.registry, "FACTORS", [*vbi.study.registry.FACTORS, SpeedScaleFactor()])


def test_a_toy_factor_reaches_the_store_and_the_crossings(tmp_path, speed_scale):
    import zarr

    from vbi.study.schema import load_study
    from vbi.study.store import create_store
    from vbi.study.task import dataset_block

    study_path = tmp_path / "study.yaml"
    study_path.write_text(yaml.safe_dump({
        "scenario": str(PAPER_SCENARIO), "seed": 3, "chunk_crossings": 2,
        "factors": {"state": {"healthy": {}}, "speed_m_s": [15.0, 30.0], "road_profiles": 1,
                    "speed_scale": [1.0, 2.0]}}))
    study = load_study(study_path)
    assert study.crossing_count == 4 and sorted(study.speeds_m_s) == [15.0, 30.0, 30.0, 60.0]
    path = create_store(study, tmp_path / "s.zarr", progress=False)
    for block in range(study.block_count):
        dataset_block(study, str(path), block)
    group = zarr.open_group(str(path), mode="r")
    assert group["completed"][...].all()
    # the full factorial, the new factor fastest: (15, 1), (15, 2), (30, 1), (30, 2)
    assert group["speed_m_s"][...].tolist() == [15.0, 15.0, 30.0, 30.0]
    assert group["speed_scale"][...].tolist() == [1.0, 2.0, 1.0, 2.0]
    assert group["scaled_speed_m_s"][...].tolist() == [15.0, 30.0, 30.0, 60.0]
    assert group["scaled_speed_m_s"].attrs["units"] == "m/s"
    # the effect: 15 m/s scaled by 2 runs as 30 m/s scaled by 1, on the same road; 15 m/s alone runs longer
    valid = group["valid_samples"][...]
    assert valid[1] == valid[2] and valid[0] > valid[1] > valid[3]
    for name in ("displacement", "tyre_loads", "vehicle_acceleration"):
        series = group[name][...]
        np.testing.assert_array_equal(series[1], series[2])
        assert not np.array_equal(series[0, : valid[1]], series[1, : valid[1]])


def test_the_toy_factors_levels_are_validated_with_the_study_schema(tmp_path, speed_scale):
    from vbi.study.schema import load_study
    from vbi_common.errors import ScenarioError

    study_path = tmp_path / "study.yaml"
    study_path.write_text(yaml.safe_dump({
        "scenario": str(PAPER_SCENARIO),
        "factors": {"state": {"healthy": {}}, "speed_m_s": [15.0], "road_profiles": 1, "speed_scale": [5.0]}}))
    with pytest.raises(ScenarioError, match=r"factors\.speed_scale\[0\]: Input should be less than or equal to 4"):
        load_study(study_path)
