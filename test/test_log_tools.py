"""vbi export and vbi bag repair on logs they cannot (fully) read and on output places they cannot write: one
line ``vbi: error: ...``, exit 2 and nothing written; channels export cannot decode are skipped and named."""

import json
import os
import random
import shutil
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from test.cli_support import run_cli
from test.conftest import ROOT

SAMPLE = ROOT / "bags" / "paper_three_span_20ms.mcap"
TOPICS = ["/clock", "/bridge/sensors/p5/displacement", "/bridge/sensors/p5/acceleration", "/vehicle/vehicle/tyre_loads"]
PER_TOPIC = 40
MAGIC = b"\x89MCAP0\r\n"


def write_log(path: Path, extra=None, chunk_size: int = 1024 * 1024) -> None:
    """The first PER_TOPIC messages of TOPICS of the sample log, record by record; extra(writer, schemas) may
    add channels (schemas: name -> id of the copied schemas)."""
    counts = dict.fromkeys(TOPICS, 0)
    with open(SAMPLE, "rb") as source, open(path, "wb") as output:
        writer = Writer(output, chunk_size=chunk_size)
        writer.start(profile="ros2", library="test_log_tools")
        schemas, channel_ids = {}, {}
        for schema, channel, message in make_reader(source).iter_messages(topics=TOPICS, log_time_order=True):
            if counts[channel.topic] == PER_TOPIC:
                continue
            if schema.name not in schemas:
                schemas[schema.name] = writer.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channel_ids:
                channel_ids[channel.id] = writer.register_channel(channel.topic, channel.message_encoding,
                                                                  schemas[schema.name], channel.metadata)
            writer.add_message(channel_ids[channel.id], message.log_time, message.data, message.publish_time,
                               message.sequence)
            counts[channel.topic] += 1
        if extra is not None:
            extra(writer, schemas)
        writer.finish()


def json_channel(writer: Writer, schemas: dict) -> None:
    """/foo as another tool writes it: JSON messages, a jsonschema schema."""
    schema = writer.register_schema("foo", "jsonschema", json.dumps({"type": "object"}).encode())
    channel = writer.register_channel("/foo", "json", schema)
    for k in range(5):
        writer.add_message(channel, k, json.dumps({"k": k}).encode(), k)


def broken_imu_channel(writer: Writer, schemas: dict) -> None:
    """/vehicle/broken/imu: a CDR Imu channel whose messages are too short to decode."""
    channel = writer.register_channel("/vehicle/broken/imu", "cdr", schemas["sensor_msgs/msg/Imu"])
    for k in range(3):
        writer.add_message(channel, k, b"\x00", k)


def only_json(path: Path) -> None:
    with open(path, "wb") as output:
        writer = Writer(output)
        writer.start(profile="", library="test_log_tools")
        json_channel(writer, {})
        writer.finish()




def one_error_line(stderr: str) -> str:
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith("vbi: error: ") and "Traceback" not in stderr
    return lines[0]


def tree(folder: Path) -> list[str]:
    return sorted(str(path.relative_to(folder)) for path in folder.rglob("*"))


@pytest.fixture(scope="module")
def small_log(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("logs") / "small.mcap"
    write_log(path, chunk_size=4096)
    return path


NOT_MCAP = {
    "garbage": bytes(random.Random(9).randrange(256) for _ in range(3000)),
    "empty": b"",
    "text": b"time_s,value\n0.0,1.0\n",
    "magic_only": MAGIC,
    "header_cut": MAGIC + b"\x01\x20\x00",
}


@pytest.mark.parametrize("kind", list(NOT_MCAP))
def test_repair_refuses_a_file_that_is_not_mcap(kind, tmp_path, capsys):
    source = tmp_path / f"{kind}.mcap"
    source.write_bytes(NOT_MCAP[kind])
    out = tmp_path / "out"
    out.mkdir()
    code, stdout, stderr = run_cli(["bag", "repair", source, out / "repaired.mcap"], capsys)
    assert code == 2
    line = one_error_line(stderr)
    assert str(source) in line and "not an MCAP file" in line
    assert stdout == "" and tree(out) == []


def cut_in_a_chunk(log: Path, cut: Path) -> None:
    """A killed writer's file: log cut in the middle of its fifth chunk."""
    with open(log, "rb") as stream:
        chunk = sorted(make_reader(stream).get_summary().chunk_indexes, key=lambda index: index.chunk_start_offset)[4]
    cut.write_bytes(log.read_bytes()[: chunk.chunk_start_offset + chunk.chunk_length // 2])


def test_repair_still_recovers_a_truncated_log(small_log, tmp_path, capsys):
    cut = tmp_path / "cut.mcap"
    cut_in_a_chunk(small_log, cut)
    repaired = tmp_path / "repaired.mcap"
    code, stdout, stderr = run_cli(["bag", "repair", cut, repaired], capsys)
    assert code == 0, stderr
    with open(repaired, "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert 0 < summary.statistics.message_count < PER_TOPIC * len(TOPICS)
    assert f"{summary.statistics.message_count} messages" in stdout


def test_repair_of_a_complete_log_keeps_every_message(small_log, tmp_path, capsys):
    repaired = tmp_path / "repaired.mcap"
    code, _, stderr = run_cli(["bag", "repair", small_log, repaired], capsys)
    assert code == 0, stderr
    with open(repaired, "rb") as stream:
        assert make_reader(stream).get_summary().statistics.message_count == PER_TOPIC * len(TOPICS)


def test_export_skips_a_json_channel_and_names_it(tmp_path, capsys):
    log = tmp_path / "mixed.mcap"
    write_log(log, json_channel)
    out = tmp_path / "export"
    code, stdout, stderr = run_cli(["export", log, "--out", out], capsys)
    assert code == 0, stderr
    assert stderr.strip().splitlines() == ["vbi: skipped /foo (json encoding)"]
    assert "exported 3 streams" in stdout
    assert tree(out) == ["bridge_sensors_p5_acceleration.csv", "bridge_sensors_p5_displacement.csv", "metadata.json",
                         "streams.npz", "vehicle_vehicle_tyre_loads.csv"]
    arrays = np.load(out / "streams.npz")
    assert arrays["bridge_sensors_p5_displacement__values"].shape == (PER_TOPIC,)
    assert arrays["vehicle_vehicle_tyre_loads__values"].shape == (PER_TOPIC, 4)


def run_record(**values):
    """extra for write_log: a vbi.run Metadata record with these values (JSON strings, as the recorder writes)."""
    def add(writer: Writer, schemas: dict) -> None:
        writer.add_metadata("vbi.run", {key: json.dumps(value) for key, value in values.items()})
    return add


@pytest.mark.parametrize("includes, column", [(True, "acceleration_plus_g_m_s2"), (False, "acceleration_m_s2"),
                                              (None, "linear_acceleration_z_m_s2")])
def test_export_names_the_acceleration_by_its_g_convention(includes, column, tmp_path, capsys):
    """The column says whether the log's bridge accelerations include g (the run record's
    bridge_acceleration_includes_gravity; a log without one does not say), and metadata.json says it again."""
    log = tmp_path / "run.mcap"
    record = {} if includes is None else {"bridge_acceleration_includes_gravity": includes, "gravity_m_s2": 9.81}
    write_log(log, run_record(**record) if includes is not None else None)
    out = tmp_path / "export"
    code, _, stderr = run_cli(["export", log, "--out", out], capsys)
    assert code == 0, stderr
    assert (out / "bridge_sensors_p5_acceleration.csv").read_text().splitlines()[0] == f"time_s,{column}"
    exported = json.loads((out / "metadata.json").read_text())["vbi.export"]
    stream = exported["streams"]["bridge_sensors_p5_acceleration"]
    assert stream["includes_gravity"] is includes and stream["columns"] == [column] and stream["units"] == ["m/s^2"]
    assert exported["gravity_m_s2"] == 9.81
    assert list(np.load(out / "streams.npz")["bridge_sensors_p5_acceleration__columns"]) == [column]


def test_export_names_every_column_with_its_units(tmp_path, capsys):
    """CSV headers and streams.npz's __columns: displacement in m, tyre loads per tyre in N; metadata.json has the
    tyre names. The sample log's first tyre loads are the static ones: down positive, they sum to the weight."""
    log = tmp_path / "run.mcap"
    write_log(log)
    out = tmp_path / "export"
    code, _, stderr = run_cli(["export", log, "--out", out], capsys)
    assert code == 0, stderr
    tyres = ["front_left", "front_right", "rear_left", "rear_right"]
    header = (out / "vehicle_vehicle_tyre_loads.csv").read_text().splitlines()[0]
    assert header == "time_s," + ",".join(f"{tyre}_force_n" for tyre in tyres)
    assert (out / "bridge_sensors_p5_displacement.csv").read_text().splitlines()[0] == "time_s,displacement_m"
    arrays = np.load(out / "streams.npz")
    assert list(arrays["vehicle_vehicle_tyre_loads__columns"]) == [f"{tyre}_force_n" for tyre in tyres]
    assert list(arrays["bridge_sensors_p5_displacement__columns"]) == ["displacement_m"]
    exported = json.loads((out / "metadata.json").read_text())["vbi.export"]
    assert exported["tyre_names"] == {"vehicle": tyres} and exported["dof_names"] == {}
    loads = exported["streams"]["vehicle_vehicle_tyre_loads"]
    assert loads["units"] == ["N"] * 4 and loads["topic"] == "/vehicle/vehicle/tyre_loads"
    first = arrays["vehicle_vehicle_tyre_loads__values"][0]
    assert first.sum() == pytest.approx(9.81 * (17000.0 + 600.0 + 1000.0), rel=1e-6) and np.all(first > 0)


def test_export_skips_an_undecodable_channel_and_keeps_the_rest(tmp_path, capsys):
    log = tmp_path / "broken.mcap"
    write_log(log, broken_imu_channel)
    out = tmp_path / "export"
    code, stdout, stderr = run_cli(["export", log, "--out", out], capsys)
    assert code == 0, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vbi: skipped /vehicle/broken/imu (undecodable message: ")
    assert "exported 3 streams" in stdout and not (out / "vehicle_broken_imu.csv").exists()


def test_export_of_only_foreign_channels_is_one_line(tmp_path, capsys):
    log = tmp_path / "json.mcap"
    only_json(log)
    out = tmp_path / "export"
    code, _, stderr = run_cli(["export", log, "--out", out], capsys)
    assert code == 2
    line = one_error_line(stderr)
    assert str(log) in line and "no exportable streams" in line and "skipped /foo (json encoding)" in line
    assert not out.exists()


@pytest.mark.parametrize("kind", ["garbage", "empty", "text"])
def test_export_of_a_file_that_is_not_mcap_is_one_line(kind, tmp_path, capsys):
    source = tmp_path / f"{kind}.mcap"
    source.write_bytes(NOT_MCAP[kind])
    code, _, stderr = run_cli(["export", source, "--out", tmp_path / "export"], capsys)
    assert code == 2
    line = one_error_line(stderr)
    assert str(source) in line and "not an MCAP file" in line
    assert tree(tmp_path) == [source.name]


def test_export_of_a_truncated_log_is_one_line(small_log, tmp_path, capsys):
    cut = tmp_path / "cut.mcap"
    cut_in_a_chunk(small_log, cut)
    code, _, stderr = run_cli(["export", cut, "--out", tmp_path / "export"], capsys)
    assert code == 2
    line = one_error_line(stderr)
    assert str(cut) in line and "vbi bag repair" in line
    assert tree(tmp_path) == [cut.name]


@pytest.fixture
def places(tmp_path, monkeypatch):
    """A working folder (the current one) holding a regular file and an empty folder named like a log."""
    work = tmp_path / "work"
    work.mkdir()
    (work / "notes.txt").write_text("not a folder\n")
    (work / "folder.mcap").mkdir()
    monkeypatch.chdir(work)
    return work


EXPORT_OUT = {
    "empty_string": ("", "--out: must name a folder"),
    "parent_is_a_file": ("notes.txt/export", "is not a folder"),
    "existing_file": ("notes.txt", "is not a directory"),
    "missing_parent": ("no/such/export", "does not exist"),
    "proc": ("/proc/vbi-export", "cannot write in folder '/proc'"),
}


@pytest.mark.parametrize("case", list(EXPORT_OUT))
def test_export_checks_the_output_folder_first(case, places, small_log, capsys):
    out, message = EXPORT_OUT[case]
    before = tree(places)
    code, stdout, stderr = run_cli(["export", small_log, "--out", out], capsys)
    assert code == 2
    line = one_error_line(stderr)
    assert "--out" in line and message in line, line
    assert stdout == "" and tree(places) == before


REPAIR_OUT = {
    "existing_folder": ("folder.mcap", "OUT: 'folder.mcap' is a directory"),
    "parent_is_a_file": ("notes.txt/repaired.mcap", "is not a folder"),
    "missing_parent": ("no/such/repaired.mcap", "does not exist"),
    "proc": ("/proc/vbi-repaired.mcap", "cannot write in folder '/proc'"),
    "empty_string": ("", "must be a .mcap path"),
}


@pytest.mark.parametrize("case", list(REPAIR_OUT))
def test_repair_checks_the_output_path_first(case, places, small_log, capsys):
    out, message = REPAIR_OUT[case]
    before = tree(places)
    code, stdout, stderr = run_cli(["bag", "repair", small_log, out], capsys)
    assert code == 2
    line = one_error_line(stderr)
    assert "OUT" in line and message in line, line
    assert stdout == "" and tree(places) == before


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a read-only folder")
@pytest.mark.parametrize("command", ["export", "repair"])
def test_a_read_only_output_folder_is_one_line(command, tmp_path, small_log, capsys):
    folder = tmp_path / "read_only"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        argv = (["export", small_log, "--out", folder / "export"] if command == "export"
                else ["bag", "repair", small_log, folder / "repaired.mcap"])
        code, _, stderr = run_cli(argv, capsys)
        assert code == 2
        assert "is not writable" in one_error_line(stderr)
        assert tree(folder) == []
    finally:
        folder.chmod(0o755)
        shutil.rmtree(folder)
