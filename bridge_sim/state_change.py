"""A bridge state changing during a record (a monitoring timeline): the deck's modes at another uniform modulus
(temperature, E(T)), and the modal state [T, T'] carried over to another state's modes by projection (eqs 2–3),
so that the deflection and velocity fields stay continuous (no other concern here; the models:
:mod:`bridge_sim.modal`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from bridge_sim.modal import PlateModalModel

#: Gauss–Legendre points per span and across the width beyond twice the basis' functions: the integrand of
#: :func:`modal_projection` is a product of two smooth functions of each span's basis.
_EXTRA_QUADRATURE_POINTS = 16


def at_modulus_factor(model, factor: float):
    """The same modal model with E times ``factor`` everywhere (a uniform deck temperature, E(T) / E).

    A uniform scale s^2 of the stiffness leaves the eigenvectors of eq 13 (and of the damaged beam's eq 14) and
    their mass normalisation (eq 3) unchanged and multiplies every omega_k by s = sqrt(factor). The damping ratios
    stay as they are for every kind: explicit and modal ratios are given per mode, and eq 5 refitted at the same
    two modes gives alpha -> s alpha, beta -> beta / s, so zeta_k = (alpha / omega_k + beta omega_k) / 2 is unchanged.

    Parameters
    ----------
    model : PlateModalModel or ContinuousBeamModalModel
        The deck's modes at E.
    factor : float
        E(T) / E, positive.

    Returns
    -------
    PlateModalModel or ContinuousBeamModalModel
        The model at E times ``factor``: the same shapes, kinds and damping ratios.

    Raises
    ------
    ValueError
        If ``factor`` is not a positive finite number.
    """
    if not (np.isfinite(factor) and factor > 0.0):
        raise ValueError(f"modulus factor E(T) / E must be a positive finite number, got {factor!r}")
    return replace(model, angular_frequencies_rad_s=model.angular_frequencies_rad_s * np.sqrt(factor))


def _transverse_points(source, target) -> int:
    """Gauss–Legendre points across the width: one for two beams (whose shapes do not depend on y), else enough
    for the products of the plates' y-functions (eq 12)."""
    terms = [model.y_functions.count for model in (source, target) if isinstance(model, PlateModalModel)]
    return 2 * max(terms) + _EXTRA_QUADRATURE_POINTS if terms else 1


def _deck_quadrature(source, target) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gauss–Legendre points (x, y) and weights [m^2] on every span and across the width, enough for the
    products of the two models' basis functions."""
    support = np.concatenate(([0.0], np.cumsum(target.x_functions.span_fractions))) * target.length_m
    count_x = 2 * max(source.x_functions.count, target.x_functions.count) + _EXTRA_QUADRATURE_POINTS
    count_y = _transverse_points(source, target)
    nodes_x, weights_x = np.polynomial.legendre.leggauss(count_x)
    nodes_y, weights_y = np.polynomial.legendre.leggauss(count_y)
    x = np.concatenate([start + 0.5 * (stop - start) * (nodes_x + 1.0) for start, stop in zip(support, support[1:])])
    w_x = np.concatenate([0.5 * (stop - start) * weights_x for start, stop in zip(support, support[1:])])
    y = 0.5 * target.width_m * (nodes_y + 1.0)
    w_y = 0.5 * target.width_m * weights_y
    grid_x, grid_y = np.meshgrid(x, y, indexing="ij")
    return grid_x.ravel(), grid_y.ravel(), np.outer(w_x, w_y).ravel()


def modal_projection(source, target, mass_per_area_kg_m2: float) -> np.ndarray:
    """P = integral of m Phi_target^T Phi_source dA: the modal coordinates of a field in the target's modes.

    A field w = Phi_source T becomes Phi_target (P T), and its rate Phi_target (P T') (eq 2): the mass-weighted best
    fit of the old field in the new modes, since the target's shapes are mass-orthonormal (eq 3). Both states share
    the Ritz functions of eq 12 (the damaged beam a longer basis of the same functions), so with all I J modes of
    the Ritz basis kept, P is orthogonal and the projection exact; with M of them kept, what lies in the modes
    left out is dropped (the norm of each column at most 1). A change of temperature alone gives P = I (the same
    shapes, :func:`at_modulus_factor`) and needs no projection. Gauss–Legendre on every span (the basis functions
    are smooth within a span) and across the width, with twice the basis' functions plus
    :data:`_EXTRA_QUADRATURE_POINTS` points: P(model, model) = I to round-off.

    Parameters
    ----------
    source, target : PlateModalModel or ContinuousBeamModalModel
        The modes before and after the change, of one deck (same spans, length and width).
    mass_per_area_kg_m2 : float
        The deck's mass per area m [kg/m^2] (the shapes' normalisation, eq 3).

    Returns
    -------
    numpy.ndarray
        Shape (target modes, source modes).

    Raises
    ------
    ValueError
        If the two models are not of one deck.
    """
    same_deck = (np.isclose(source.length_m, target.length_m, rtol=1e-12)
                 and np.isclose(source.width_m, target.width_m, rtol=1e-12)
                 and np.allclose(source.x_functions.span_fractions, target.x_functions.span_fractions, rtol=1e-12))
    if not same_deck:
        raise ValueError(f"modal_projection: the two models must be of one deck (same spans and width), got "
                         f"{source.length_m:g} x {source.width_m:g} m and {target.length_m:g} x {target.width_m:g} m")
    x, y, weights = _deck_quadrature(source, target)
    return (target.shapes(x, y) * (mass_per_area_kg_m2 * weights)[:, None]).T @ source.shapes(x, y)


def project_state(projection: np.ndarray, state: np.ndarray) -> np.ndarray:
    """[P T, P T']: modal states [T, T'] of the source's modes in the target's.

    Parameters
    ----------
    projection : numpy.ndarray
        P of :func:`modal_projection`, shape (target modes, source modes).
    state : numpy.ndarray
        States [T, T'], shape (..., 2 source modes).

    Returns
    -------
    numpy.ndarray
        Shape (..., 2 target modes).

    Raises
    ------
    ValueError
        If the state's last axis is not twice the source's modes.
    """
    count = projection.shape[1]
    state = np.asarray(state, dtype=float)
    if state.shape[-1] != 2 * count:
        raise ValueError(f"project_state: a state of {count} modes has {2 * count} entries, got {state.shape[-1]}")
    return np.concatenate((state[..., :count] @ projection.T, state[..., count:] @ projection.T), axis=-1)
