"""The mode-shape figure (issue 22, item 20): labels clear of the tick labels, an amplitude scale and y label, the
supports where the scenario puts them, the damage regions, no wide gap between the columns."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from matplotlib.image import imread

from test.cli_support import run_cli
from test.conftest import ROOT
from vbi.plots import mode_shapes_figure
from vbi_common.scenario import load_scenario

DAMAGED = ROOT / "msg_config" / "paper_three_span_damaged.yaml"


@pytest.fixture(scope="module")
def drawn():
    from bridge_sim.modal import bridge_modal_model

    scenario = load_scenario(DAMAGED)
    figure = mode_shapes_figure(bridge_modal_model(scenario.bridge), "damaged", regions=scenario.bridge.damage)
    figure.canvas.draw()
    yield scenario, figure, figure.canvas.get_renderer()
    import matplotlib.pyplot as plt

    plt.close(figure)


def panels(figure):
    return [axis for axis in figure.axes if axis.get_visible() and axis.get_label() != "<colorbar>"]


def visible_tick_labels(axis, renderer):
    labels = [*axis.get_xticklabels(), *axis.get_yticklabels()]
    return [label.get_window_extent(renderer) for label in labels if label.get_visible() and label.get_text()]


def test_eight_panels_with_axis_labels_clear_of_the_tick_labels(drawn):
    _, figure, renderer = drawn
    axes = panels(figure)
    assert len(axes) == 8
    bottom = [axis for axis in axes if axis.get_xlabel()]
    assert len(bottom) == 2 and all("x [m]" in axis.get_xlabel() for axis in bottom)
    assert sum(axis.get_ylabel() == "y [m]" for axis in axes) == 4
    for axis in axes:
        ticks = visible_tick_labels(axis, renderer)
        for text in (axis.xaxis.label, axis.yaxis.label):
            if text.get_text():
                box = text.get_window_extent(renderer)
                assert not any(box.overlaps(tick) for tick in ticks), (axis.get_title(), text.get_text())
    every = [tick for axis in axes for tick in visible_tick_labels(axis, renderer)]
    for first, second in itertools.combinations(every, 2):
        assert not first.overlaps(second)


def test_an_amplitude_scale_from_minus_one_to_one(drawn):
    _, figure, _ = drawn
    bars = [axis for axis in figure.axes if axis.get_label() == "<colorbar>"]
    assert len(bars) == 1 and "Phi_k" in bars[0].get_ylabel()
    assert bars[0].get_ylim() == (-1.0, 1.0)
    for axis in panels(figure):
        mesh = axis.collections[0]
        values = mesh.get_array()
        assert mesh.get_clim() == (-1.0, 1.0) and np.max(np.abs(values)) == pytest.approx(1.0)


def test_supports_and_damage_regions_where_the_scenario_puts_them(drawn):
    scenario, figure, _ = drawn
    supports = np.concatenate(([0.0], np.cumsum(scenario.bridge.span_lengths_m)))
    (x0, x1), (y0, y1) = scenario.bridge.damage[0].x_m, scenario.bridge.damage[0].y_m
    for axis in panels(figure):
        vertical = sorted(line.get_xdata()[0] for line in axis.lines
                          if len(set(line.get_xdata())) == 1 and tuple(line.get_ydata()) == (0, 1))
        np.testing.assert_allclose(vertical, supports, atol=1e-9)
        markers = [line for line in axis.lines if line.get_marker() == "^"]
        assert len(markers) == 1
        np.testing.assert_allclose(markers[0].get_xdata(), supports, atol=1e-9)
        np.testing.assert_allclose(axis.get_xticks(), supports, atol=1e-9)
        outlines = [line for line in axis.lines if len(line.get_xdata()) == 5]
        assert len(outlines) == 1
        assert set(outlines[0].get_xdata()) == {x0, x1} and set(outlines[0].get_ydata()) == {y0, y1}
        assert any(text.get_text() == "x0.7" for text in axis.texts)


def test_the_two_columns_fill_the_width(drawn):
    _, figure, _ = drawn
    boxes = [axis.get_position() for axis in panels(figure)]
    left = [box for box in boxes if box.x0 + 0.5 * box.width < 0.5]
    right = [box for box in boxes if box.x0 + 0.5 * box.width >= 0.5]
    assert len(left) == len(right) == 4
    gap = min(box.x0 for box in right) - max(box.x1 for box in left)
    assert 0 < gap < 0.06
    assert sum(box.width for box in (left[0], right[0])) > 0.75


def test_vbi_modes_plot_writes_the_png(tmp_path, capsys):
    path = tmp_path / "modes.png"
    code, stdout, stderr = run_cli(["modes", DAMAGED, "--plot", path], capsys)
    assert code == 0, stderr
    image = imread(path)
    assert image.shape[1] == 1440 and image.shape[0] < image.shape[1]
    assert image[..., :3].std() > 0.1  # not blank
