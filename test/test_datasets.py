"""vbi dataset: the study file's validation, the store's layout and content against independent computations
(solve_crossings, bridge_modal_model, the factorial order), determinism over worker counts, resume, and the
execution layer's errors. Dask runs bind 127.0.0.1 and are stopped by the code under test."""

from __future__ import annotations

import contextlib
import itertools
import shutil
import socket
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from test.cli_support import run_cli
from test.conftest import PAPER_SCENARIO
from vbi_common.errors import InputError, ScenarioError

DAMAGE = {"damage": [{"x_m": [33.0, 46.2], "y_m": [0.0, 10.7], "stiffness_factor": 0.7}]}
STUDY = {
    "scenario": str(PAPER_SCENARIO),
    "seed": 3,
    "crossings": "full_factorial",
    "factors": {"state": {"healthy": {}, "span2_loss": DAMAGE}, "speed_m_s": [20.0, 30.0], "road_profiles": 2},
    "chunk_crossings": 2,
}
SERIES = ("displacement", "velocity", "acceleration", "tyre_loads", "contact_displacement", "vehicle_acceleration")


def write_study(folder: Path, data: dict | str, name: str = "study.yaml") -> Path:
    path = folder / name
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False))
    return path


def changed(path: str, value) -> dict:
    """STUDY with the field at ``path`` (dots) set to ``value`` (``...`` deletes it)."""
    data = yaml.safe_load(yaml.safe_dump(STUDY))
    *parents, last = path.split(".")
    target = data
    for key in parents:
        target = target[key]
    if value is ...:
        del target[last]
    else:
        target[last] = value
    return data


BAD_STUDIES = [
    ("unknown top-level key", changed("samples", 3), "samples: unknown key"),
    ("missing scenario", changed("scenario", ...), "scenario: required field is missing"),
    ("scenario file absent", changed("scenario", "no_such_scenario.yaml"), "scenario: "),
    ("crossings a word", changed("crossings", "all"), "crossings: must be full_factorial or a positive integer"),
    ("crossings zero", changed("crossings", 0), "crossings: a number of sampled crossings must be 1"),
    ("crossings a float", changed("crossings", 2.5), "crossings: must be full_factorial"),
    ("crossings beyond the cap", changed("crossings", 10**8), "crossings: a number of sampled crossings"),
    ("no states", changed("factors.state", {}), "factors.state: "),
    ("no speeds", changed("factors.speed_m_s", []), "factors.speed_m_s: "),
    ("speed too high", changed("factors.speed_m_s", [20.0, 600.0]),
     "factors.speed_m_s: each speed must be 0.01 to 500 m/s, got 600"),
    ("speed zero", changed("factors.speed_m_s", [0.0]), "factors.speed_m_s: each speed must be 0.01 to 500 m/s"),
    ("speed a string", changed("factors.speed_m_s", ["fast"]), "factors.speed_m_s[0]: "),
    ("speeds repeated", changed("factors.speed_m_s", [20.0, 20.0]), "factors.speed_m_s: levels must be distinct"),
    ("no road profiles", changed("factors.road_profiles", 0), "factors.road_profiles: "),
    ("road profiles beyond the seeds", changed("seed", 2**32 - 1), "factors.road_profiles: the last profile's seed"),
    ("unknown factor", changed("factors.vehicles", [1]), "factors.vehicles: unknown key"),
    ("state key unknown", changed("factors.state.span2_loss", {"damages": []}),
     "factors.state.span2_loss: bridge.damages: unknown key"),
    ("state damage off the deck", changed("factors.state.span2_loss",
                                          {"damage": [{"x_m": [70.0, 90.0], "y_m": [0.0, 1.0],
                                                       "stiffness_factor": 0.5}]}),
     "factors.state.span2_loss: bridge: damage[0].x_m must lie in"),
    ("state stiffness factor", changed("factors.state.span2_loss",
                                       {"damage": [{"x_m": [3.0, 9.0], "y_m": [0.0, 1.0], "stiffness_factor": 1.5}]}),
     "factors.state.span2_loss: bridge.damage[0].stiffness_factor"),
    ("state not a mapping", changed("factors.state.span2_loss", [1, 2]), "factors.state.span2_loss"),
    ("state name", changed("factors.state", {"bad name!": {}}), "a state name must match"),
    ("temperature out of range", changed("factors.temperature_c", [20.0, 150.0]), "factors.temperature_c[1]: "),
    ("chunk zero", changed("chunk_crossings", 0), "chunk_crossings: "),
    ("chunk too large", changed("chunk_crossings", 5000), "chunk_crossings: "),
    ("seed negative", changed("seed", -1), "seed: "),
    ("full factorial too large", changed("factors.road_profiles", 10**7), "crossings: the full factorial holds"),
    ("not a mapping", "- 1\n- 2\n", "the study must be a YAML mapping"),
    ("YAML syntax", "scenario: [a\n", "YAML syntax error"),
]


@pytest.mark.parametrize("label, data, expected", BAD_STUDIES, ids=[case[0] for case in BAD_STUDIES])
def test_bad_study_files_get_one_line_naming_the_field(tmp_path, label, data, expected):
    from vbi.study.schema import load_study

    path = write_study(tmp_path, data)
    with pytest.raises(ScenarioError) as error:
        load_study(path)
    message = str(error.value)
    assert "\n" not in message
    assert message.startswith(str(path)), message
    assert expected in message, message


def test_the_scenario_is_checked_with_its_own_message(tmp_path):
    from vbi.study.schema import load_study

    scenario = yaml.safe_load(PAPER_SCENARIO.read_text())
    scenario["bridge"]["poisson_ratio"] = 0.7
    (tmp_path / "bad_scenario.yaml").write_text(yaml.safe_dump(scenario))
    path = write_study(tmp_path, changed("scenario", "bad_scenario.yaml"))  # relative to the study file
    with pytest.raises(ScenarioError, match=r"study.yaml: scenario: .*bad_scenario.yaml: bridge.poisson_ratio"):
        load_study(path)


def test_a_traffic_scenario_is_refused(tmp_path):
    from vbi.study.schema import load_study

    traffic = PAPER_SCENARIO.parent / "three_vehicle_traffic.yaml"
    with pytest.raises(ScenarioError, match="a study needs a scenario with one vehicle"):
        load_study(write_study(tmp_path, changed("scenario", str(traffic))))


@pytest.mark.parametrize("data", [changed("crossings", 0), changed("factors.speed_m_s", [900.0]),
                                  changed("factors.state.span2_loss", {"thickness_m": -1.0})])
def test_bad_studies_exit_2_via_the_cli_and_write_nothing(tmp_path, capsys, data):
    out = tmp_path / "out.zarr"
    code, stdout, stderr = run_cli(["dataset", write_study(tmp_path, data), "--out", out], capsys)
    assert code == 2
    assert stderr.startswith("vbi: error: ") and stderr.count("\n") == 1, stderr
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["study.yaml"]


def test_the_full_factorial_order_and_the_sampled_crossings(tmp_path):
    from test.study_support import crossing_labels_of
    from vbi.study.schema import load_study

    data = changed("factors.temperature_c", [5.0, 25.0])
    data["factors"]["state"]["healthy"] = {"temperature": {"modulus_coefficient_per_c": -0.004}}
    data["factors"]["state"]["span2_loss"]["temperature"] = {"modulus_coefficient_per_c": -0.004}
    study = load_study(write_study(tmp_path, data))
    crossings = crossing_labels_of(study)
    expected = list(itertools.product(["healthy", "span2_loss"], [5.0, 25.0], [20.0, 30.0], [3, 4]))
    assert list(zip(crossings.state_name, crossings.temperature_c, crossings.speed_m_s, crossings.seed)) == expected
    sampled = load_study(write_study(tmp_path, changed("crossings", 7), "sampled.yaml"))
    crossings = crossing_labels_of(sampled)
    # docs/datasets.md: row i % 1024 of one generator per 1024 crossings, each factor's level count in the order
    # state, temperature, vehicle, speed, road profile, noise level
    rows = np.random.default_rng([3, 0]).integers(0, [2, 1, 1, 2, 2, 1], (1024, 6))
    for index in range(7):
        state, _, _, speed, profile, _ = rows[index]
        assert crossings.state_name[index] == ["healthy", "span2_loss"][state]
        assert crossings.speed_m_s[index] == [20.0, 30.0][speed] and crossings.seed[index] == 3 + profile
    part = crossing_labels_of(sampled, 3, 6)
    assert part.index.tolist() == [3, 4, 5] and part.seed.tolist() == crossings.seed[3:6].tolist()


@pytest.fixture(scope="module")
def stores(tmp_path_factory):
    """The small study run on 2 and on 1 local workers."""
    from vbi.study.run import run_study
    from vbi.study.schema import load_study

    folder = tmp_path_factory.mktemp("dataset")
    study = load_study(write_study(folder, STUDY))
    runs = {}
    for workers in (2, 1):
        runs[workers] = run_study(study, folder / f"w{workers}.zarr", workers=workers, progress=False)
    return study, runs


def test_xarray_opens_the_store_with_the_documented_layout(stores):
    import xarray

    study, runs = stores
    assert runs[2].completed == runs[2].crossings == 8 and runs[2].failed == 0 and not runs[2].interrupted
    dataset = xarray.open_zarr(runs[2].path)
    assert {"crossing", "sample", "point", "state", "mode", "tyre", "dof"} <= set(dataset.sizes)
    assert dataset.sizes["crossing"] == 8 and dataset.sizes["point"] == 9 and dataset.sizes["mode"] == 13
    assert list(dataset["state"].values) == ["healthy", "span2_loss"]
    assert dataset["point"].values.tolist() == list(range(1, 10))
    for name in SERIES:
        assert dataset[name].dims[:2] == ("crossing", "sample") and dataset[name].dtype == np.float32
        assert "units" in dataset[name].attrs
    for name in ("valid_samples", "state_name", "speed_m_s", "seed", "temperature_c", "completed", "error"):
        assert dataset[name].dims == ("crossing",), name
    assert dataset["time_s"].dims == ("sample",)
    assert dataset["state_frequencies_hz"].dims == ("state", "mode")
    assert dataset["state_mode_shapes"].dims == ("state", "mode", "point")
    assert dataset["acceleration"].attrs["units"] == "m/s2"
    assert dataset.attrs["study"] == study.text and "version" in dataset.attrs["software"]
    assert dataset["displacement"].encoding["chunks"][0] == 2


def test_labels_match_the_factorial(stores):
    import xarray

    _, runs = stores
    dataset = xarray.open_zarr(runs[2].path)
    expected = list(itertools.product(["healthy", "span2_loss"], [20.0, 30.0], [3, 4]))
    got = list(zip(dataset["state_name"].values, dataset["speed_m_s"].values, dataset["seed"].values))
    assert got == expected
    assert (dataset["temperature_c"].values == 20.0).all() and dataset["completed"].values.all()
    assert (dataset["error"].values == "").all()


def test_a_crossing_equals_solve_crossings_at_the_sensor_rate(stores, paper_scenario):
    import xarray

    from vbi.coupling import build_crossing_model, solve_crossings
    from vbi_common.scenario import with_overrides

    _, runs = stores
    dataset = xarray.open_zarr(runs[2].path)
    rough = with_overrides(paper_scenario, road={"surface": "rough"})
    decimation = round(1.0 / (paper_scenario.solver.time_step_s * paper_scenario.sensors.sample_rate_hz))
    for crossing, bridge in ((1, {}), (6, DAMAGE)):
        scenario = with_overrides(rough, bridge=bridge) if bridge else rough
        model = build_crossing_model(scenario)
        speed, seed = float(dataset["speed_m_s"][crossing]), int(dataset["seed"][crossing])
        (result,) = solve_crossings(model, [speed], seeds=[seed], road_surface="rough")
        keep = np.arange(0, result.times_s.size, decimation)
        response = result.point_response()
        count = int(dataset["valid_samples"][crossing])
        assert count == keep.size
        stored = dataset.isel(crossing=crossing)
        expected = {"displacement": response.displacement_m, "velocity": response.velocity_m_s,
                    "acceleration": response.acceleration_m_s2, "tyre_loads": -result.tyre_loads_n,
                    "contact_displacement": result.deflection_under_tyres_m,
                    "vehicle_acceleration": result.vehicle_accelerations["vehicle"]}
        for name, values in expected.items():
            np.testing.assert_array_equal(stored[name].values[:count], values[keep].astype(np.float32), err_msg=name)
            assert np.isnan(stored[name].values[count:]).all()
        np.testing.assert_array_equal(dataset["time_s"].values[:count], result.times_s[keep])
    assert dataset.sizes["sample"] == int(dataset["valid_samples"].max())  # padded to the longest crossing


def test_the_ground_truth_is_each_states_modal_model(stores, paper_scenario):
    import xarray

    from bridge_sim.modal import bridge_modal_model
    from vbi_common.scenario import with_overrides

    _, runs = stores
    dataset = xarray.open_zarr(runs[2].path)
    points = paper_scenario.sensor_points
    for name, bridge in (("healthy", {}), ("span2_loss", DAMAGE)):
        scenario = with_overrides(paper_scenario, bridge=bridge) if bridge else paper_scenario
        model = bridge_modal_model(scenario.bridge, "plate")
        truth = dataset.sel(state=name)
        np.testing.assert_array_equal(truth["state_frequencies_hz"].values, model.modal_frequencies_hz)
        np.testing.assert_array_equal(truth["state_damping_ratios"].values, model.damping_ratios)
        shapes = model.shapes([p.x_m for p in points], [p.y_m for p in points])
        np.testing.assert_array_equal(truth["state_mode_shapes"].values, shapes.T)
    drop = 1 - dataset["state_frequencies_hz"].sel(state="span2_loss", mode=1) / \
        dataset["state_frequencies_hz"].sel(state="healthy", mode=1)
    assert 0.0 < float(drop) < 0.2


def _arrays(path):
    import zarr

    group = zarr.open_group(str(path), mode="r")
    return {name: group[name][...] for name in group.array_keys()}, dict(group.attrs)


def test_one_and_two_workers_give_bit_identical_stores(stores):
    _, runs = stores
    (one, one_attrs), (two, two_attrs) = _arrays(runs[1].path), _arrays(runs[2].path)
    assert one.keys() == two.keys() and one_attrs == two_attrs
    for name in one:
        assert one[name].dtype == two[name].dtype, name
        np.testing.assert_array_equal(one[name], two[name], err_msg=name)


def test_resume_completes_an_interrupted_store_identically(stores, tmp_path):
    import zarr

    from vbi.study.run import run_study

    study, runs = stores
    partial = tmp_path / "partial.zarr"
    shutil.copytree(runs[2].path, partial)
    group = zarr.open_group(str(partial), mode="r+")
    for block in (1, 3):  # an interrupted run: these blocks never completed
        region = slice(2 * block, 2 * block + 2)
        group["completed"][region] = False
        group["valid_samples"][region] = 0
        for name in SERIES:
            group[name][region] = np.nan
    resumed = run_study(study, partial, workers=2, resume=True, progress=False)
    assert resumed.skipped_blocks == 2 and resumed.solved == 4 and resumed.completed == 8
    (full, _), (again, _) = _arrays(runs[2].path), _arrays(partial)
    for name in full:
        np.testing.assert_array_equal(full[name], again[name], err_msg=name)


def test_an_existing_store_is_refused_without_resume_and_another_study_with_it(stores, tmp_path, capsys):
    study, runs = stores
    other = write_study(tmp_path, changed("seed", 4))
    code, _, stderr = run_cli(["dataset", other, "--out", runs[2].path], capsys)
    assert code == 2 and "already exists; give --resume" in stderr and stderr.count("\n") == 1
    code, _, stderr = run_cli(["dataset", other, "--out", runs[2].path, "--resume"], capsys)
    assert code == 2 and "was made from another study" in stderr and stderr.count("\n") == 1


def test_a_failing_crossing_is_recorded_not_a_silent_gap(tmp_path, monkeypatch):
    import zarr

    import vbi.coupling
    from vbi.study.schema import load_study
    from vbi.study.store import create_store
    from vbi.study.task import dataset_block

    study = load_study(write_study(tmp_path, STUDY))
    path = create_store(study, tmp_path / "failing.zarr")
    solve = vbi.coupling.solve_crossings

    def failing(model, speeds, seeds=None, **options):
        if seeds == [4] and speeds == [30.0]:
            raise ArithmeticError("diverged\nsecond line")
        return solve(model, speeds, seeds=seeds, **options)

    monkeypatch.setattr(vbi.coupling, "solve_crossings", failing)
    outcomes = dataset_block(study, str(path), 1)  # crossings 2 (30 m/s, seed 3) and 3 (30 m/s, seed 4)
    assert outcomes == [(2, ""), (3, "ArithmeticError: diverged")]
    group = zarr.open_group(str(path), mode="r")
    assert group["completed"][2:4].tolist() == [True, False] and group["error"][3] == "ArithmeticError: diverged"
    assert np.isnan(group["displacement"][3]).all() and group["valid_samples"][3] == 0
    assert not np.isnan(group["displacement"][2, 0]).any() and not group["completed"][0]


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def test_an_unreachable_scheduler_is_one_line_within_its_timeout(tmp_path, capsys):
    from vbi.execution import dask_client

    address = f"tcp://127.0.0.1:{_free_port()}"
    start = time.monotonic()
    with pytest.raises(InputError, match=f"cannot reach the Dask scheduler at {address}"):
        with dask_client(address, timeout_s=2.0):
            pass
    assert time.monotonic() - start < 6.0
    out = tmp_path / "out.zarr"
    start = time.monotonic()
    code, _, stderr = run_cli(["dataset", write_study(tmp_path, STUDY), "--out", out, "--scheduler", address,
                               "--scheduler-timeout-s", "2", "--workers", "3", "--quiet"], capsys)
    assert time.monotonic() - start < 6.0
    assert code == 2 and "within 2 s" in stderr and address in stderr and not out.exists(), stderr
    assert stderr.splitlines()[-1].startswith("vbi: error: --scheduler: cannot reach") and len(stderr.splitlines()) <= 2


@pytest.mark.parametrize("address", ["localhost", "tcp://127.0.0.1:99999", "http://h:1", "tcp://:80"])
def test_a_malformed_scheduler_address_is_refused_before_any_work(tmp_path, capsys, address):
    out = tmp_path / "out.zarr"
    code, _, stderr = run_cli(["dataset", write_study(tmp_path, STUDY), "--out", out, "--scheduler", address],
                              capsys)
    assert code == 2 and "--scheduler: must look like tcp://HOST:PORT" in stderr and not out.exists()


def test_dataset_help(capsys):
    code, stdout, _ = run_cli(["dataset", "--help"], capsys)
    assert code == 0 and "--scheduler" in stdout and "--resume" in stdout and "--workers" in stdout


def test_temperature_levels_have_their_own_ground_truth(tmp_path, paper_scenario):
    import zarr

    from bridge_sim.modal import bridge_modal_model
    from vbi.study.schema import load_study
    from vbi.study.store import create_store
    from vbi_common.scenario import with_overrides

    coefficients = {"healthy": -0.004, "span2_loss": -0.002}
    data = changed("factors.temperature_c", [0.0, 40.0])
    data["factors"]["state"]["healthy"] = {"temperature": {"modulus_coefficient_per_c": -0.004}}
    data["factors"]["state"]["span2_loss"]["temperature"] = {"modulus_coefficient_per_c": -0.002}
    study = load_study(write_study(tmp_path, data))
    group = zarr.open_group(str(create_store(study, tmp_path / "t.zarr")), mode="r")
    assert group["temperature_c"][...].tolist() == [0.0] * 4 + [40.0] * 4 + [0.0] * 4 + [40.0] * 4
    assert group["temperature_index"][...].tolist() == [0] * 4 + [1] * 4 + [0] * 4 + [1] * 4
    assert group["temperature"][...].tolist() == [0.0, 40.0]
    points = paper_scenario.sensor_points
    # the truth is each (state, temperature) bridge the crossings ran on, nothing at the scenario's 20 degC
    assert group["state_frequencies_hz"].shape == (2, 2, 13) and group["state_mode_shapes"].shape == (2, 2, 13, 9)
    assert "state_temperature_frequencies_hz" not in group
    for index, (name, bridge) in enumerate((("healthy", {}), ("span2_loss", DAMAGE))):
        for level, deck in enumerate((0.0, 40.0)):
            hot = with_overrides(paper_scenario, bridge={**bridge, "temperature": {
                "modulus_coefficient_per_c": coefficients[name], "deck_c": deck}})
            model = bridge_modal_model(hot.bridge, "plate")
            np.testing.assert_array_equal(group["state_frequencies_hz"][index, level], model.modal_frequencies_hz)
            np.testing.assert_array_equal(group["state_damping_ratios"][index, level], model.damping_ratios)
            np.testing.assert_array_equal(group["state_mode_shapes"][index, level],
                                          model.shapes([p.x_m for p in points], [p.y_m for p in points]).T)
            assert group["state_mode_kinds"][index, level].tolist() == list(model.kinds)
        # E (1 + c (T - 20)) scales the stiffness alone: every frequency by the square root of its ratio
        cold, warm = group["state_frequencies_hz"][index]
        c = coefficients[name]
        np.testing.assert_allclose(cold / warm, np.sqrt((1 + c * (0.0 - 20.0)) / (1 + c * (40.0 - 20.0))), rtol=1e-9)
    assert not group["completed"][...].any() and np.isnan(group["displacement"][...]).all()


def test_ctrl_c_keeps_what_completed_and_resume_finishes_it(tmp_path):
    import os
    import signal
    import subprocess
    import sys

    import zarr

    from vbi.study.run import run_study
    from vbi.study.schema import load_study

    study_path = write_study(tmp_path, changed("factors.road_profiles", 12))
    out = tmp_path / "interrupted.zarr"
    process = subprocess.Popen([sys.executable, "-m", "vbi.cli", "dataset", str(study_path), "--out", str(out),
                                "--workers", "2", "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 300  # what a stuck run would exceed, not a timing
        while not (out.exists() and zarr.open_group(str(out), mode="r")["completed"][...].any()):
            assert process.poll() is None, process.communicate()
            assert time.monotonic() < deadline, "no crossing completed"
            time.sleep(0.1)
        os.killpg(process.pid, signal.SIGINT)  # as a terminal's Ctrl-C: to every process of the session
        _, stderr = process.communicate(timeout=120)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
    assert process.returncode == 130, stderr
    assert "vbi: interrupted" in stderr and "--resume" in stderr
    group = zarr.open_group(str(out), mode="r")
    before = {name: group[name][...] for name in ("completed", "displacement", "tyre_loads")}
    assert 0 < before["completed"].sum() < 48
    # a block whose task was told to stop may have written some of its arrays: only `completed` says what is valid
    resumed = run_study(load_study(study_path), out, workers=2, resume=True, progress=False)
    assert resumed.completed == 48 and resumed.failed == 0
    done = before["completed"]
    for name in ("displacement", "tyre_loads"):
        np.testing.assert_array_equal(group[name][...][done], before[name][done])


def test_a_heavier_vehicle_variant_adds_its_weight_split_by_the_axle_distances(tmp_path, paper_scenario):
    import json

    import zarr

    from vbi.study.schema import load_study
    from vbi.study.store import create_store
    from vbi.study.task import _MODELS, crossing_model, dataset_block

    extra_kg = 2500.0
    data = changed("factors.vehicle", {"base": {}, "loaded": {"ms_kg": paper_scenario.vehicle.ms_kg + extra_kg}})
    data["factors"]["speed_m_s"] = [30.0]
    data["factors"]["road_profiles"] = 1
    study = load_study(write_study(tmp_path, data))
    path = create_store(study, tmp_path / "vehicles.zarr")
    for block in range(study.block_count):
        dataset_block(study, str(path), block)
    group = zarr.open_group(str(path), mode="r")
    assert group["vehicle"][...].tolist() == ["base", "loaded"]
    # the factorial order: state, vehicle, speed, road profile
    assert list(zip(group["state_name"][...], group["vehicle_name"][...])) == list(
        itertools.product(["healthy", "span2_loss"], ["base", "loaded"]))
    assert group["vehicle_index"][...].tolist() == [0, 1, 0, 1] and group["completed"][...].all()
    assert group["vehicle_model"][...].tolist() == ["seven_dof"] * 2
    parameters = [json.loads(str(text)) for text in group["vehicle_parameters"][...]]
    assert parameters[0] == paper_scenario.vehicle.model_dump()
    assert parameters[1] == {**parameters[0], "ms_kg": paper_scenario.vehicle.ms_kg + extra_kg}
    # by hand: the body's extra weight on the axles in the ratio of the other axle's distance from the centre of
    # gravity (a2 to the front, a1 to the rear), half on each side (the body is laterally centred)
    a1, a2, weight = paper_scenario.vehicle.a1_m, paper_scenario.vehicle.a2_m, extra_kg * 9.81
    front, rear = weight * a2 / (a1 + a2) / 2, weight * a1 / (a1 + a2) / 2
    expected = np.array([front, front, rear, rear])  # front_left, front_right, rear_left, rear_right
    assert group["tyre"][...].tolist() == [f"vehicle/{t}" for t in ("front_left", "front_right", "rear_left",
                                                                      "rear_right")]
    static = group["vehicle_static_tyre_loads"][...]
    np.testing.assert_allclose(static[1] - static[0], expected, rtol=1e-12)
    np.testing.assert_allclose(static[0].sum(), 9.81 * (paper_scenario.vehicle.ms_kg + paper_scenario.vehicle.m1_kg
                                                        + paper_scenario.vehicle.m2_kg), rtol=1e-12)
    # both start in static equilibrium on the same road: the first tyre loads differ by the static loads' difference
    # (float32: within 2 units in the last place of ~6e4 N, 0.008 N)
    loads = group["tyre_loads"][...]
    for base, loaded in ((0, 1), (2, 3)):
        np.testing.assert_allclose(loads[loaded, 0] - loads[base, 0].astype(float), expected, atol=0.008)
        assert (np.nanmean(loads[loaded], axis=0) > np.nanmean(loads[base], axis=0)).all()
    # the per-process model cache keys on the variant
    masses = {crossing_model(study, (0, 0, v)).vehicle.mass_matrix[0, 0] for v in (0, 1)}
    assert masses == {paper_scenario.vehicle.ms_kg, paper_scenario.vehicle.ms_kg + extra_kg}
    assert {key[1][-1] for key in _MODELS if key[0] == study.key} == {0, 1}


def test_without_a_vehicle_factor_the_scenarios_vehicle_is_the_one_level(stores, paper_scenario):
    import json

    import zarr

    _, runs = stores
    group = zarr.open_group(str(runs[2].path), mode="r")
    assert group["vehicle"][...].tolist() == ["scenario"] and (group["vehicle_name"][...] == "scenario").all()
    assert json.loads(str(group["vehicle_parameters"][0])) == paper_scenario.vehicle.model_dump()


def _forces(count: int) -> dict:
    return {"model": "constant_forces", "forces": [{"x_offset_m": -2.0 * i, "load_n": 5.0e4} for i in range(count)]}


BAD_VEHICLES = [
    ("unknown key", {"loaded": {"mass_kg": 1.0}}, "factors.vehicle.loaded: vehicle.mass_kg: unknown key"),
    ("negative mass", {"loaded": {"ms_kg": -1.0}}, "factors.vehicle.loaded: vehicle.ms_kg: "),
    ("bad name", {"bad name!": {}}, "factors.vehicle.bad name!: a vehicle name must match"),
    ("not a mapping", {"loaded": 3}, "factors.vehicle.loaded: "),
    ("no variants", {}, "factors.vehicle: "),
    ("another model, other tyres", {"quarter": {"model": "sprung_mass", "mass_kg": 1.0e4, "stiffness_n_m": 1.0e6}},
     "factors.vehicle.quarter: its tyres ['contact'] and DOFs ['z'] must be the scenario vehicle's"),
]


@pytest.mark.parametrize("label, variants, expected", BAD_VEHICLES, ids=[case[0] for case in BAD_VEHICLES])
def test_bad_vehicle_variants_are_one_line_exit_2(tmp_path, capsys, label, variants, expected):
    from vbi.study.schema import load_study

    path = write_study(tmp_path, changed("factors.vehicle", variants))
    with pytest.raises(ScenarioError) as error:
        load_study(path)
    assert "\n" not in str(error.value) and expected in str(error.value), str(error.value)
    out = tmp_path / "out.zarr"
    code, _, stderr = run_cli(["dataset", path, "--out", out], capsys)
    assert code == 2 and stderr.startswith("vbi: error: ") and stderr.count("\n") == 1 and expected in stderr, stderr
    assert not out.exists()


def test_a_vehicle_variant_with_other_tyres_is_refused_naming_it(tmp_path, capsys):
    scenario = yaml.safe_load(PAPER_SCENARIO.read_text())
    scenario["vehicle"] = _forces(2)
    (tmp_path / "forces.yaml").write_text(yaml.safe_dump(scenario))
    data = changed("scenario", "forces.yaml")
    data["factors"]["vehicle"] = {"two": {}, "three": {"forces": _forces(3)["forces"]}}
    out = tmp_path / "out.zarr"
    code, _, stderr = run_cli(["dataset", write_study(tmp_path, data), "--out", out], capsys)
    assert code == 2 and stderr.count("\n") == 1 and not out.exists(), stderr
    assert "factors.vehicle.three: its tyres ['force_1', 'force_2', 'force_3']" in stderr
    assert "the store's tyre and dof dimensions" in stderr
