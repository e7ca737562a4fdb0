"""The worked example of docs/datasets.md at test size: a dataset's free vibration, identified by covariance-driven
SSI (koma), gives each state's ground-truth f1-f3 within 0.2 %, and the damaged state's f1 change within 0.2 % of
f1 of the true change (docs/oma_example.py does the same on 20 crossings per state). The same crossings through
pyOMA2's SSI (covariance- and data-driven, issue 14) give f1-f3 within 1e-4 of the store's
``state_frequencies_hz`` and zeta1-zeta3 within 5 % of its ``state_damping_ratios``."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("koma.oma")
pytest.importorskip("xarray")

EXAMPLE = Path(__file__).resolve().parents[1] / "docs" / "oma_example.py"
TOLERANCE = 0.002
STATES = ("healthy", "span2_loss")


def _example():
    spec = importlib.util.spec_from_file_location("oma_example", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def identified(tmp_path_factory):
    """Two states x two speeds x two road profiles (8 crossings, 6 s tails) through vbi.study on 2 workers;
    f1-f3 identified per crossing."""
    import xarray

    from vbi.study.run import run_study
    from vbi.study.schema import load_study

    example = _example()
    folder = tmp_path_factory.mktemp("oma")
    study = load_study(example.write_study(folder, [15.0, 25.0], 2, tail_s=6.0, chunk_crossings=2))
    run = run_study(study, folder / "dataset.zarr", workers=2, progress=False)
    assert run.completed == run.crossings == 8 and not run.errors
    dataset = xarray.open_zarr(folder / "dataset.zarr")
    frequencies = example.identify_store(dataset, progress=False)
    return example, dataset, frequencies


def test_the_free_vibration_segment_starts_when_the_vehicle_has_left(identified):
    example, dataset, _ = identified
    times = dataset["time_s"].values
    for crossing in range(dataset.sizes["crossing"]):
        exit_s = float(example.exit_time_s(dataset)[crossing])
        segment = example.free_vibration(dataset, crossing)
        first = int(np.searchsorted(times, exit_s - 1e-9))
        assert segment.shape == (int(dataset["valid_samples"][crossing]) - first, dataset.sizes["point"])
        assert np.isfinite(segment).all() and segment.shape[0] >= 1000  # the 6 s tail at 200 Hz
        # the deck under the tyres: loaded (non-zero deflection) before the exit, off the deck (zero) after it
        contact = dataset["contact_displacement"].isel(crossing=crossing).values
        assert np.abs(contact[first:int(dataset["valid_samples"][crossing])]).max() == 0.0
        assert np.abs(contact[first - 10:first - 1]).min(axis=0)[2:].min() > 0.0  # rear tyres on the deck before


def test_healthy_f1_to_f3_within_0_2_percent_of_the_ground_truth(identified):
    _, dataset, frequencies = identified
    names = dataset["state_name"].values
    truth = dataset["state_frequencies_hz"].values[:, :3]
    for index, state in enumerate(str(s) for s in dataset["state"].values):
        mine = frequencies[names == state]
        assert np.isfinite(mine).all(), f"{state}: a mode not identified in {mine}"
        error = np.abs(mine.mean(axis=0) / truth[index] - 1)
        assert (error <= TOLERANCE).all(), f"{state}: identified {mine.mean(axis=0)}, true {truth[index]}"
        # per crossing too (the segments are noise-free)
        assert (np.abs(mine / truth[index] - 1) <= TOLERANCE).all()
        # and it would fail against the other state's truth: f1 and f3 differ by ~4-5 %, f2 by 0.7 %
        other = truth[1 - index]
        assert (np.abs(mine.mean(axis=0) / other - 1) > TOLERANCE).all()


def test_the_damaged_f1_change_within_0_2_percent_of_f1(identified):
    example, dataset, frequencies = identified
    rows = example.summary(dataset, frequencies)
    healthy, damaged = rows["healthy"], rows["span2_loss"]
    f1 = healthy["true"][0]
    assert damaged["df1_true"] < -0.04 * f1  # the damage is visible: f1 falls by ~4.8 %
    assert abs(damaged["df1_identified"] - damaged["df1_true"]) <= TOLERANCE * f1
    # a change of zero (no damage found) or the change with the states swapped would fail
    assert abs(0.0 - damaged["df1_true"]) > TOLERANCE * f1
    assert abs(-damaged["df1_identified"] - damaged["df1_true"]) > TOLERANCE * f1


def test_identification_does_not_need_the_truth():
    """SSI's modes come from the data alone: a decaying two-mode signal gives its own frequencies (to 0.1 %), and
    a true frequency with no mode near it is matched to nothing."""
    example = _example()
    fs, time = 200.0, np.arange(1200) / 200.0
    modes = [(4.0, 0.02, [1.0, 0.5, -0.3]), (7.5, 0.02, [0.2, -1.0, 0.8])]
    data = sum(np.exp(-z * 2 * np.pi * f * time)[:, None] * np.cos(2 * np.pi * f * np.sqrt(1 - z * z) * time)[:, None]
               * np.array(shape)[None, :] for f, z, shape in modes)
    found, damping = example.identify(data, fs)
    matched = example.match(found, np.array([4.0, 7.5, 10.0]))
    assert np.allclose(matched[:2], [4.0, 7.5], rtol=1e-3) and np.isnan(matched[2])
    # damping comes out low (~0.015-0.018 for 0.02): koma's xcorr_lag divides lag k by N - k, which slows a
    # transient's apparent decay; docs/datasets.md has the numbers
    assert ((damping[np.isin(found, matched[:2])] > 0.01) & (damping[np.isin(found, matched[:2])] < 0.02)).all()


# --- pyOMA2 (PyPI pyoma-2, import pyoma2) -------------------------------------------------------------------------

#: pyOMA2's SSI variants: covariance-driven (SSIcov) and data-driven (SSIdat)
PYOMA2_METHODS = ("cov", "dat")
#: f1-f3 of a noise-free free vibration (the identified system is the store's own, 13 modes, 26 states)
PYOMA2_FREQUENCY_TOLERANCE = 1e-4
PYOMA2_DAMPING_TOLERANCE = 0.05


def pyoma2_modes(data: np.ndarray, fs: float, method: str, block_rows: int = 20,
                 max_order: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """pyOMA2's SSI (``method`` 'cov' or 'dat', docs/oma_example.py's ``pyoma2_poles``: its stable poles, on one BLAS
    thread) on ``data`` (samples x channels at ``fs``), grouped into modes (``group_poles``: split where neighbours
    differ by more than 0.5 %, groups of fewer than 4 dropped). Returns the groups' median frequencies (Hz) and
    damping ratios; nothing in it knows the ground truth."""
    example = _example()
    return example.group_poles(*example.pyoma2_poles(data, fs, method, block_rows, max_order))


@pytest.fixture(scope="module")
def pyoma2_identified(identified):
    """Per SSI variant: f1-f3 and zeta1-zeta3 of every crossing of the store (crossing x mode), each identified
    mode the nearest within 2 % of its state's true frequency (NaN if none)."""
    example, dataset, _ = identified
    fs = float(dataset.attrs["sample_rate_hz"])
    states = [str(s) for s in dataset["state"].values]
    names = dataset["state_name"].values
    truth = dataset["state_frequencies_hz"].values[:, :3]
    results = {}
    for method in PYOMA2_METHODS:
        frequencies = np.full((dataset.sizes["crossing"], 3), np.nan)
        damping = np.full_like(frequencies, np.nan)
        for crossing in range(dataset.sizes["crossing"]):
            found, ratios = pyoma2_modes(example.free_vibration(dataset, crossing), fs, method)
            frequencies[crossing] = example.match(found, truth[states.index(str(names[crossing]))])
            for mode, value in enumerate(frequencies[crossing]):
                if np.isfinite(value):
                    damping[crossing, mode] = ratios[np.argmin(np.abs(found - value))]
        results[method] = frequencies, damping
    return results


def test_pyoma2_is_the_version_of_the_requirements():
    from importlib import metadata

    requirement = next(line for line in (EXAMPLE.parents[1] / "requirements.txt").read_text().splitlines()
                       if line.startswith("pyoma-2=="))
    assert metadata.version("pyoma-2") == requirement.split("==")[1]


@pytest.mark.parametrize("method", PYOMA2_METHODS)
def test_pyoma2_ssi_gives_every_crossings_f1_to_f3_and_damping(identified, pyoma2_identified, method):
    _, dataset, _ = identified
    frequencies, damping = pyoma2_identified[method]
    names = dataset["state_name"].values
    truth = dataset["state_frequencies_hz"].values[:, :3]
    true_damping = dataset["state_damping_ratios"].values[:, :3]
    for index, state in enumerate(str(s) for s in dataset["state"].values):
        mine = frequencies[names == state]
        assert np.isfinite(mine).all(), f"{method} {state}: a mode not identified in {mine}"
        error = np.abs(mine / truth[index] - 1)
        assert (error <= PYOMA2_FREQUENCY_TOLERANCE).all(), f"{method} {state}: {mine} against {truth[index]}"
        assert (np.abs(damping[names == state] / true_damping[index] - 1) <= PYOMA2_DAMPING_TOLERANCE).all(), \
            f"{method} {state}: damping {damping[names == state]} against {true_damping[index]}"
        # against the other state's truth it fails (f1 and f3 differ by ~4-5 %, f2 by 0.7 %)
        assert (np.abs(mine / truth[1 - index] - 1) > PYOMA2_FREQUENCY_TOLERANCE).all()


def test_pyoma2_and_koma_agree_on_the_damaged_f1_change(identified, pyoma2_identified):
    """The f1 change damaged - healthy, from pyOMA2 (either variant) within 1e-4 of f1 of the true change, and
    koma's within its 0.2 %."""
    example, dataset, koma = identified
    names = dataset["state_name"].values
    f1, damaged_f1 = (float(dataset["state_frequencies_hz"].sel(state=state, mode=1)) for state in STATES)
    true_change = damaged_f1 - f1
    for method in PYOMA2_METHODS:
        frequencies, _ = pyoma2_identified[method]
        change = frequencies[names == "span2_loss", 0].mean() - frequencies[names == "healthy", 0].mean()
        assert abs(change - true_change) <= PYOMA2_FREQUENCY_TOLERANCE * f1, (method, change, true_change)
    koma_change = example.summary(dataset, koma)["span2_loss"]["df1_identified"]
    assert abs(koma_change - true_change) <= TOLERANCE * f1


def test_pyoma2_identification_does_not_need_the_truth():
    """A decaying two-mode signal: both SSI variants give its own frequencies and damping ratios, and a true
    frequency with no mode near it is matched to nothing."""
    example = _example()
    fs, time = 200.0, np.arange(1200) / 200.0
    modes = [(4.0, 0.02, [1.0, 0.5, -0.3]), (7.5, 0.03, [0.2, -1.0, 0.8])]
    data = sum(np.exp(-z * 2 * np.pi * f * time)[:, None] * np.cos(2 * np.pi * f * np.sqrt(1 - z * z) * time)[:, None]
               * np.array(shape)[None, :] for f, z, shape in modes)
    for method in PYOMA2_METHODS:
        found, damping = pyoma2_modes(data, fs, method)
        matched = example.match(found, np.array([4.0, 7.5, 10.0]))
        assert np.allclose(matched[:2], [4.0, 7.5], rtol=1e-6) and np.isnan(matched[2]), (method, found)
        ratios = [damping[np.argmin(np.abs(found - f))] for f in matched[:2]]
        assert np.allclose(ratios, [0.02, 0.03], rtol=1e-3), (method, ratios)
