"""`vbi modes`: table, JSON and plot, run as a user would (a subprocess)."""

import json
import subprocess
import sys

from test.conftest import PAPER_SCENARIO


def vbi(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "vbi.cli", *args], capture_output=True, text=True, cwd=cwd)


def test_modes_json_matches_table_1():
    result = vbi("modes", str(PAPER_SCENARIO), "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert set(data) == {"frequencies_hz", "damping_ratios", "kinds"}
    assert [round(f, 2) for f in data["frequencies_hz"][:3]] == [4.79, 6.19, 9.11]
    assert len(data["kinds"]) == 13 and data["kinds"][3] == "torsional"


def test_modes_terms_and_beam():
    result = vbi("modes", str(PAPER_SCENARIO), "--terms", "17x9", "--json")
    assert round(json.loads(result.stdout)["frequencies_hz"][0], 2) == 4.77
    result = vbi("modes", str(PAPER_SCENARIO), "--model", "beam", "--json")
    assert set(json.loads(result.stdout)["kinds"]) == {"flexural"}


def test_modes_table_and_plot(tmp_path):
    plot = tmp_path / "modes.png"
    result = vbi("modes", str(PAPER_SCENARIO), "--plot", str(plot))
    assert result.returncode == 0, result.stderr
    assert "torsional" in result.stdout and "frequency_hz" in result.stdout
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in tmp_path.iterdir()] == ["modes.png"]


def test_bad_terms_and_plot_path(tmp_path):
    for args, field in ((("--terms", "0x5"), "longitudinal_terms"),
                        (("--plot", str(tmp_path / "no" / "x.png")), "--plot")):
        result = vbi("modes", str(PAPER_SCENARIO), *args)
        assert result.returncode == 2
        assert field in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_help():
    for args in (("--help",), ("modes", "--help")):
        result = vbi(*args)
        assert result.returncode == 0 and "usage: vbi" in result.stdout


def test_modes_against_a_baseline(tmp_path):
    """A deck cooled by 15 degrees C (E x 1.045): each mode pairs with its own twin (MAC 1 on the grid and at
    the points) and every frequency changes by sqrt(1.045) - 1 exactly; a damaged span pairs by shape."""
    cooled = tmp_path / "cooled.yaml"
    cooled.write_text(PAPER_SCENARIO.read_text().replace(
        "  modal_basis:", "  temperature: {deck_c: 5.0, modulus_coefficient_per_c: -0.003}\n  modal_basis:", 1))
    result = vbi("modes", str(cooled), "--baseline", str(PAPER_SCENARIO), "--json")
    assert result.returncode == 0, result.stderr
    baseline = json.loads(result.stdout)["baseline"]
    assert baseline["mode"] == list(range(1, 14))
    assert all(abs(change - 100 * (1.045**0.5 - 1)) < 1e-9 for change in baseline["frequency_change_percent"])
    assert min(baseline["mac_grid"]) > 1 - 1e-12
    # modes 6 and 10 are zero at the mid-span points: no MAC there (test/test_modes_baseline.py)
    assert [m is None for m in baseline["mac_points"]] == [i in (5, 9) for i in range(13)]
    assert min(m for m in baseline["mac_points"] if m is not None) > 1 - 1e-12
    damaged = tmp_path / "damaged.yaml"
    damaged.write_text(PAPER_SCENARIO.read_text().replace(
        "  modal_basis:", "  damage: [{x_m: [26.4, 52.8], y_m: [0.0, 10.7], stiffness_factor: 0.7}]\n  modal_basis:",
        1))
    table = vbi("modes", str(damaged), "--baseline", str(PAPER_SCENARIO), "--plot", str(tmp_path / "modes.png"))
    assert table.returncode == 0, table.stderr
    rows = [line.split() for line in table.stdout.splitlines()[2:15]]
    assert [int(row[4]) for row in rows[:3]] == [1, 2, 3] and all(float(row[6]) < 0 for row in rows)
    assert (tmp_path / "modes.png").stat().st_size > 10_000
