"""`vbi modes --baseline` (issue 21 item 10, issue 22 item 17): another deck is refused in one line naming what
differs, other deck data are noted, modes pair one-to-one (the best total MAC, against a brute force over every
permutation), and a mode the sensor points do not see has no MAC at the points (not a ratio of round-off)."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
import yaml

from bridge_sim.modal import bridge_modal_model
from bridge_sim.mode_pairing import POINT_VISIBILITY, inspection_grid, modal_assurance, pair_modes, point_visibility
from test.cli_support import run_cli
from test.conftest import PAPER_SCENARIO
from vbi_common.scenario import with_overrides

#: Span 1 and half of span 2 at half stiffness: the best-matching healthy mode of states 6 and 7 is the same one.
HALF_DECK = [{"x_m": [0.0, 40.0], "y_m": [0.0, 10.7], "stiffness_factor": 0.5}]


def write(folder, name, change) -> str:
    data = yaml.safe_load(PAPER_SCENARIO.read_text())
    change(data)
    path = folder / name
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return str(path)


def points_xy(scenario):
    return [p.x_m for p in scenario.sensor_points], [p.y_m for p in scenario.sensor_points]


@pytest.mark.parametrize("change, expected", [
    (lambda d: d["bridge"].update(span_lengths_m=[30.0, 30.0]),
     "bridge.span_lengths_m [30, 30] against [26.4, 26.4, 26.4]"),
    (lambda d: d["bridge"].update(width_m=9.0), "bridge.width_m 9 against 10.7"),
    (lambda d: d["sensors"].update(points=[{"id": 1, "x_m": 13.2, "y_m": 0.0}]), "1 sensor points against 9"),
    (lambda d: d["sensors"].update(points=[{"id": p, "x_m": 13.2 + 26.4 * ((p - 1) // 3), "y_m": 5.35 * ((p - 1) % 3)}
                                           for p in range(1, 9)] + [{"id": 9, "x_m": 66.0, "y_m": 10.0}]),
     "sensor point 9 at (66, 10) m against point 9 at (66, 10.7) m"),
])
def test_another_deck_is_refused_in_one_line_naming_what_differs(tmp_path, capsys, change, expected):
    other = write(tmp_path, "other.yaml", change)
    for state, baseline in ((other, str(PAPER_SCENARIO)), (str(PAPER_SCENARIO), other)):
        code, stdout, stderr = run_cli(["modes", state, "--baseline", baseline, "--plot", tmp_path / "m.png"], capsys)
        assert code == 2 and stdout == "" and stderr.count("\n") == 1, stderr
        assert stderr.startswith(f"vbi: error: {baseline}: the baseline is another deck (scenario against baseline): ")
        if state == other:
            assert expected in stderr, stderr
        assert not (tmp_path / "m.png").exists()


def test_other_deck_data_are_noted_in_one_line(tmp_path, capsys):
    def thinner(data):
        data["bridge"]["thickness_m"] = 0.9
        data["bridge"]["modal_basis"] = {"longitudinal_terms": 17, "transverse_terms": 9, "modes": 13}

    code, stdout, stderr = run_cli(["modes", write(tmp_path, "thin.yaml", thinner), "--baseline", PAPER_SCENARIO,
                                    "--json"], capsys)
    assert code == 0 and json.loads(stdout)["baseline"]["mode"][:3] == [1, 2, 3]
    assert stderr == ("vbi: note: the baseline differs also in (scenario against baseline) bridge.thickness_m 0.9 "
                      "against 0.95; bridge.modal_basis 17 x 9 terms, 13 modes against 9 x 5, 13 (--terms IxJ solves "
                      "both in one basis): part of each frequency change is theirs\n")


def test_modes_pair_one_to_one_with_the_best_total_mac(paper_scenario):
    """Eight modes of a half-softened deck: the largest MAC of modes 6 and 7 is with one healthy mode, the pairing
    is a permutation, and its total MAC is the largest over all 8! permutations."""
    eight = with_overrides(paper_scenario, **{"bridge.modal_basis": {"modes": 8}})
    healthy = bridge_modal_model(eight.bridge)
    damaged = bridge_modal_model(with_overrides(eight, bridge={"damage": HALF_DECK}).bridge)
    grid = inspection_grid(damaged)
    mac = modal_assurance(damaged.shapes(*grid), healthy.shapes(*grid))
    greedy = np.argmax(mac, axis=1)
    assert np.unique(greedy).size < 8  # the argmax pairing maps two modes to one
    pairing = pair_modes(damaged, healthy, *points_xy(eight))
    assert sorted(pairing.baseline_index.tolist()) == list(range(8))
    permutations = np.array(list(itertools.permutations(range(8))))
    best = mac[np.arange(8), permutations].sum(axis=1).max()
    assert mac[np.arange(8), pairing.baseline_index].sum() == pytest.approx(best, rel=1e-12)
    np.testing.assert_array_equal(pairing.mac_grid, mac[np.arange(8), pairing.baseline_index])
    np.testing.assert_allclose(pairing.frequency_change,
                               damaged.modal_frequencies_hz / healthy.modal_frequencies_hz[pairing.baseline_index] - 1)


def test_a_baseline_with_fewer_modes_leaves_modes_unpaired(paper_scenario, tmp_path, capsys):
    fewer = with_overrides(paper_scenario, **{"bridge.modal_basis": {"modes": 6}})
    pairing = pair_modes(bridge_modal_model(paper_scenario.bridge), bridge_modal_model(fewer.bridge),
                         *points_xy(paper_scenario))
    assert sorted(i for i in pairing.baseline_index if i >= 0) == list(range(6))
    assert (pairing.baseline_index[6:] == -1).all() and np.isnan(pairing.mac_grid[6:]).all()
    baseline = write(tmp_path, "six.yaml", lambda d: d["bridge"]["modal_basis"].update(modes=6))
    code, stdout, _ = run_cli(["modes", PAPER_SCENARIO, "--baseline", baseline, "--json"], capsys)
    result = json.loads(stdout)["baseline"]
    assert code == 0 and result["mode"][6:] == [None] * 7 and result["mac_grid"][6:] == [None] * 7
    code, stdout, _ = run_cli(["modes", PAPER_SCENARIO, "--baseline", baseline], capsys)
    assert code == 0 and stdout.splitlines()[-2].split()[4:] == ["-"] * 5


def test_a_mode_the_points_do_not_see_has_no_mac_at_the_points(paper_scenario, tmp_path, capsys):
    """Issue 22 item 17's MAC of 0.0001 for mode 6: the healthy mode 6 (and 10) is antisymmetric in every span,
    so it is zero at the nine mid-span points; its MAC there was a ratio of round-off. Now it is reported as not
    seen (null, '-') with a footnote; the modes the points see keep their MAC."""
    healthy = bridge_modal_model(paper_scenario.bridge)
    at_points = healthy.shapes(*points_xy(paper_scenario))
    peak = np.abs(healthy.shapes(*inspection_grid(healthy))).max(axis=0)
    unseen = np.flatnonzero(np.abs(at_points).max(axis=0) < 1e-9 * peak)
    assert unseen.tolist() == [5, 9]
    visibility = point_visibility(healthy, *points_xy(paper_scenario))
    assert (visibility[unseen] < POINT_VISIBILITY).all() and np.delete(visibility, unseen).min() > 0.3
    damaged = write(tmp_path, "damaged.yaml", lambda d: d["bridge"].update(
        damage=[{"x_m": [33.0, 46.2], "y_m": [0.0, 10.7], "stiffness_factor": 0.7}]))
    code, stdout, _ = run_cli(["modes", damaged, "--baseline", PAPER_SCENARIO, "--json"], capsys)
    mac_points = json.loads(stdout)["baseline"]["mac_points"]
    assert code == 0 and [i for i, m in enumerate(mac_points) if m is None] == [5, 9]
    assert min(m for m in mac_points if m is not None) > 0.95
    code, stdout, _ = run_cli(["modes", damaged, "--baseline", PAPER_SCENARIO], capsys)
    rows = stdout.splitlines()
    assert rows[2 + 5].split()[-1] == "-" and rows[-1].startswith("MAC_points -: the sensor points lie on the mode's")
