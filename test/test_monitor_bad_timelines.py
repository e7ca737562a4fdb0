"""A corpus of malformed timelines for ``vbi monitor``: each exits 2 with one line naming the field (and the allowed
range), before a cluster starts, and writes nothing — neither ``--out`` nor a half-made store beside it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from test.cli_support import run_cli
from test.conftest import PAPER_SCENARIO

#: A good timeline (an hour of traffic, a scheduled truck, ambient, a daily temperature cycle and one event): every
#: case below changes one thing of it.
GOOD = """\
scenario: paper_three_span.yaml
seed: 0
duration_s: 3600.0
record_s: 600.0
vehicles:
  car: {model: seven_dof}
  truck: msg_config/vehicles/five_axle_articulated.yaml
traffic_flow:
  - lane_offset_m: 1.0
    direction: "+x"
    vehicles_per_hour: 300
    mix: {car: 0.8, truck: 0.2}
    speed_m_s: {mean: 22.0, std: 2.0, min: 12.0, max: 32.0}
    min_headway_s: 1.5
scheduled:
  - {time_s: 120.0, variant: truck, lane_offset_m: 1.0, direction: "+x", speed_m_s: 20.0}
ambient:
  pressure_psd_pa2_per_hz: 1.0
  band_hz: [0.5, 50.0]
temperature:
  reference_c: 20.0
  modulus_coefficient_per_c: -0.003
  mean_c: 12.0
  daily_amplitude_c: 8.0
  start_time_of_day_h: 0.0
events:
  - time_s: 1800.0
    damage: [{x_m: [33.0, 46.2], y_m: [0.0, 10.7], stiffness_factor: 0.7}]
"""
PROFILE = "temperature:\n  reference_c: 20.0\n  modulus_coefficient_per_c: -0.003\n  profile_csv: profile.csv\n"
TEMPERATURE = GOOD[GOOD.index("temperature:"):GOOD.index("events:")]


def replaced(old: str, new: str, files: dict[str, str] | None = None):
    """A change of the good timeline: ``old`` (which must be in it) replaced by ``new``, with ``files`` written
    beside the timeline."""
    assert old in GOOD, old

    def change(folder: Path) -> str:
        for name, content in (files or {}).items():
            (folder / name).write_text(content)
        return GOOD.replace(old, new, 1)

    return change


def with_scenario(old: str, new: str, files: dict[str, str] | None = None):
    """The good timeline on a copy of its scenario with ``old`` replaced by ``new``."""
    scenario = PAPER_SCENARIO.read_text()
    assert old in scenario, old
    return replaced("scenario: paper_three_span.yaml", "scenario: scenario.yaml",
                    {"scenario.yaml": scenario.replace(old, new, 1), **(files or {})})


FLOW = "    vehicles_per_hour: 300\n"
CASES = [
    # the eight of the acceptance
    ("negative_rate", replaced(FLOW, "    vehicles_per_hour: -300\n"),
     ["traffic_flow[0].vehicles_per_hour", "must be 0 to 10000 vehicles/h", "got -300"]),
    ("mix_not_one", replaced("{car: 0.8, truck: 0.2}", "{car: 0.8, truck: 0.3}"),
     ["traffic_flow[0].mix", "sum to 1", "1.1"]),
    ("unknown_variant", replaced("{car: 0.8, truck: 0.2}", "{car: 0.8, bus: 0.2}"),
     ["traffic_flow[0].mix", "unknown variant 'bus'", "car, truck"]),
    ("lane_off_deck", replaced("  - lane_offset_m: 1.0", "  - lane_offset_m: 9.5"),
     ["traffic_flow[0].lane_offset_m", "off the deck", "bridge.width_m = 10.7"]),
    ("record_over_duration", replaced("record_s: 600.0", "record_s: 7200.0"),
     ["record_s must be at most duration_s = 3600"]),
    ("events_out_of_order",
     replaced("events:\n", "events:\n  - {time_s: 2400.0, damage: []}\n"),
     ["events[1].time_s", "after events[0].time_s = 2400", "time order"]),
    ("modulus_not_positive", replaced("reference_c: 20.0\n  modulus_coefficient_per_c: -0.003",
                                             "reference_c: 40.0\n  modulus_coefficient_per_c: 0.05"),
     ["modulus_coefficient_per_c", "must stay positive"]),
    # the file itself
    ("duplicate_key", replaced("seed: 0\n", "seed: 0\nseed: 1\n"), ["duplicate", "seed"]),
    ("unknown_key", replaced("seed: 0\n", "seed: 0\ncolour: grey\n"), ["colour", "timeline schema"]),
    ("yaml_syntax", replaced("band_hz: [0.5, 50.0]", "band_hz: [0.5, 50.0"), ["YAML"]),
    ("not_a_mapping", lambda folder: "- a list\n", ["must be a YAML mapping"]),
    ("missing_field", replaced("record_s: 600.0\n", ""), ["record_s"]),
    ("zero_duration", replaced("duration_s: 3600.0", "duration_s: 0.0"), ["duration_s", "greater than 0"]),
    ("negative_duration", replaced("duration_s: 3600.0", "duration_s: -60.0"), ["duration_s", "greater than 0"]),
    ("duration_over_a_year", replaced("duration_s: 3600.0", "duration_s: 1.0e9"),
     ["duration_s", "31622400"]),
    ("duration_not_samples", replaced("duration_s: 3600.0", "duration_s: 3600.0001"),
     ["duration_s must be a whole number of sensor samples (0.005 s)", "got 3600.0001"]),
    ("record_not_samples", replaced("record_s: 600.0", "record_s: 600.0025"),
     ["record_s must be a whole number of sensor samples (0.005 s)", "got 600.0025"]),
    ("seed_negative", replaced("seed: 0", "seed: -1"), ["seed", "greater than or equal to 0"]),
    ("seed_huge", replaced("seed: 0", f"seed: {2**32}"), ["seed", "less than or equal to"]),
    # the scenario
    ("scenario_missing", replaced("paper_three_span.yaml", "no_such_scenario.yaml"),
     ["scenario", "no_such_scenario.yaml"]),
    ("scenario_traffic", replaced("paper_three_span.yaml", "three_vehicle_traffic.yaml"),
     ["scenario", "has a traffic:"]),
    ("scenario_csv_road",
     with_scenario("  surface: smooth", "  surface: csv\n  profile_csv: road.csv",
                   {"road.csv": "x_m,left_m,right_m\n-50.0,0.0,0.0\n150.0,0.0,0.0\n"}),
     ["scenario", "road.surface csv", "smooth or rough"]),
    # the variants
    ("variant_file_missing", replaced("vehicles/five_axle_articulated.yaml", "vehicles/no_such_truck.yaml"),
     ["vehicles.truck", "no_such_truck.yaml"]),
    ("variant_not_vehicle_file",
     replaced("msg_config/vehicles/five_axle_articulated.yaml", "lorry.yaml", {"lorry.yaml": "colour: red\n"}),
     ["vehicles.truck", "must hold a vehicle: mapping"]),
    ("variant_bad_field", replaced("car: {model: seven_dof}", "car: {model: seven_dof, ms_kg: -1.0}"),
     ["vehicles.car", "ms_kg", "greater than 0"]),
    ("variant_bad_model", replaced("car: {model: seven_dof}", "car: {model: tank}"), ["vehicles.car", "tank"]),
    ("variant_bad_name", replaced("  car: {model: seven_dof}", "  'car one': {model: seven_dof}"),
     ["vehicles", "car one", "pattern"]),
    # the traffic flow
    ("mix_probability_over_one", replaced("{car: 0.8, truck: 0.2}", "{car: 1.2, truck: -0.2}"),
     ["traffic_flow[0].mix.car", "less than or equal to 1"]),
    ("hourly_rates_23", replaced(FLOW, f"    vehicles_per_hour: {[100] * 23}\n"),
     ["traffic_flow[0].vehicles_per_hour", "24 hourly rates", "got 23"]),
    ("rate_over_max", replaced(FLOW, "    vehicles_per_hour: 20000\n"),
     ["traffic_flow[0].vehicles_per_hour", "must be 0 to 10000 vehicles/h", "got 20000"]),
    ("hourly_rate_negative", replaced(FLOW, f"    vehicles_per_hour: {[100] * 3 + [-5] + [100] * 20}\n"),
     ["traffic_flow[0].vehicles_per_hour", "the rate of hour 3 must be 0 to 10000", "got -5"]),
    ("rate_text", replaced(FLOW, "    vehicles_per_hour: busy\n"),
     ["traffic_flow[0].vehicles_per_hour", "must be 0 to 10000", "got 'busy'"]),
    ("speed_min_over_max", replaced("mean: 22.0, std: 2.0, min: 12.0, max: 32.0",
                                    "mean: 22.0, std: 2.0, min: 32.0, max: 12.0"),
     ["traffic_flow[0].speed_m_s", "min <= mean <= max"]),
    ("speed_mean_outside", replaced("mean: 22.0, std: 2.0", "mean: 40.0, std: 2.0"),
     ["traffic_flow[0].speed_m_s", "min <= mean <= max", "mean 40"]),
    ("negative_headway", replaced("min_headway_s: 1.5", "min_headway_s: -1.0"),
     ["traffic_flow[0].min_headway_s", "greater than or equal to 0"]),
    ("direction_unknown", replaced('    direction: "+x"', '    direction: "up"'),
     ["traffic_flow[0].direction", "'+x' or '-x'"]),
    ("deck_never_empty", replaced(FLOW, "    vehicles_per_hour: 5000\n"), ["traffic_flow", "never empty", "600 s"]),
    # the scheduled vehicles
    ("scheduled_after_end", replaced("{time_s: 120.0, variant: truck", "{time_s: 3600.0, variant: truck"),
     ["scheduled[0].time_s", "before duration_s = 3600"]),
    ("scheduled_unknown_variant", replaced("{time_s: 120.0, variant: truck", "{time_s: 120.0, variant: bus"),
     ["scheduled[0].variant", "unknown variant 'bus'"]),
    ("scheduled_off_deck", replaced("variant: truck, lane_offset_m: 1.0", "variant: truck, lane_offset_m: 9.0"),
     ["scheduled[0].lane_offset_m", "off the deck"]),
    ("scheduled_speed_zero", replaced("speed_m_s: 20.0}", "speed_m_s: 0.0}"), ["scheduled[0].speed_m_s"]),
    # the ambient load
    ("band_reversed", replaced("band_hz: [0.5, 50.0]", "band_hz: [50.0, 0.5]"),
     ["ambient.band_hz", "low < high"]),
    ("band_over_nyquist", replaced("band_hz: [0.5, 50.0]", "band_hz: [0.5, 600.0]"),
     ["ambient.band_hz", "Nyquist", "500 Hz"]),
    ("psd_zero", replaced("pressure_psd_pa2_per_hz: 1.0", "pressure_psd_pa2_per_hz: 0.0"),
     ["ambient.pressure_psd_pa2_per_hz", "greater than 0"]),
    ("psd_negative", replaced("pressure_psd_pa2_per_hz: 1.0", "pressure_psd_pa2_per_hz: -1.0"),
     ["ambient.pressure_psd_pa2_per_hz", "greater than 0"]),
    # the temperature
    ("temperature_interval_over_60",
     replaced("start_time_of_day_h: 0.0", "start_time_of_day_h: 0.0\n  interval_s: 120.0"),
     ["temperature.interval_s", "less than or equal to 60"]),
    ("temperature_interval_not_steps",
     replaced("start_time_of_day_h: 0.0", "start_time_of_day_h: 0.0\n  interval_s: 30.0005"),
     ["temperature.interval_s must be a whole number of solver steps"]),
    ("profile_and_mean", replaced("start_time_of_day_h: 0.0", "start_time_of_day_h: 0.0\n  profile_csv: p.csv"),
     ["temperature", "either profile_csv or", "not both"]),
    ("profile_short", replaced(TEMPERATURE, PROFILE, {"profile.csv": "time_s,deck_c\n0.0,10.0\n1800.0,12.0\n"}),
     ["temperature.profile_csv", "3600"]),
    ("profile_malformed", replaced(TEMPERATURE, PROFILE, {"profile.csv": "time_s,deck_c\n0.0,10.0\n3600.0,warm\n"}),
     ["temperature.profile_csv", "profile.csv: row at line 3", "deck_c 'warm' is not a number"]),
    ("profile_missing", replaced(TEMPERATURE, PROFILE), ["temperature.profile_csv", "profile.csv", "does not exist"]),
    ("temperature_over_range", replaced("mean_c: 12.0", "mean_c: 500.0"), ["temperature.mean_c"]),
    # the events
    ("damage_off_deck", replaced("x_m: [33.0, 46.2]", "x_m: [70.0, 90.0]"), ["events[0]", "x_m must lie in [0, 79.2]"]),
    ("damage_stiffer", replaced("stiffness_factor: 0.7", "stiffness_factor: 1.5"),
     ["events[0].damage[0].stiffness_factor", "less than or equal to 1"]),
    ("event_after_end", replaced("  - time_s: 1800.0", "  - time_s: 4000.0"),
     ["events[0].time_s must be before duration_s = 3600"]),
]


@pytest.fixture(autouse=True)
def no_cluster(monkeypatch):
    """Every case fails before a cluster starts."""
    def refuse(*args, **kwargs):
        raise AssertionError("a cluster was started for a bad timeline")

    monkeypatch.setattr("vbi.execution.dask_client", refuse)


def snapshot(folder: Path) -> list[tuple[str, int, int]]:
    """Every file and folder under ``folder``: its path, size and modification time."""
    return sorted((str(path.relative_to(folder)), path.stat().st_size, path.stat().st_mtime_ns)
                  for path in folder.rglob("*"))


def refused(capsys, folder: Path, words: list[str], *extra: str, out: str = "m.zarr") -> str:
    """``vbi monitor timeline.yaml --out OUT`` exits 2 with one line holding ``words`` and writes nothing (neither
    OUT nor a ``.OUT.creating-*`` or lock beside it): the line."""
    before = snapshot(folder)
    code, stdout, stderr = run_cli(["monitor", folder / "timeline.yaml", "--out", folder / out, "--quiet", *extra],
                                   capsys)
    lines = stderr.splitlines()
    assert code == 2, stderr
    assert len(lines) == 1 and lines[0].startswith("vbi: error: "), stderr
    for word in words:
        assert word in lines[0], (word, lines[0])
    assert stdout == ""
    assert snapshot(folder) == before
    return lines[0]


@pytest.mark.parametrize(("change", "words"), [case[1:] for case in CASES], ids=[case[0] for case in CASES])
def test_a_bad_timeline_is_refused_in_one_line(tmp_path, capsys, change, words):
    (tmp_path / "timeline.yaml").write_text(change(tmp_path))
    refused(capsys, tmp_path, words)


def test_a_store_bigger_than_the_free_space_is_refused_before_any_work(tmp_path, capsys, monkeypatch):
    """The store's size (9 points x 3 series x 720,000 samples of float32, 78 MB at least) against the free space,
    before a cluster starts (the autouse fixture) or a file is made."""
    from vbi.monitor.store import store_bytes
    from vbi.monitor.timeline import load_timeline

    (tmp_path / "timeline.yaml").write_text(GOOD)
    needed = store_bytes(load_timeline(tmp_path / "timeline.yaml"))
    assert needed >= 9 * 3 * 720000 * 4
    monkeypatch.setattr("vbi.study.size.free_bytes", lambda folder: needed // 2)
    refused(capsys, tmp_path, ["duration_s", "the store of 3600 s", f"takes up to {needed / 1e9:.3g} GB",
                               f"more than the {needed / 2e9:.3g} GB free"])


@pytest.mark.parametrize(("extra", "words"), [
    (["--scheduler", "localhost"], ["--scheduler: must look like tcp://HOST:PORT"]),
    (["--scheduler", "tcp://127.0.0.1:0"], ["--scheduler: must look like tcp://HOST:PORT", "got 'tcp://127.0.0.1:0'"]),
])
def test_a_bad_scheduler_is_refused(tmp_path, capsys, extra, words):
    (tmp_path / "timeline.yaml").write_text(GOOD)
    refused(capsys, tmp_path, words, *extra)


def test_workers_out_of_range_are_refused_by_the_parser(tmp_path, capsys):
    """--workers is checked as the command line is parsed (as every option value of vbi is): argparse's usage,
    then its one error line naming the option and the range; nothing written."""
    from vbi.execution import max_local_workers

    (tmp_path / "timeline.yaml").write_text(GOOD)
    before = snapshot(tmp_path)
    for workers in ("0", "-1", str(max_local_workers() + 1)):
        code, _, stderr = run_cli(["monitor", tmp_path / "timeline.yaml", "--out", tmp_path / "m.zarr", "--workers",
                                   workers], capsys)
        assert code == 2, stderr
        assert stderr.splitlines()[-1] == (f"vbi monitor: error: argument --workers: must be 1 to "
                                           f"{max_local_workers()} on this machine" + stderr.split("machine", 1)[1]
                                           .rstrip("\n"))
        assert stderr.splitlines()[-1].endswith(f"got {workers}") and "Traceback" not in stderr
    assert snapshot(tmp_path) == before


def test_an_existing_out_without_resume_is_refused(tmp_path, capsys):
    (tmp_path / "timeline.yaml").write_text(GOOD)
    (tmp_path / "m.zarr").mkdir()
    (tmp_path / "m.zarr" / "keep.txt").write_text("mine")
    refused(capsys, tmp_path, ["--out", "m.zarr already exists", "--resume"])
    assert (tmp_path / "m.zarr" / "keep.txt").read_text() == "mine"


def test_resume_on_a_folder_that_is_no_store_is_refused(tmp_path, capsys):
    (tmp_path / "timeline.yaml").write_text(GOOD)
    (tmp_path / "m.zarr").mkdir()
    refused(capsys, tmp_path, ["--resume", "is not a monitoring store"], "--resume")


def test_resume_on_the_store_of_another_timeline_is_refused(tmp_path, capsys):
    """A store made (without a cluster) from the good timeline of another seed is left as it is."""
    from vbi.monitor.model import TimelineModel
    from vbi.monitor.store import create_store
    from vbi.monitor.timeline import load_timeline

    (tmp_path / "timeline.yaml").write_text(GOOD.replace("seed: 0", "seed: 1"))
    create_store(TimelineModel(load_timeline(tmp_path / "timeline.yaml")), tmp_path / "m.zarr")
    assert (tmp_path / "m.zarr" / "zarr.json").is_file()
    (tmp_path / "timeline.yaml").write_text(GOOD)
    refused(capsys, tmp_path, ["--resume", "was made from another timeline", "a new --out"], "--resume")


@pytest.mark.parametrize(("change", "words"), [
    (replaced("seed: 0\n", "seed: 0\nseed: 1\n"), "duplicate key 'seed'"),
    (replaced("{car: 0.8, truck: 0.2}", "{car: 0.8, truck: 0.3}"), "traffic_flow[0].mix"),
], ids=["duplicate_key", "mix_not_one"])
def test_the_installed_command_exits_2(tmp_path, change, words):
    """The vbi script itself: exit status 2, one line on stderr, nothing written."""
    (tmp_path / "timeline.yaml").write_text(change(tmp_path))
    before = snapshot(tmp_path)
    result = subprocess.run([Path(sys.executable).parent / "vbi", "monitor", tmp_path / "timeline.yaml", "--out",
                             tmp_path / "m.zarr"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr
    assert result.stderr.startswith("vbi: error: ") and result.stderr.count("\n") == 1 and words in result.stderr
    assert result.stdout == "" and snapshot(tmp_path) == before


def test_the_corpus_is_large_enough():
    assert len(CASES) >= 25 and len({case[0] for case in CASES}) == len(CASES)


def test_the_good_timeline_passes_every_check(tmp_path):
    """The corpus's base is valid, so each case fails by its own change alone."""
    from vbi.monitor.run import timeline_model
    from vbi.monitor.store import check_store_space
    from vbi.monitor.timeline import load_timeline

    (tmp_path / "timeline.yaml").write_text(GOOD)
    timeline = load_timeline(tmp_path / "timeline.yaml")
    assert len(timeline_model(timeline).groups) > 1
    assert check_store_space(timeline, tmp_path / "m.zarr") > 0
