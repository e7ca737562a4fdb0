"""Mode pairing between two modal models of one deck (a state and its baseline): the modal assurance criterion on a
dense grid, one-to-one pairs of largest total MAC, the MAC at the sensor points and the frequency change (no other
concern here; the models: :mod:`bridge_sim.modal`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def modal_assurance(shapes_a: np.ndarray, shapes_b: np.ndarray) -> np.ndarray:
    """MAC_kl = |a_k . b_l|^2 / ((a_k . a_k)(b_l . b_l)) of the columns of two shape matrices.

    Parameters
    ----------
    shapes_a, shapes_b : numpy.ndarray
        Mode shapes at the same points, shape (points, modes) each.

    Returns
    -------
    numpy.ndarray
        Shape (modes of a, modes of b), each in [0, 1].
    """
    cross = shapes_a.T @ shapes_b
    return cross**2 / np.outer(np.sum(shapes_a**2, axis=0), np.sum(shapes_b**2, axis=0))


def inspection_grid(model, points_x: int = 61, points_y: int = 11) -> tuple[np.ndarray, np.ndarray]:
    """A dense grid over the deck on which mode shapes are compared.

    Parameters
    ----------
    model : PlateModalModel or ContinuousBeamModalModel
        The deck's modes (its length and width).
    points_x, points_y : int
        Grid points along and across the deck.

    Returns
    -------
    tuple of numpy.ndarray
        x and y of the grid points [m], flattened.
    """
    grid_x, grid_y = np.meshgrid(np.linspace(0.0, model.length_m, points_x), np.linspace(0.0, model.width_m, points_y))
    return grid_x.ravel(), grid_y.ravel()


#: A mode is seen at the sensor points when its RMS there is at least this fraction of its RMS on the dense grid;
#: below it the points lie on its nodal lines and its MAC at the points is a ratio of round-off (not reported).
POINT_VISIBILITY = 1e-3


@dataclass(frozen=True)
class ModePairing:
    """Each mode of a state paired one-to-one with a baseline mode, maximising the total MAC on a dense grid;
    -1 and NaN for a mode left without a partner (a baseline with fewer modes)."""

    baseline_index: np.ndarray  # (modes,) 0-based, -1 unpaired
    mac_grid: np.ndarray  # MAC of the pair on the dense grid
    mac_points: np.ndarray  # MAC of the pair at the sensor points; NaN where either mode is not seen there
    frequency_change: np.ndarray  # f / f_baseline - 1


def point_visibility(model, points_x_m, points_y_m) -> np.ndarray:
    """RMS of each mode shape at the points over its RMS on the dense grid (:func:`inspection_grid`).

    Parameters
    ----------
    model : PlateModalModel or ContinuousBeamModalModel
        The deck's modes.
    points_x_m, points_y_m : array_like
        The sensor points [m].

    Returns
    -------
    numpy.ndarray
        One ratio per mode (below :data:`POINT_VISIBILITY`: the points lie on the mode's nodal lines).
    """
    at_points = model.shapes(points_x_m, points_y_m)
    on_grid = model.shapes(*inspection_grid(model))
    return np.sqrt(np.mean(at_points**2, axis=0) / np.mean(on_grid**2, axis=0))


def pair_modes(model, baseline, points_x_m, points_y_m) -> ModePairing:
    """Pair the modes of ``model`` and ``baseline`` one-to-one by their shapes on a dense grid.

    The pairs are the assignment of largest total MAC (``scipy.optimize.linear_sum_assignment``); the MAC at the
    sensor points is NaN for a mode the points do not see (:data:`POINT_VISIBILITY`).

    Parameters
    ----------
    model, baseline : PlateModalModel or ContinuousBeamModalModel
        The two states' modes of one deck.
    points_x_m, points_y_m : array_like
        The sensor points [m].

    Returns
    -------
    ModePairing
        Per mode of ``model``: its baseline mode, the MAC on the grid and at the points, the frequency change.
    """
    from scipy.optimize import linear_sum_assignment

    grid = inspection_grid(model)
    mac = modal_assurance(model.shapes(*grid), baseline.shapes(*grid))
    rows, columns = linear_sum_assignment(mac, maximize=True)
    index = np.full(model.mode_count, -1)
    index[rows] = columns
    with np.errstate(invalid="ignore", divide="ignore"):
        at_points = modal_assurance(model.shapes(points_x_m, points_y_m), baseline.shapes(points_x_m, points_y_m))
    seen = np.outer(point_visibility(model, points_x_m, points_y_m) >= POINT_VISIBILITY,
                    point_visibility(baseline, points_x_m, points_y_m) >= POINT_VISIBILITY)
    mac_grid, mac_points, change = (np.full(model.mode_count, np.nan) for _ in range(3))
    mac_grid[rows] = mac[rows, columns]
    mac_points[rows] = np.where(seen[rows, columns], at_points[rows, columns], np.nan)
    change[rows] = model.modal_frequencies_hz[rows] / baseline.modal_frequencies_hz[columns] - 1.0
    return ModePairing(index, mac_grid, mac_points, change)
