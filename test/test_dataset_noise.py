"""vbi dataset with sensor noise: the `noise` factor's validation, its labels, the documented noise rule (each
crossing's seed, then the sensor noise of that seed) against solve_crossings and numpy, the noise's statistics
against the configured bias and density (chi-square bounds), and determinism over the grouping of crossings."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import yaml
from scipy import stats

from test.cli_support import run_cli
from test.conftest import PAPER_SCENARIO
from vbi_common.errors import ScenarioError

RATE_HZ = 200.0
HIGH = {"seed": 11, "displacement": {"density": 2.0e-6, "bias": 1.0e-5},
        "velocity": {"density": 1.0e-4, "bias": -2.0e-4}, "acceleration": {"density": 5.0e-3, "bias": 0.02}}
STUDY = {
    "scenario": str(PAPER_SCENARIO),
    "seed": 3,
    "factors": {"state": {"healthy": {}}, "speed_m_s": [20.0, 30.0], "road_profiles": 1,
                "noise": {"none": None, "quiet": {}, "high": HIGH}},
    "chunk_crossings": 2,
}
QUANTITIES = ("displacement", "velocity", "acceleration")
OTHER_SERIES = ("tyre_loads", "contact_displacement", "vehicle_acceleration")


def write_study(folder, data, name="study.yaml"):
    path = folder / name
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def with_noise(levels) -> dict:
    data = yaml.safe_load(yaml.safe_dump(STUDY, sort_keys=False))
    data["factors"]["noise"] = levels
    return data


def expected_noise(noise: dict, seed: int, point_ids, count: int) -> dict[str, np.ndarray]:
    """The documented noise of one crossing, from numpy alone: per point and quantity q (index k),
    bias + density * sqrt(rate / 2) * default_rng([seed, point id, k]).standard_normal(count)."""
    out = {}
    for k, quantity in enumerate(QUANTITIES):
        spec = {"density": 0.0, "bias": 0.0, **noise.get(quantity, {})}
        out[quantity] = np.stack([spec["bias"] + spec["density"] * np.sqrt(RATE_HZ / 2) *
                                  np.random.default_rng([seed, pid, k]).standard_normal(count)
                                  for pid in point_ids], axis=1)
    return out


def store_arrays(path):
    import zarr

    group = zarr.open_group(str(path), mode="r")
    return {name: group[name][...] for name in group.array_keys()}, dict(group.attrs)


@pytest.fixture(scope="module")
def noisy(tmp_path_factory):
    """The study (2 speeds x 3 noise levels) run in this process."""
    from vbi.study.run import run_study
    from vbi.study.schema import load_study

    folder = tmp_path_factory.mktemp("noise")
    study = load_study(write_study(folder, STUDY))
    run = run_study(study, folder / "noisy.zarr", workers=1, progress=False)
    assert run.completed == 6 and run.failed == 0
    return study, folder, store_arrays(run.path)


def test_the_sensor_noise_function_is_the_documented_rule(paper_scenario):
    from vbi_common.scenario import SensorNoise
    from vbi_common.sensor_noise import sensor_noise

    noise = SensorNoise.model_validate(HIGH)
    ids = [p.id for p in paper_scenario.sensor_points]
    got = sensor_noise(noise, RATE_HZ, ids, 500)
    expected = expected_noise(HIGH, 11, ids, 500)
    assert sorted(got) == sorted(itertools.product(ids, QUANTITIES))
    for (pid, quantity), values in got.items():
        assert values.tobytes() == expected[quantity][:, ids.index(pid)].tobytes()
        assert got[pid, quantity][:200].tobytes() == sensor_noise(noise, RATE_HZ, ids, 200)[pid, quantity].tobytes()
    assert sensor_noise(None, RATE_HZ, ids, 10) == {}
    bias_only = SensorNoise.model_validate({"seed": 3, "velocity": {"density": 0.0, "bias": 0.5}})
    assert sorted(sensor_noise(bias_only, RATE_HZ, ids, 4)) == [(pid, "velocity") for pid in sorted(ids)]
    assert sensor_noise(SensorNoise.model_validate({"seed": 3}), RATE_HZ, ids, 4) == {}


def test_noise_labels(noisy):
    study, _, (arrays, attributes) = noisy
    assert arrays["noise"].tolist() == ["none", "quiet", "high"]
    # the full factorial: noise is the fastest factor
    assert list(zip(arrays["speed_m_s"], arrays["noise_name"])) == list(itertools.product([20.0, 30.0],
                                                                                           ["none", "quiet", "high"]))
    assert arrays["noise_index"].tolist() == [0, 1, 2, 0, 1, 2]
    level_seeds = [0, 0, 11]
    for crossing in range(6):
        seed = np.random.SeedSequence([3, level_seeds[crossing % 3], crossing]).generate_state(1)[0]
        assert arrays["noise_seed"][crossing] == seed
    assert len(set(arrays["noise_seed"].tolist())) == 6
    import json

    parameters = [json.loads(text) for text in arrays["noise_parameters"]]
    zero = {"density": 0.0, "bias": 0.0}
    assert parameters[0] is None
    assert parameters[1] == {"seed": 0, "displacement": zero, "velocity": zero, "acceleration": zero}
    assert parameters[2] == HIGH
    assert attributes["series_include_noise"] is True


def test_zero_noise_leaves_the_series_bit_for_bit(noisy):
    _, _, (arrays, _) = noisy
    for clean, quiet, high in ((0, 1, 2), (3, 4, 5)):
        for name in QUANTITIES + OTHER_SERIES:
            assert arrays[name][quiet].view(np.uint32).tobytes() == arrays[name][clean].view(np.uint32).tobytes()
        for name in OTHER_SERIES:  # noise is on the deck's sensors only
            assert arrays[name][high].view(np.uint32).tobytes() == arrays[name][clean].view(np.uint32).tobytes()


def test_noisy_series_are_the_response_plus_the_crossings_noise(noisy, paper_scenario):
    from vbi.coupling import build_crossing_model, solve_crossings
    from vbi_common.scenario import with_overrides

    _, _, (arrays, _) = noisy
    model = build_crossing_model(with_overrides(paper_scenario, road={"surface": "rough"}))
    ids = [p.id for p in paper_scenario.sensor_points]
    for crossing in (2, 5):
        (result,) = solve_crossings(model, [float(arrays["speed_m_s"][crossing])], seeds=[3], road_surface="rough")
        response = result.point_response()
        count = int(arrays["valid_samples"][crossing])
        keep = np.arange(0, result.times_s.size, 5)
        assert keep.size == count
        noise = expected_noise(HIGH, int(arrays["noise_seed"][crossing]), ids, count)
        truth = {"displacement": response.displacement_m, "velocity": response.velocity_m_s,
                 "acceleration": response.acceleration_m_s2}
        for quantity in QUANTITIES:
            np.testing.assert_array_equal(arrays[quantity][crossing, :count],
                                          (truth[quantity][keep] + noise[quantity]).astype(np.float32))
            assert np.isnan(arrays[quantity][crossing, count:]).all()


def test_the_noise_has_the_configured_bias_and_standard_deviation(noisy):
    _, _, (arrays, _) = noisy
    differences = {}
    for clean, high in ((0, 2), (3, 5)):
        count = int(arrays["valid_samples"][high])
        for quantity in QUANTITIES:
            difference = arrays[quantity][high, :count].astype(float) - arrays[quantity][clean, :count]
            differences[high, quantity] = difference
            sigma = HIGH[quantity]["density"] * np.sqrt(RATE_HZ / 2)
            n = difference.size  # samples x 9 points, independent normal draws
            # the mean of n draws: within 5 standard errors (p ~ 6e-7 of a false failure)
            assert abs(difference.mean() - HIGH[quantity]["bias"]) < 5 * sigma / np.sqrt(n), quantity
            # (n - 1) s^2 / sigma^2 is chi-square with n - 1 degrees of freedom: inside its 1e-6 and 1 - 1e-6 points
            statistic = (n - 1) * difference.var(ddof=1) / sigma**2
            low, high_bound = stats.chi2.ppf([1e-6, 1 - 1e-6], n - 1)
            assert low < statistic < high_bound, (quantity, statistic / (n - 1))
            # independent points: the correlation between two points' noise is within 5 / sqrt(samples)
            assert abs(np.corrcoef(difference[:, 0], difference[:, 4])[0, 1]) < 5 / np.sqrt(count)
    # two crossings' noise differs (independent realisations: correlation within 5 / sqrt(samples))
    for quantity in QUANTITIES:
        first, second = differences[2, quantity], differences[5, quantity]
        rows = min(first.shape[0], second.shape[0])
        assert not np.array_equal(first[:rows], second[:rows])
        assert abs(np.corrcoef(first[:rows].ravel(), second[:rows].ravel())[0, 1]) < 5 / np.sqrt(first[:rows].size)


def test_the_noise_does_not_depend_on_the_grouping_or_the_order_of_the_blocks(noisy):
    from vbi.study.schema import load_study
    from vbi.study.store import create_store
    from vbi.study.task import dataset_block

    study, folder, (arrays, _) = noisy
    data = yaml.safe_load(yaml.safe_dump(STUDY, sort_keys=False))
    data["chunk_crossings"] = 1
    other = load_study(write_study(folder, data, "one_per_block.yaml"))
    path = create_store(other, folder / "one_per_block.zarr")
    for block in reversed(range(other.block_count)):  # as workers might, last block first
        dataset_block(other, str(path), block)
    again, _ = store_arrays(path)
    for name in QUANTITIES + OTHER_SERIES + ("noise_seed", "noise_name", "valid_samples"):
        assert again[name].tobytes() == arrays[name].tobytes(), name


def test_without_a_noise_factor_the_scenarios_noise_applies(tmp_path, paper_scenario):
    import json

    import zarr

    from vbi.coupling import build_crossing_model, solve_crossings
    from vbi.study.schema import load_study
    from vbi.study.store import create_store
    from vbi.study.task import dataset_block
    from vbi_common.scenario import with_overrides

    scenario = yaml.safe_load(PAPER_SCENARIO.read_text())
    own = {"seed": 4, "acceleration": {"density": 1.0e-3, "bias": -0.01}}
    scenario["sensors"]["noise"] = own
    (tmp_path / "noisy_scenario.yaml").write_text(yaml.safe_dump(scenario))
    data = yaml.safe_load(yaml.safe_dump(STUDY, sort_keys=False))
    data["scenario"] = "noisy_scenario.yaml"
    del data["factors"]["noise"]
    data["factors"]["speed_m_s"] = [30.0]
    data["chunk_crossings"] = 1
    study = load_study(write_study(tmp_path, data))
    path = create_store(study, tmp_path / "own.zarr")
    dataset_block(study, str(path), 0)
    group = zarr.open_group(str(path), mode="r")
    assert group["noise"][...].tolist() == ["scenario"] and group["noise_name"][...].tolist() == ["scenario"]
    assert json.loads(str(group["noise_parameters"][0]))["acceleration"] == own["acceleration"]
    seed = np.random.SeedSequence([3, 4, 0]).generate_state(1)[0]
    assert group["noise_seed"][0] == seed and group.attrs["series_include_noise"] is True
    model = build_crossing_model(with_overrides(paper_scenario, road={"surface": "rough"}))
    (result,) = solve_crossings(model, [30.0], seeds=[3], road_surface="rough")
    count = int(group["valid_samples"][0])
    keep = np.arange(0, result.times_s.size, 5)
    ids = [p.id for p in paper_scenario.sensor_points]
    noise = expected_noise(own, int(seed), ids, count)
    response = result.point_response()
    np.testing.assert_array_equal(group["acceleration"][0, :count],
                                  (response.acceleration_m_s2[keep] + noise["acceleration"]).astype(np.float32))
    np.testing.assert_array_equal(group["displacement"][0, :count], response.displacement_m[keep].astype(np.float32))


def test_a_noise_free_study_says_so(tmp_path):
    import zarr

    from vbi.study.schema import load_study
    from vbi.study.store import create_store

    data = yaml.safe_load(yaml.safe_dump(STUDY, sort_keys=False))
    data["factors"]["noise"] = {"none": None, "zero": {"velocity": {"density": 0.0}}}
    group = zarr.open_group(str(create_store(load_study(write_study(tmp_path, data)), tmp_path / "s.zarr")), mode="r")
    assert group.attrs["series_include_noise"] is False and group.attrs["noise"].startswith("none")


BAD_NOISE = [
    ("negative density", {"low": {"acceleration": {"density": -1.0}}}, "factors.noise.low.acceleration.density: "),
    ("unknown quantity", {"low": {"strain": {"density": 1.0}}}, "factors.noise.low.strain: unknown key"),
    ("unknown spec key", {"low": {"velocity": {"sigma": 1.0}}}, "factors.noise.low.velocity.sigma: unknown key"),
    ("bias too large", {"low": {"velocity": {"bias": 1.0e6}}}, "factors.noise.low.velocity.bias: "),
    ("seed negative", {"low": {"seed": -1}}, "factors.noise.low.seed: "),
    ("bad name", {"bad name!": {}}, "factors.noise.bad name!: a noise level name must match"),
    ("not a mapping", {"low": [1.0]}, "factors.noise.low"),
    ("no levels", {}, "factors.noise: "),
]


@pytest.mark.parametrize("label, levels, expected", BAD_NOISE, ids=[case[0] for case in BAD_NOISE])
def test_bad_noise_levels_are_one_line_exit_2(tmp_path, capsys, label, levels, expected):
    from vbi.study.schema import load_study

    path = write_study(tmp_path, with_noise(levels))
    with pytest.raises(ScenarioError) as error:
        load_study(path)
    assert "\n" not in str(error.value) and expected in str(error.value), str(error.value)
    out = tmp_path / "out.zarr"
    code, _, stderr = run_cli(["dataset", path, "--out", out], capsys)
    assert code == 2 and stderr.startswith("vbi: error: ") and stderr.count("\n") == 1, stderr
    assert expected in stderr and not out.exists()
