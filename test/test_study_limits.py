"""A study's sizes bounded before any work (a block's memory against a worker's, the number of blocks, the store
against the free space, the crossings limit) and its temperature factor's contradictions refused, each with its
neighbours; the sizes checked against numbers by hand (the crossing's window, the channels) and against a store
and a block really made."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from test.cli_support import run_cli
from test.conftest import PAPER_SCENARIO
from vbi_common.errors import ScenarioError

LENGTH_M, WHEELBASE_M, TAIL_S, DT_S, DECIMATION = 79.2, 3.153 + 1.577, 1.0, 0.001, 5
CHANNELS = 9 * 3 + 4 * 2 + 7  # points x (displacement, velocity, acceleration), tyres x 2, the vehicle's DOFs
STUDY = {"scenario": str(PAPER_SCENARIO), "seed": 3,
         "factors": {"state": {"healthy": {}}, "speed_m_s": [20.0], "road_profiles": 2}}


def study_file(folder, name="study.yaml", **changes) -> object:
    """STUDY with top-level fields and ``factors__NAME`` factors replaced (None deletes)."""
    data = yaml.safe_load(yaml.safe_dump(STUDY))
    for key, value in changes.items():
        target, key = (data["factors"], key[len("factors__"):]) if key.startswith("factors__") else (data, key)
        if value is None:
            target.pop(key, None)
        else:
            target[key] = value
    path = folder / name
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def samples_by_hand(speed_m_s: float) -> int:
    """The paper crossing's sensor samples at a speed: front axle on to rear axle off plus the tail, in solver
    steps, one sample every DECIMATION steps from step 0."""
    steps = math.ceil(((LENGTH_M + WHEELBASE_M) / speed_m_s + TAIL_S) / DT_S - 1e-9)
    return steps // DECIMATION + 1


def refused(path) -> str:
    from vbi.study.schema import load_study

    with pytest.raises(ScenarioError) as error:
        load_study(path)
    message = str(error.value)
    assert "\n" not in message and message.startswith(str(path)), message
    return message


# --- the temperature factor ------------------------------------------------------------------------------

def modal_frequencies(bridge: dict):
    from bridge_sim.modal import bridge_modal_model
    from vbi_common.scenario import load_scenario, with_overrides

    return bridge_modal_model(with_overrides(load_scenario(PAPER_SCENARIO), bridge=bridge).bridge,
                              "plate").modal_frequencies_hz


COLD = {"temperature": {"modulus_coefficient_per_c": -0.004, "deck_c": -10.0}}


@pytest.mark.parametrize("levels", [[30.0], [-10.0, 30.0], [30.0, -10.0]])
def test_a_states_deck_temperature_other_than_the_factors_levels_is_refused(tmp_path, capsys, levels):
    path = study_file(tmp_path, factors__state={"cold": COLD}, factors__temperature_c=levels)
    message = refused(path)
    assert "factors.state.cold: bridge.temperature.deck_c = -10 contradicts factors.temperature_c" in message
    out = tmp_path / "out.zarr"
    code, _, stderr = run_cli(["dataset", path, "--out", out], capsys)
    assert code == 2 and stderr.count("\n") == 1 and "deck_c = -10 contradicts" in stderr, stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["study.yaml"]


def test_a_states_deck_temperature_equal_to_the_only_level_runs_at_it(tmp_path):
    import zarr

    from vbi.study.schema import load_study
    from vbi.study.store import create_store

    study = load_study(study_file(tmp_path, factors__state={"cold": COLD}, factors__temperature_c=[-10.0]))
    group = zarr.open_group(str(create_store(study, tmp_path / "s.zarr")), mode="r")
    assert group["temperature_c"][...].tolist() == [-10.0, -10.0]
    np.testing.assert_array_equal(group["state_frequencies_hz"][0, 0], modal_frequencies(COLD))


def test_without_the_factor_a_states_own_temperature_is_what_ran(tmp_path):
    import zarr

    from vbi.study.schema import load_study
    from vbi.study.store import create_store

    study = load_study(study_file(tmp_path, factors__state={"cold": COLD, "healthy": {}}))
    group = zarr.open_group(str(create_store(study, tmp_path / "s.zarr")), mode="r")
    assert group["temperature_c"][...].tolist() == [-10.0, -10.0, 20.0, 20.0]
    assert group["state_frequencies_hz"].shape == (2, 13) and "temperature" not in group
    np.testing.assert_array_equal(group["state_frequencies_hz"][0], modal_frequencies(COLD))
    np.testing.assert_array_equal(group["state_frequencies_hz"][1], modal_frequencies({}))
    # E (1 + c (T - 20)) at -10 degC: every frequency times the square root of that factor
    np.testing.assert_allclose(group["state_frequencies_hz"][0] / group["state_frequencies_hz"][1],
                               np.sqrt(1 - 0.004 * (-10.0 - 20.0)), rtol=1e-9)


def test_the_factor_replaces_the_scenarios_deck_temperature(tmp_path):
    """The scenario's own bridge.temperature.deck_c (20 degC, not given by a state) is what the factor sets: the
    truth is at each level, none at 20 degC."""
    import zarr

    from vbi.study.schema import load_study
    from vbi.study.store import create_store

    soft = {"temperature": {"modulus_coefficient_per_c": -0.004}}
    study = load_study(study_file(tmp_path, factors__state={"soft": soft}, factors__temperature_c=[30.0, 0.0]))
    group = zarr.open_group(str(create_store(study, tmp_path / "s.zarr")), mode="r")
    for level, deck in enumerate((30.0, 0.0)):
        expected = modal_frequencies({"temperature": {"modulus_coefficient_per_c": -0.004, "deck_c": deck}})
        np.testing.assert_array_equal(group["state_frequencies_hz"][0, level], expected)
    assert not np.isin(group["state_frequencies_hz"][0], modal_frequencies(soft)).any()


@pytest.mark.parametrize("states, bad", [
    ({"plain": {}}, "plain"),
    ({"soft": {"temperature": {"modulus_coefficient_per_c": -0.004}}, "plain": {}}, "plain"),
])
def test_temperature_levels_that_give_identical_bridges_are_refused(tmp_path, states, bad):
    message = refused(study_file(tmp_path, factors__state=states, factors__temperature_c=[0.0, 40.0]))
    assert f"factors.state.{bad}: bridge.temperature.modulus_coefficient_per_c = 0: its 2 factors.temperature_c " \
           "levels give identical bridges" in message, message


def test_one_level_or_a_coefficient_is_accepted(tmp_path):
    from vbi.study.schema import load_study

    assert load_study(study_file(tmp_path, factors__temperature_c=[35.0])).levels["temperature_c"] == (35.0,)
    scenario = yaml.safe_load(PAPER_SCENARIO.read_text())
    scenario["bridge"]["temperature"] = {"modulus_coefficient_per_c": -0.004}  # the scenario's, every state's
    (tmp_path / "warm.yaml").write_text(yaml.safe_dump(scenario))
    study = load_study(study_file(tmp_path, "two.yaml", scenario="warm.yaml", factors__temperature_c=[0.0, 40.0]))
    assert study.levels["temperature_c"] == (0.0, 40.0)


# --- a block's memory --------------------------------------------------------------------------------------

def test_the_sizes_are_the_crossings_window_and_channels(tmp_path):
    import zarr

    from vbi.study.schema import load_study
    from vbi.study.store import create_store

    study = load_study(study_file(tmp_path, factors__speed_m_s=[2.0, 30.0], chunk_crossings=4))
    size = study.size
    assert (size.samples, size.channels, size.sample_bytes) == (samples_by_hand(2.0), CHANNELS, CHANNELS * 4)
    assert size.block_crossings == 4  # the study's 4 crossings
    group = zarr.open_group(str(create_store(study, tmp_path / "s.zarr")), mode="r")
    assert group["time_s"].shape == (size.samples,)
    assert sum(group[name].shape[2] for name in ("displacement", "velocity", "acceleration", "tyre_loads",
                                                 "contact_displacement", "vehicle_acceleration")) == CHANNELS


@pytest.fixture
def worker_memory(monkeypatch):
    """A worker of 4 GB, whatever this machine."""
    import vbi.study.size

    monkeypatch.setattr(vbi.study.size, "worker_memory_bytes", lambda: 4.0e9)
    return 4.0e9


def fitting_block(speed_m_s: float, memory_bytes: float) -> int:
    """The most crossings of a block at ``speed_m_s`` in ``memory_bytes``, by the documented rule: the worker, one
    crossing's solver working set and twice the block's float32 arrays."""
    from vbi.preflight import crossing_size
    from vbi.study.size import WORKER_BASE_BYTES
    from vbi_common.scenario import load_scenario
    from vehicle_sim.models import vehicle_from_config

    scenario = load_scenario(PAPER_SCENARIO)
    working = crossing_size(scenario, speed_m_s, vehicle_from_config(scenario.vehicle).tyre_x_offsets_m).memory_bytes
    return int((memory_bytes - WORKER_BASE_BYTES - working) // (2 * samples_by_hand(speed_m_s) * CHANNELS * 4))


def test_a_block_too_big_for_a_worker_is_refused_naming_chunk_crossings(tmp_path, capsys, worker_memory):
    fit = fitting_block(2.0, worker_memory)
    assert 100 < fit < 4096
    path = study_file(tmp_path, factors__speed_m_s=[2.0, 30.0], factors__road_profiles=4096, chunk_crossings=4096)
    message = refused(path)
    assert f"chunk_crossings: a block of 4,096 crossings at the slowest speed, 2 m/s ({samples_by_hand(2.0):,} " \
           f"samples of {CHANNELS} channels) takes about" in message, message
    assert "more than the 4 GB a worker may use" in message and f"give chunk_crossings: {fit} or fewer" in message
    out = tmp_path / "out.zarr"
    code, _, stderr = run_cli(["dataset", path, "--out", out], capsys)
    assert code == 2 and stderr.count("\n") == 1 and "chunk_crossings: a block of 4,096" in stderr, stderr
    assert not out.exists()


def test_the_largest_block_that_fits_is_accepted_and_one_more_refused(tmp_path, worker_memory):
    from vbi.study.schema import load_study

    fit = fitting_block(2.0, worker_memory)
    study = load_study(study_file(tmp_path, factors__speed_m_s=[2.0], factors__road_profiles=4096,
                                  chunk_crossings=fit))
    assert study.size.block_bytes <= worker_memory
    refused(study_file(tmp_path, "more.yaml", factors__speed_m_s=[2.0], factors__road_profiles=4096,
                       chunk_crossings=fit + 1))


def test_the_same_block_at_a_fast_speed_fits(tmp_path, worker_memory):
    from vbi.study.schema import load_study

    assert fitting_block(30.0, worker_memory) > 4096
    study = load_study(study_file(tmp_path, factors__speed_m_s=[30.0, 40.0], factors__road_profiles=4096,
                                  chunk_crossings=4096))
    assert study.size.samples == samples_by_hand(30.0) and study.size.block_bytes <= worker_memory


def test_a_crossing_too_big_for_a_worker_names_the_speed(tmp_path, monkeypatch):
    import vbi.study.size

    monkeypatch.setattr(vbi.study.size, "worker_memory_bytes", lambda: 0.3e9)
    message = refused(study_file(tmp_path, factors__speed_m_s=[0.5, 20.0], chunk_crossings=1))
    assert "factors.speed_m_s: a block of one crossing at the slowest speed, 0.5 m/s" in message, message
    assert "raise the slowest speed" in message


def test_too_many_crossings_for_blocks_that_fit_names_crossings(tmp_path, monkeypatch):
    import vbi.study.size
    from vbi.study.size import MAX_BLOCKS

    memory = fitting_memory = 4.0e9
    fit = fitting_block(2.0, memory)
    fitting_memory = memory - (fit - 100) * 2 * samples_by_hand(2.0) * CHANNELS * 4  # a worker for 100 crossings
    fit = fitting_block(2.0, fitting_memory)
    assert fit == 100
    monkeypatch.setattr(vbi.study.size, "worker_memory_bytes", lambda: fitting_memory)
    message = refused(study_file(tmp_path, factors__speed_m_s=[2.0], crossings=(fit + 1) * MAX_BLOCKS,
                                 factors__road_profiles=1000))
    assert f"crossings: {(fit + 1) * MAX_BLOCKS:,} crossings need blocks of at least {fit + 1}" in message, message
    assert f"run at most {fit * MAX_BLOCKS:,} crossings" in message


def test_a_blocks_peak_memory_is_within_its_estimate(tmp_path):
    """The arrays a block really allocates (tracemalloc: numpy reports its buffers) against the estimate less the
    worker process itself."""
    import tracemalloc

    from vbi.study.schema import load_study
    from vbi.study.size import WORKER_BASE_BYTES
    from vbi.study.store import create_store
    from vbi.study.task import crossing_model, dataset_block

    study = load_study(study_file(tmp_path, factors__speed_m_s=[20.0], factors__road_profiles=96,
                                  chunk_crossings=96))
    path = create_store(study, tmp_path / "b.zarr")
    crossing_model(study, (0, 0, 0))  # the model cached, as on a worker after its first block
    tracemalloc.start()
    try:
        dataset_block(study, str(path), 0)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    arrays = 96 * study.size.samples * study.size.sample_bytes
    assert arrays < peak <= study.size.block_bytes - WORKER_BASE_BYTES, (arrays, peak, study.size)


# --- the number of blocks and the crossings limit --------------------------------------------------------

def test_at_most_max_blocks_blocks(tmp_path):
    from vbi.study.schema import load_study
    from vbi.study.size import MAX_BLOCKS

    at = load_study(study_file(tmp_path, crossings=8 * MAX_BLOCKS, chunk_crossings=8, factors__road_profiles=100))
    assert at.block_count == MAX_BLOCKS
    message = refused(study_file(tmp_path, "over.yaml", crossings=8 * MAX_BLOCKS + 1, chunk_crossings=8,
                                 factors__road_profiles=100))
    assert f"chunk_crossings: 8 makes {MAX_BLOCKS + 1:,} blocks of the {8 * MAX_BLOCKS + 1:,} crossings, at most " \
           f"{MAX_BLOCKS:,} allowed" in message and "give 9 or more, or leave it out" in message, message
    default = load_study(study_file(tmp_path, "default.yaml", crossings=8 * MAX_BLOCKS + 1,
                                    factors__road_profiles=100))
    assert default.chunk_crossings == 9 and default.block_count <= MAX_BLOCKS
    assert load_study(study_file(tmp_path, "small.yaml")).chunk_crossings == 8


@pytest.mark.parametrize("kind", ["sampled", "full_factorial"])
def test_the_crossings_limit_is_accepted_and_one_more_refused(tmp_path, kind):
    from test.study_support import crossing_labels_of
    from vbi.study.schema import MAX_CROSSINGS, load_study
    from vbi.study.size import MAX_BLOCKS

    def study(count, name):
        if kind == "sampled":
            return study_file(tmp_path, name, crossings=count, factors__road_profiles=1000)
        return study_file(tmp_path, name, factors__speed_m_s=[20.0, 25.0], factors__road_profiles=count // 2)

    limit = load_study(study(MAX_CROSSINGS, "limit.yaml"))
    assert limit.crossing_count == MAX_CROSSINGS and limit.block_count <= MAX_BLOCKS
    assert limit.chunk_crossings == math.ceil(MAX_CROSSINGS / MAX_BLOCKS)
    last = crossing_labels_of(limit, MAX_CROSSINGS - 3, MAX_CROSSINGS)
    if kind == "sampled":  # row i % 1024 of the generator of i // 1024 (docs/datasets.md)
        rows = np.random.default_rng([3, (MAX_CROSSINGS - 1) // 1024]).integers(0, [1, 1, 1, 1, 1000, 1],
                                                                                 (1024, 6))
        assert last.seed.tolist() == (3 + rows[(MAX_CROSSINGS - 3) % 1024:][:3, 4]).tolist()
    else:  # the road profile faster than the speed: the last three of the second speed's profiles
        profiles = MAX_CROSSINGS // 2
        assert last.seed.tolist() == [3 + profiles - 3, 3 + profiles - 2, 3 + profiles - 1]
        assert last.speed_m_s.tolist() == [25.0, 25.0, 25.0]
    message = refused(study(MAX_CROSSINGS + 2, "over.yaml"))
    assert "crossings: " in message and f"{MAX_CROSSINGS:,}" in message, message


def test_sampled_labels_follow_the_rule_across_generators(tmp_path):
    from test.study_support import crossing_labels_of
    from vbi.study.schema import load_study

    study = load_study(study_file(tmp_path, crossings=3000, factors__speed_m_s=[10.0, 20.0, 30.0],
                                  factors__state={"a": {}, "b": {"thickness_m": 0.9}}))
    whole = crossing_labels_of(study)
    rows = np.concatenate([np.random.default_rng([3, g]).integers(0, [2, 1, 1, 3, 2, 1], (1024, 6))
                           for g in range(3)])[:3000]
    assert whole.state_index.tolist() == rows[:, 0].tolist() and whole.seed.tolist() == (3 + rows[:, 4]).tolist()
    assert whole.speed_m_s.tolist() == np.array([10.0, 20.0, 30.0])[rows[:, 3]].tolist()
    part = crossing_labels_of(study, 1000, 2100)  # across two generators' rows
    assert part.index.tolist() == list(range(1000, 2100))
    assert part.speed_m_s.tolist() == whole.speed_m_s[1000:2100].tolist()
    assert part.noise_seed.tolist() == whole.noise_seed[1000:2100].tolist()


def test_the_labels_written_in_chunks_are_the_whole_studys(tmp_path, monkeypatch):
    import zarr

    import vbi.study.store
    from test.study_support import crossing_labels_of
    from vbi.study.schema import load_study
    from vbi.study.store import create_store

    monkeypatch.setattr(vbi.study.store, "LABEL_CHUNK_CROSSINGS", 4)  # chunks of 2 blocks of 2 crossings
    study = load_study(study_file(tmp_path, crossings=11, chunk_crossings=2, factors__speed_m_s=[15.0, 20.0],
                                  factors__noise={"none": None, "low": {"seed": 4, "acceleration": {
                                      "density": 1.0e-4}}}, factors__road_profiles=5))
    group = zarr.open_group(str(create_store(study, tmp_path / "l.zarr")), mode="r")
    whole = crossing_labels_of(study)
    assert group["speed_m_s"].chunks == (4,) and group["completed"].chunks == (2,)
    for name in ("state_name", "speed_m_s", "seed", "noise_name", "noise_index", "noise_seed", "vehicle_name"):
        assert group[name][...].tolist() == np.asarray(getattr(whole, name)).tolist(), name
    assert group["crossing"][...].tolist() == list(range(11))


def test_the_noise_seeds_are_numpys_seed_sequence():
    from vbi.study.noise_factor import crossing_noise_seeds

    rng = np.random.default_rng(7)
    for study_seed in (0, 1, 2**32 - 1):
        levels = np.concatenate([[0, 2**32 - 1], rng.integers(0, 2**32, 40)])
        crossings = np.concatenate([[0, 10**7 - 1], rng.integers(0, 10**7, 40)])
        expected = [int(np.random.SeedSequence([study_seed, int(s), int(i)]).generate_state(1)[0])
                    for s, i in zip(levels, crossings)]
        assert crossing_noise_seeds(study_seed, levels, crossings).tolist() == expected


# --- the store against the free space ---------------------------------------------------------------------

def free_space(monkeypatch, free_bytes: float):
    import vbi.study.size

    monkeypatch.setattr(vbi.study.size, "free_bytes", lambda folder: int(free_bytes))


def store_by_hand(speeds, crossings, blocks) -> float:
    """Every crossing's own samples of every channel in float32 and its labels' 128 bytes, a file of at least 4096
    bytes per array a block writes (9) and 128 others, and one bridge's 13 modes at 9 points (12 float64 each)."""
    mean_samples = np.mean([samples_by_hand(v) for v in speeds])
    return crossings * (mean_samples * CHANNELS * 4 + 128) + (blocks * 9 + 128) * 4096 + 13 * 12 * 8


def test_a_store_beyond_the_free_space_is_refused_before_it_is_made(tmp_path, monkeypatch):
    from vbi.study.schema import load_study
    from vbi.study.store import create_store

    study = load_study(study_file(tmp_path, factors__speed_m_s=[10.0, 30.0], factors__road_profiles=5,
                                  chunk_crossings=4))
    need = store_by_hand([10.0, 30.0], 10, 3)
    assert study.size.store_bytes == pytest.approx(need, rel=1e-12)
    free_space(monkeypatch, need - 1)
    with pytest.raises(ScenarioError) as error:
        create_store(study, tmp_path / "s.zarr")
    assert str(error.value).startswith(f"{study.path}: crossings: the store of 10 crossings takes up to ")
    assert "free in" in str(error.value) and "\n" not in str(error.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["study.yaml"]
    free_space(monkeypatch, need)
    create_store(study, tmp_path / "s.zarr")


def test_the_store_estimate_bounds_a_store_really_written(tmp_path):
    import os

    from vbi.study.schema import load_study
    from vbi.study.store import create_store
    from vbi.study.task import dataset_block

    study = load_study(study_file(tmp_path, factors__speed_m_s=[15.0, 30.0], factors__road_profiles=3,
                                  chunk_crossings=2))
    path = create_store(study, tmp_path / "w.zarr")
    for block in range(study.block_count):
        dataset_block(study, str(path), block)
    files = [os.path.join(folder, name) for folder, _, names in os.walk(path) for name in names]
    on_disk = sum(max(os.stat(f).st_blocks * 512, os.path.getsize(f)) for f in files)
    assert 0.5 * study.size.store_bytes < on_disk <= study.size.store_bytes, (on_disk, study.size.store_bytes)


def test_the_cli_refuses_a_store_beyond_the_free_space_in_one_line(tmp_path, capsys, monkeypatch):
    free_space(monkeypatch, 1.0e5)  # the store takes 0.39 MB
    out = tmp_path / "out.zarr"
    code, _, stderr = run_cli(["dataset", study_file(tmp_path), "--out", out, "--workers", "1", "--quiet"], capsys)
    assert code == 2 and stderr.count("\n") == 1 and "crossings: the store of 2 crossings takes up to" in stderr, \
        stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["study.yaml"]
