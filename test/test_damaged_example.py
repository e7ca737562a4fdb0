"""The shipped damaged example (issue 22, item 17): the paper scenario with one damage region on the 25 x 13 basis,
and the frequencies it gives within the bounds that the stiffness factor sets (Courant-Fischer)."""

from __future__ import annotations

import numpy as np

from test.conftest import PAPER_SCENARIO, ROOT
from vbi_common.input_files import read_yaml
from vbi_common.scenario import load_scenario, parse_scenario

DAMAGED = ROOT / "msg_config" / "paper_three_span_damaged.yaml"


def test_it_is_the_paper_scenario_with_a_damage_region_and_the_25_x_13_basis():
    damaged, paper = read_yaml(DAMAGED.read_text()), read_yaml(PAPER_SCENARIO.read_text())
    assert damaged["bridge"].pop("damage") == [{"x_m": [33.0, 46.2], "y_m": [0.0, 10.7], "stiffness_factor": 0.7}]
    assert damaged["bridge"].pop("modal_basis") == {"longitudinal_terms": 25, "transverse_terms": 13, "modes": 13}
    paper["bridge"].pop("modal_basis")
    for key in ("name", "description"):
        damaged.pop(key), paper.pop(key)
    assert damaged == paper
    assert load_scenario(DAMAGED).name == "paper_three_span_damaged"


def test_its_frequencies_lie_between_the_healthy_deck_and_the_factor_times_it():
    """K_damaged <= K_healthy and K_damaged >= 0.7 K_healthy in the same basis (mass unchanged), so every Ritz
    eigenvalue obeys 0.7 w_k^2 <= w'_k^2 <= w_k^2; the region is in span 2, so its modes drop most there."""
    from bridge_sim.modal import bridge_modal_model

    damaged = load_scenario(DAMAGED)
    data = damaged.model_dump()
    data["bridge"]["damage"] = []
    healthy = parse_scenario(data, "healthy")
    f_damaged = bridge_modal_model(damaged.bridge).modal_frequencies_hz
    f_healthy = bridge_modal_model(healthy.bridge).modal_frequencies_hz
    assert np.all(f_damaged <= f_healthy * (1 + 1e-12))
    assert np.all(f_damaged >= np.sqrt(0.7) * f_healthy * (1 - 1e-12))
    assert 0.03 < 1 - f_damaged[0] / f_healthy[0] < 1 - np.sqrt(0.7)
