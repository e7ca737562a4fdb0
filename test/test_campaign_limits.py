"""`vbi campaign` at scale: memory flat in the number of crossings, absurd sizes refused, Ctrl-C keeps what was
finished, and the output folder checked before any work (issue 16, cases 5 and 7)."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
import tracemalloc

import numpy as np
import pytest

import vbi.study.campaign
from test.cli_support import run_cli, run_vbi
from test.conftest import PAPER_SCENARIO
from vbi import studies
from vbi.coupling import solve_crossings
from vbi_common.errors import InputError
from vbi_common.scenario import with_overrides

WAIT_S = 120.0


@pytest.fixture(scope="module")
def small_scenario(paper_scenario):
    """The paper scenario with a coarse step, six modes and a short tail: ~20 ms a crossing."""
    return with_overrides(
        paper_scenario,
        **{
            "solver": {"time_step_s": 0.005},
            "crossing": {"free_vibration_tail_s": 0.1},
            "bridge.modal_basis": {"longitudinal_terms": 6, "transverse_terms": 2, "modes": 6},
        },
    )






def wait_for(condition, what):
    deadline = time.monotonic() + WAIT_S
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


def test_memory_stays_flat_over_the_crossings(small_scenario, monkeypatch):
    """Traced memory when the 24th profile starts is that when the 6th did: nothing is kept per crossing. The
    road's tile cache (at most vehicle_sim.road._TILE_CACHE_TILES tiles, each profile a new seed's) is emptied
    before each measurement: it is bounded by design, and would fill over the first profiles."""
    import vehicle_sim.road

    traced = []

    def measured(*args, **kwargs):
        vehicle_sim.road._kept_tile_elevation.cache_clear()
        traced.append(tracemalloc.get_traced_memory()[0])
        return solve_crossings(*args, **kwargs)

    monkeypatch.setattr(vbi.study.campaign, "solve_crossings", measured)
    tracemalloc.start()
    try:
        result = studies.run_campaign(small_scenario, np.array([25.0]), 24, 0, "rough", workers=1, progress=False)
    finally:
        tracemalloc.stop()
    assert len(traced) == 24 and result.statistics()["mean"].shape == (1, 9)
    growth_b = traced[23] - traced[5]
    assert growth_b < 20_000, f"{growth_b} bytes more after 18 more crossings"


def test_largest_campaign_starts_at_once(small_scenario, monkeypatch, tmp_path):
    """A campaign of the most crossings allowed runs its first ones without a set-up that grows with their
    number: interrupted at the fourth, it has traced less memory than its AF values alone would take."""
    calls = []

    def interrupted_at_fourth(*args, **kwargs):
        calls.append(1)
        if len(calls) == 4:
            raise KeyboardInterrupt
        return solve_crossings(*args, **kwargs)

    monkeypatch.setattr(vbi.study.campaign, "solve_crossings", interrupted_at_fourth)
    speeds = np.linspace(20.0, 30.0, studies.MAX_SPEEDS)
    profiles = studies.MAX_CROSSINGS // studies.MAX_SPEEDS
    tracemalloc.start()
    try:
        result = studies.run_campaign(small_scenario, speeds, profiles, 0, "rough", workers=1, progress=False,
                                      af_csv=tmp_path / "af.csv")
        peak_b = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    af_values_b = 8 * 9 * studies.MAX_CROSSINGS
    assert peak_b < af_values_b / 2, f"peak {peak_b} bytes"
    assert result.crossings == 3 and not result.complete
    assert len(list(csv.DictReader(open(tmp_path / "af.csv")))) == 3 * 9


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--speeds-m-s", "10:45:0.0000353"],
         "--speeds-m-s: '10:45:0.0000353' holds 991,502 speeds, at most 10,000 allowed"),
        (["--speeds-m-s", "10:45:1e-300"], "at most 10,000 allowed"),
        (["--speeds-m-s", ",".join(str(20 + index * 1e-3) for index in range(10_001))], "10,001 speeds given"),
        (["--road", "rough", "--profiles", "100000"],
         "--profiles: 100,000 profile(s) x 29 speeds is 2,900,000 crossings"),
    ],
    ids=["fine_step", "tiny_step", "long_list", "many_profiles"],
)
def test_absurd_campaign_size_is_one_line(argv, message, tmp_path):
    out = tmp_path / "out"
    code, stderr = run_vbi("campaign", str(PAPER_SCENARIO), *argv, "--out", str(out), "--quiet", timeout_s=WAIT_S)
    assert code == 2
    assert stderr.strip().splitlines() == [stderr.strip()] and message in stderr
    assert not out.exists()


def test_speed_count_is_known_before_the_speeds_exist():
    with pytest.raises(InputError, match="at most 10,000 allowed"):
        studies.parse_speed_range("1:1e300:1e-300")
    assert studies.parse_speed_range("0.04:400:0.04").size == studies.MAX_SPEEDS


def test_ctrl_c_keeps_the_finished_crossings(tmp_path):
    """Ctrl-C (SIGINT to the whole process group, as a terminal sends it) mid-campaign: one line, exit 130, no
    worker traceback, af.csv and summary.json of the finished crossings, no worker left."""
    out = tmp_path / "campaign"
    process = subprocess.Popen(
        [sys.executable, "-m", "vbi.cli", "campaign", str(PAPER_SCENARIO), "--road", "rough", "--profiles", "20",
         "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )
    try:
        def two_crossings_written():
            assert process.poll() is None, process.communicate()
            partial = list(out.glob(".af-*.csv")) if out.is_dir() else []
            return bool(partial) and partial[0].read_text().count("\n") >= 1 + 2 * 9

        wait_for(two_crossings_written, "two crossings in the partial af.csv")
        os.killpg(process.pid, signal.SIGINT)
        # the drain of running tasks, the cluster's close and the plots of what finished take minutes beside other
        # work: the bound is what a stuck campaign would exceed
        stdout, stderr = process.communicate(timeout=5 * WAIT_S)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    assert process.returncode == 130, stderr
    assert "Traceback" not in stderr and len(stderr.strip().splitlines()) == 1, stderr
    assert stderr.startswith("vbi: interrupted after ") and "of 580 crossings" in stderr
    with pytest.raises(ProcessLookupError):
        os.killpg(process.pid, 0)
    assert sorted(path.name for path in out.iterdir()) == ["af.csv", "summary.json"]
    rows = list(csv.DictReader(open(out / "af.csv")))
    summary = json.loads((out / "summary.json").read_text())
    assert len(rows) >= 2 * 9 and len(rows) == 9 * summary["crossings"] and not summary["complete"]
    assert all(float(row["amplification_factor"]) > 0.5 for row in rows)
    assert sum(speed["crossings"] for speed in summary["speeds"]) == summary["crossings"]
    first = [float(row["amplification_factor"]) for row in rows if row["speed_m_s"] == "10" and row["point"] == "5"]
    assert summary["speeds"][0]["points"][4]["mean"] == pytest.approx(np.mean(first))


@pytest.mark.parametrize("case", ["existing_file", "parent_is_a_file", "empty", "unwritable_mount", "read_only_folder"])
def test_output_location_checked_before_any_work(case, tmp_path, monkeypatch, capsys):
    """One line, exit 2, nothing computed (run_campaign never called) and nothing written."""
    (tmp_path / "notes.txt").write_text("keep")
    out = {
        "existing_file": str(tmp_path / "notes.txt"),
        "parent_is_a_file": str(tmp_path / "notes.txt" / "campaign"),
        "empty": "",
        "unwritable_mount": "/proc/vbi-campaign",
        "read_only_folder": str(tmp_path / "locked" / "campaign"),
    }[case]
    if case == "unwritable_mount" and not os.path.isdir("/proc"):
        pytest.skip("no /proc")
    if case == "read_only_folder":
        if os.geteuid() == 0:
            pytest.skip("root writes in a read-only folder (unwritable_mount covers root)")
        (tmp_path / "locked").mkdir(mode=0o555)
    monkeypatch.chdir(tmp_path)

    def no_work(*args, **kwargs):
        raise AssertionError("the campaign started")

    monkeypatch.setattr(studies, "run_campaign", no_work)
    code, _, stderr = run_cli(["campaign", str(PAPER_SCENARIO), "--speeds-m-s", "20", "--out", out, "--quiet"], capsys)
    assert code == 2
    assert len(stderr.strip().splitlines()) == 1 and stderr.startswith("vbi: error: --out"), stderr
    expected = ["locked", "notes.txt"] if case == "read_only_folder" else ["notes.txt"]
    assert sorted(path.name for path in tmp_path.iterdir()) == expected
    assert (tmp_path / "notes.txt").read_text() == "keep"
