"""`vbi simulate` and `vbi campaign` as a user runs them, outputs and bad input."""

import csv
import json
import subprocess
import sys

import pytest

from test.conftest import PAPER_SCENARIO


def vbi(*args):
    return subprocess.run([sys.executable, "-m", "vbi.cli", *args], capture_output=True, text=True)


def test_simulate_json_and_plot(tmp_path):
    plot = tmp_path / "th.png"
    result = vbi("simulate", str(PAPER_SCENARIO), "--speed-m-s", "32.5", "--json", "--plot", str(plot))
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert set(data) == {"speed_m_s", "vehicles", "iterations", "residual", "contact_loss", "points"}
    assert data["vehicles"] == [{"name": "vehicle", "speed_m_s": 32.5, "direction": "+x", "entry_time_s": 0.0}]
    assert data["contact_loss"] is None
    assert data["speed_m_s"] == 32.5 and data["residual"] <= 1e-6
    assert [p["id"] for p in data["points"]] == list(range(1, 10))
    for point in data["points"]:
        assert point["max_static_deflection_m"] > 0
        assert point["amplification_factor"] == pytest.approx(point["max_dynamic_deflection_m"]
                                                              / point["max_static_deflection_m"])
    assert plot.read_bytes()[:4] == b"\x89PNG"


def test_campaign_outputs(tmp_path):
    out = tmp_path / "campaign"
    result = vbi("campaign", str(PAPER_SCENARIO), "--speeds-m-s", "20:25:2.5", "--road", "rough", "--profiles", "2",
                 "--seed", "3", "--out", str(out), "--quiet")
    assert result.returncode == 0, result.stderr
    rows = list(csv.DictReader(open(out / "af.csv")))
    assert len(rows) == 2 * 3 * 9
    assert {row["profile"] for row in rows} == {"3", "4"}
    summary = json.loads((out / "summary.json").read_text())
    assert [s["speed_m_s"] for s in summary["speeds"]] == [20.0, 22.5, 25.0]
    point5 = summary["speeds"][0]["points"][4]
    assert point5["point"] == 5 and point5["min"] <= point5["mean"] <= point5["max"]
    values = [float(r["amplification_factor"]) for r in rows if r["speed_m_s"] == "20" and r["point"] == "5"]
    assert point5["mean"] == pytest.approx(sum(values) / 2)
    assert sorted(p.name for p in out.iterdir()) == ["af.csv", "af_statistics.png", "af_vs_speed.png", "summary.json"]
    again = tmp_path / "again"
    vbi("campaign", str(PAPER_SCENARIO), "--speeds-m-s", "20:25:2.5", "--road", "rough", "--profiles", "2",
        "--seed", "3", "--out", str(again), "--quiet")
    assert (again / "af.csv").read_text() == (out / "af.csv").read_text()


@pytest.mark.parametrize(
    "args, message",
    [
        (("simulate", "--speed-m-s", "0"), "--speed-m-s"),
        (("simulate", "--speed-m-s", "-3"), "--speed-m-s"),
        (("simulate", "--speed-m-s", "20", "--window-steps", "-1"), "--window-steps"),
        (("simulate", "--speed-m-s", "20", "--point", "42"), "--point"),
        (("campaign", "--speeds-m-s", "30:20:1", "--out", "OUT"), "holds no speed"),
        (("campaign", "--speeds-m-s", "10:20:0", "--out", "OUT"), "step must be positive"),
        (("campaign", "--profiles", "0", "--out", "OUT"), "--profiles"),
    ],
)
def test_bad_arguments_exit_2(tmp_path, args, message):
    args = tuple(str(tmp_path / "out") if a == "OUT" else a for a in args)
    result = vbi(args[0], str(PAPER_SCENARIO), *args[1:])
    assert result.returncode == 2
    assert message in result.stderr and "Traceback" not in result.stderr
    assert not (tmp_path / "out").exists()


def test_bad_tolerance_in_scenario(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(PAPER_SCENARIO.read_text().replace("tolerance: 1.0e-6", "tolerance: 0.0"))
    result = vbi("simulate", str(bad), "--speed-m-s", "20")
    assert result.returncode == 2 and "solver.tolerance" in result.stderr


CAMPAIGN = ("campaign", str(PAPER_SCENARIO), "--speeds-m-s", "20:25:2.5", "--road", "rough", "--profiles", "2",
            "--seed", "3", "--quiet")


def test_campaign_on_a_dask_cluster_gives_the_in_process_numbers(tmp_path):
    """The execution layer (a local cluster of 2 workers; an existing cluster by --scheduler, --workers ignored
    with a note) gives af.csv and summary.json those of one process: same AF per crossing, same order, same
    statistics. Byte for byte from workers of one thread each; a worker running two crossings at once in two
    threads gets its arrays at other addresses, and numpy's vector loops then round some sums differently
    (alignment-dependent peeling), so its numbers agree to rounding (1e-12 on AFs near 1, and on their spreads),
    not to the bit."""
    from distributed import LocalCluster

    outs = {name: tmp_path / name for name in ("one", "local", "remote")}
    assert vbi(*CAMPAIGN, "--workers", "1", "--out", str(outs["one"])).returncode == 0
    local = vbi(*CAMPAIGN, "--workers", "2", "--out", str(outs["local"]))
    assert local.returncode == 0, local.stderr
    # no dashboard, and the scheduler's HTTP routes on a port the OS gives (not 8787: tests bind port 0 only)
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=True, host="127.0.0.1", dashboard_address=None,
                      scheduler_kwargs={"dashboard_address": "127.0.0.1:0"}) as cluster:
        remote = vbi(*CAMPAIGN, "--scheduler", cluster.scheduler_address, "--workers", "3", "--out",
                     str(outs["remote"]))
    assert remote.returncode == 0, remote.stderr
    assert remote.stderr.strip() == (f"vbi: note: --workers 3 ignored: the cluster at {cluster.scheduler_address} "
                                     "has its own workers")
    for name in ("af.csv", "summary.json"):
        assert (outs["local"] / name).read_text() == (outs["one"] / name).read_text()
    expected = json.loads((outs["one"] / "summary.json").read_text())
    assert_close(json.loads((outs["remote"] / "summary.json").read_text()), expected, 1e-12)
    with open(outs["one"] / "af.csv") as one, open(outs["remote"] / "af.csv") as remote:
        rows, remote_rows = list(csv.reader(one)), list(csv.reader(remote))
    assert [row[:3] for row in remote_rows] == [row[:3] for row in rows]
    assert all(abs(float(a[3]) - float(b[3])) <= 2e-9 * abs(float(b[3])) for a, b in zip(remote_rows[1:], rows[1:]))


def assert_close(actual, expected, tolerance: float, where: str = "summary") -> None:
    """The same structure and strings, numbers within ``tolerance`` of each other (absolute below 1, else
    relative: the AFs are near 1, their standard deviations a few hundredths)."""
    if isinstance(expected, dict):
        assert isinstance(actual, dict) and actual.keys() == expected.keys(), where
        for key in expected:
            assert_close(actual[key], expected[key], tolerance, f"{where}.{key}")
    elif isinstance(expected, list):
        assert isinstance(actual, list) and len(actual) == len(expected), where
        for index, (a, b) in enumerate(zip(actual, expected)):
            assert_close(a, b, tolerance, f"{where}[{index}]")
    elif isinstance(expected, float) and not isinstance(expected, bool):
        assert abs(actual - expected) <= tolerance * max(1.0, abs(expected)), (where, actual, expected)
    else:
        assert actual == expected, where


def test_campaign_unreachable_scheduler_is_one_line_within_its_timeout(tmp_path):
    import socket
    import time

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        address = f"tcp://127.0.0.1:{probe.getsockname()[1]}"
    out = tmp_path / "out"
    start = time.monotonic()
    result = vbi(*CAMPAIGN, "--scheduler", address, "--scheduler-timeout-s", "2", "--out", str(out))
    assert time.monotonic() - start < 10.0
    assert result.returncode == 2 and "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"vbi: error: --scheduler: cannot reach the Dask scheduler at "
                                                   f"{address} within 2 s"), result.stderr
    assert not out.exists()
    bad = vbi(*CAMPAIGN, "--scheduler", "http://nowhere", "--out", str(out))
    assert bad.returncode == 2 and "--scheduler: must look like tcp://HOST:PORT" in bad.stderr and not out.exists()


def test_campaign_help_names_the_execution_options():
    result = vbi("campaign", "--help")
    assert result.returncode == 0
    assert all(option in result.stdout for option in ("--scheduler", "--scheduler-timeout-s", "--workers"))
