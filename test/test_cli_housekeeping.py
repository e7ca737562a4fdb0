"""The command line's small promises: --window-steps 0, a closed pipe, what a command imports and the campaign's
process pool."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.signal

from test.cli_support import run_cli
from vbi import studies
from vbi_common.lti import lfilter
from vbi_common.scenario import load_scenario

PAPER_SCENARIO = Path(__file__).resolve().parents[1] / "msg_config" / "paper_three_span.yaml"


def test_window_steps_0_is_the_whole_crossing(tmp_path, capsys):
    """0 is accepted as documented, and means what the scenario's window_steps: 0 means."""
    windowed = tmp_path / "windowed.yaml"
    windowed.write_text(PAPER_SCENARIO.read_text().replace("window_steps: 0 ", "window_steps: 50 "))
    code, whole, err = run_cli(["simulate", PAPER_SCENARIO, "--speed-m-s", "30", "--json"], capsys)
    assert code == 0, err
    code, overridden, err = run_cli(["simulate", windowed, "--speed-m-s", "30", "--window-steps", "0", "--json"],
                                    capsys)
    assert code == 0, err
    assert json.loads(overridden) == json.loads(whole)
    code, stepped, _ = run_cli(["simulate", windowed, "--speed-m-s", "30", "--json"], capsys)
    assert code == 0 and json.loads(stepped) != json.loads(whole)


@pytest.mark.parametrize("argv", [
    ("modes", "--json"),
    ("vehicle-modes",),
    ("simulate", "--speed-m-s", "20"),
])
def test_a_closed_pipe_ends_the_command_quietly(argv):
    """stdout a pipe whose reader has gone (vbi ... | head): no traceback, the status of death by SIGPIPE."""
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        result = subprocess.run([sys.executable, "-m", "vbi.cli", argv[0], str(PAPER_SCENARIO), *argv[1:]],
                                stdout=write_end, stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(write_end)
    assert result.stderr == ""
    assert result.returncode == 141


def test_a_campaign_on_the_pool_is_the_campaign_in_this_process(tmp_path):
    """The workers solve on the parent's model (inherited by fork): the same af.csv as one process."""
    scenario = load_scenario(PAPER_SCENARIO)
    for workers in (1, 2):
        studies.run_campaign(scenario, np.array([20.0, 30.0]), 2, 5, "rough", workers=workers, progress=False,
                             af_csv=tmp_path / f"{workers}" / "af.csv")
    assert (tmp_path / "2" / "af.csv").read_text() == (tmp_path / "1" / "af.csv").read_text()


def test_lfilter_is_scipy_signal_lfilter_to_the_bit():
    rng = np.random.default_rng(3)
    for denominator, dtype in (([1.0, -1.2, 0.5], float), ([1.0, -(0.9 + 0.3j)], complex)):
        x = rng.standard_normal((4, 500)).astype(dtype)
        zi = rng.standard_normal((4, len(denominator) - 1)).astype(dtype)
        expected = scipy.signal.lfilter([1.0], denominator, x, axis=-1, zi=zi)
        for got, want in zip(lfilter([1.0], denominator, x, zi=zi), expected):
            np.testing.assert_array_equal(got, want)


def test_simulate_imports_neither_scipy_signal_nor_matplotlib():
    """The imports that cost more than a crossing stay out of vbi simulate (bench/README.md)."""
    code = ("import sys; from vbi.cli import main; main(['simulate', sys.argv[1], '--speed-m-s', '20']); "
            "print(sorted(m for m in sys.modules if m.startswith(('scipy.signal', 'matplotlib'))), file=sys.stderr)")
    result = subprocess.run([sys.executable, "-c", code, str(PAPER_SCENARIO)], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0 and result.stderr.strip() == "[]"
