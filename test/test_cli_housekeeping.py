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

from test.cli_support import run_cli
from vbi import studies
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


def _fresh_python(code: str) -> None:
    """Run ``code`` in a new interpreter (the C extensions loaded by file before scipy's packages are imported)."""
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                            cwd=PAPER_SCENARIO.parents[1])
    assert result.returncode == 0, result.stderr


def test_lfilter_is_scipy_signal_lfilter_to_the_bit():
    _fresh_python("""
import numpy as np
from vbi_common.lti import lfilter
rng = np.random.default_rng(3)
got = []
cases = (([1.0, -1.2, 0.5], float), ([1.0, -(0.9 + 0.3j)], complex))
for denominator, dtype in cases:
    x = rng.standard_normal((4, 500)).astype(dtype)
    zi = rng.standard_normal((4, len(denominator) - 1)).astype(dtype)
    got.append((denominator, x, zi, lfilter([1.0], denominator, x, zi=zi)))
import scipy.signal
for denominator, x, zi, (y, zf) in got:
    want_y, want_zf = scipy.signal.lfilter([1.0], denominator, x, axis=-1, zi=zi)
    assert np.array_equal(y, want_y) and np.array_equal(zf, want_zf)
""")


def test_the_private_scipy_extensions_load_as_the_fast_path_expects():
    """The C entry points loaded by file (vbi_common.lti.scipy_extension) are there with the signatures used: a scipy
    upgrade that moves or changes them fails here by name, not by falling back silently to the slow imports."""
    _fresh_python("""
import sys
import numpy as np
from vbi_common.lti import scipy_extension
sigtools = scipy_extension("scipy.signal._sigtools")
zeros = scipy_extension("scipy.optimize._zeros")
assert sigtools is not None, "scipy.signal._sigtools: no extension file in this scipy"
assert zeros is not None, "scipy.optimize._zeros: no extension file in this scipy"
assert callable(getattr(sigtools, "_linear_filter", None)), "scipy.signal._sigtools._linear_filter is gone"
assert callable(getattr(zeros, "_brentq", None)), "scipy.optimize._zeros._brentq is gone"
y, zf = sigtools._linear_filter(np.array([1.0]), np.array([1.0, -0.5]), np.ones((1, 3)), -1, np.zeros((1, 1)))
assert np.allclose(y, [[1.0, 1.5, 1.75]]) and np.allclose(zf, [[0.875]]), (y, zf)
assert "scipy.signal" not in sys.modules and "scipy.optimize" not in sys.modules
""")


def test_brentq_is_scipy_optimize_brentq_to_the_bit():
    _fresh_python("""
import numpy as np
from bridge_sim.beam_functions import brentq
function = lambda k: np.cos(k) - 1.0 / np.cosh(k)  # the free-free beam's frequency equation
got = [brentq(function, n * np.pi, (n + 1) * np.pi, 1e-14, 1e-15) for n in range(1, 40)]
import scipy.optimize
assert got == [scipy.optimize.brentq(function, n * np.pi, (n + 1) * np.pi, xtol=1e-14, rtol=1e-15)
               for n in range(1, 40)]
""")


def test_simulate_imports_no_scipy_signal_optimize_or_matplotlib():
    """The imports that cost more than a crossing stay out of vbi simulate (bench/README.md)."""
    code = ("import sys; from vbi.cli import main; main(['simulate', sys.argv[1], '--speed-m-s', '20']); "
            "print(sorted(m for m in sys.modules if m.startswith(('scipy.signal', 'scipy.optimize', 'matplotlib'))),"
            " file=sys.stderr)")
    result = subprocess.run([sys.executable, "-c", code, str(PAPER_SCENARIO)], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0 and result.stderr.strip() == "[]"
