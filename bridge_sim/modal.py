"""Modal models of the deck: mass-normalised mode shapes, frequencies and damping (§2.1–2.2, §3.1).

* :class:`PlateModalModel` — the N-span Kirchhoff plate by Rayleigh–Ritz (eqs 10–14): the eigenproblem
  C A = lambda B A with lambda = m omega^2 a^4 / D, solved by ``scipy.linalg.eigh``.
* :class:`ContinuousBeamModalModel` — the Euler–Bernoulli beam on rigid supports of Table 1 (exact modes,
  EI = E b h^3 / 12, mass m b per unit length); its shapes do not depend on y.

Both expose the same interface: ``angular_frequencies_rad_s``, ``damping_ratios``, ``kinds`` and
``shapes(x, y, x_order, y_order)``, the mass-normalised Phi_k of eq 3 and its derivatives, zero off the deck.
The damage cells are in :mod:`bridge_sim.damage`, the pairing of two states' modes in :mod:`bridge_sim.mode_pairing`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from bridge_sim.beam_functions import (
    FreeFreeBeamFunctions,
    MultiSpanBeamFunctions,
    interval_overlap_integrals,
    overlap_integrals,
)
from bridge_sim.damage import softest_cell, stiffness_cells
from vbi_common.bridge_schema import Bridge, Damping, ExplicitDamping, ModalDamping, RayleighDamping
from vbi_common.choices import BRIDGE_MODEL

FLEXURAL = "flexural"
TORSIONAL = "torsional"


def rayleigh_coefficients(
    omega_a: float, ratio_a: float, omega_b: float, ratio_b: float
) -> tuple[float, float]:
    """alpha, beta of eq 4 such that eq 5, 2 zeta omega = alpha + beta omega^2, holds at two modes.

    Parameters
    ----------
    omega_a, omega_b : float
        Angular frequencies of the two modes [rad/s].
    ratio_a, ratio_b : float
        Their damping ratios.

    Returns
    -------
    tuple of float
        alpha [1/s] and beta [s].
    """
    matrix = np.array([[1.0, omega_a**2], [1.0, omega_b**2]])
    alpha, beta = np.linalg.solve(matrix, [2.0 * ratio_a * omega_a, 2.0 * ratio_b * omega_b])
    return float(alpha), float(beta)


def modal_damping_ratios(damping: Damping, omegas: np.ndarray) -> np.ndarray:
    """zeta_k of every mode: eq 5 with Rayleigh coefficients fitted to two modes, or the ratios given per mode.

    Parameters
    ----------
    damping : Damping
        The scenario's damping (rayleigh, explicit or modal).
    omegas : numpy.ndarray
        Angular frequencies of the modes [rad/s], in order.

    Returns
    -------
    numpy.ndarray
        One ratio per mode.

    Raises
    ------
    ValueError
        If the Rayleigh fit gives a ratio outside [0, 1) (naming the mode and the remedy).
    """
    if isinstance(damping, ExplicitDamping):
        return np.asarray(damping.ratios[: omegas.size], dtype=float)
    if isinstance(damping, ModalDamping):
        return np.asarray(damping.mode_ratios(omegas.size), dtype=float)
    alpha, beta = rayleigh_coefficients(
        omegas[damping.mode_a - 1], damping.ratio_a, omegas[damping.mode_b - 1], damping.ratio_b
    )
    ratios = 0.5 * (alpha / omegas + beta * omegas)
    if np.any(ratios < 0) or np.any(ratios >= 1):
        outside = np.flatnonzero((ratios < 0) | (ratios >= 1))
        raise ValueError(
            f"bridge.damping: the Rayleigh fit (eq 5) gives modal damping ratios outside [0, 1) from mode "
            f"{outside[0] + 1} of {omegas.size} ({ratios.min():.3g} .. {ratios.max():.3g}); choose other modes or "
            "ratios, or give every mode its ratio: damping: {kind: modal, ratio: 0.02} (recommended with "
            "modal_basis: converged)"
        )
    return ratios


@dataclass(frozen=True)
class _ModalBase:
    length_m: float
    width_m: float
    angular_frequencies_rad_s: np.ndarray
    damping_ratios: np.ndarray
    kinds: tuple[str, ...]

    @property
    def modal_frequencies_hz(self) -> np.ndarray:
        return self.angular_frequencies_rad_s / (2.0 * np.pi)

    @property
    def mode_count(self) -> int:
        return self.angular_frequencies_rad_s.size

    def _on_deck(self, x_m: np.ndarray) -> np.ndarray:
        return (x_m >= 0.0) & (x_m <= self.length_m)

    def x_basis(self, x_m, x_order: int = 0) -> np.ndarray:
        """d^p phi_i / dx^p of the longitudinal functions (multi-span beam, eq 12).

        Parameters
        ----------
        x_m : array_like
            Positions along the deck [m].
        x_order : int
            Derivative order p.

        Returns
        -------
        numpy.ndarray
            Shape (points, I).
        """
        x_m = np.asarray(x_m, float).ravel()
        return self.x_functions.evaluate(x_m / self.length_m, x_order) / self.length_m**x_order


@dataclass(frozen=True)
class PlateModalModel(_ModalBase):
    """Rayleigh–Ritz modes of the N-span plate (eqs 12–14); coefficients A_ij mass-normalised (eq 3)."""

    x_functions: MultiSpanBeamFunctions
    y_functions: FreeFreeBeamFunctions
    coefficients: np.ndarray  # (I*J, modes), index i*J + j

    def shapes(self, x_m, y_m, x_order: int = 0, y_order: int = 0) -> np.ndarray:
        """d^(p+q) Phi_k / dx^p dy^q at the points (x, y), zero off the deck.

        Parameters
        ----------
        x_m, y_m : array_like
            Points on the deck [m] (broadcast together).
        x_order, y_order : int
            Derivative orders p, q.

        Returns
        -------
        numpy.ndarray
            Shape (points, modes).
        """
        x_m, y_m = np.broadcast_arrays(np.asarray(x_m, float).ravel(), np.asarray(y_m, float).ravel())
        phi = self.x_functions.evaluate(x_m / self.length_m, x_order) / self.length_m**x_order
        psi = self.y_functions.evaluate(y_m / self.width_m, y_order) / self.width_m**y_order
        basis = (phi[:, :, None] * psi[:, None, :]).reshape(x_m.size, -1)
        return (basis @ self.coefficients) * self._on_deck(x_m)[:, None]

    def path_coefficients(self, y_m: float) -> np.ndarray:
        """C with Phi_k(x, y) = sum_i phi_i(x) C_ik along the line y (eq 12 summed over j).

        Parameters
        ----------
        y_m : float
            The line's lateral position [m].

        Returns
        -------
        numpy.ndarray
            Shape (I, modes).
        """
        psi = self.y_functions.evaluate([y_m / self.width_m])[0]
        count_x = self.x_functions.count
        return np.einsum("ijk,j->ik", self.coefficients.reshape(count_x, psi.size, -1), psi)


@dataclass(frozen=True)
class ContinuousBeamModalModel(_ModalBase):
    """Exact modes of the continuous beam on rigid supports (Table 1, 'Beam model')."""

    x_functions: MultiSpanBeamFunctions
    mass_per_length_kg_m: float
    coefficients: np.ndarray  # (I, modes): mode k = sum_i phi_i C_ik (the identity for a uniform beam)

    def shapes(self, x_m, y_m, x_order: int = 0, y_order: int = 0) -> np.ndarray:
        """Phi_k(x) / sqrt(m b L)-normalised beam modes, constant across the width (zero for y_order > 0); the
        parameters and the returned shape as :meth:`PlateModalModel.shapes`."""
        x_m, _ = np.broadcast_arrays(np.asarray(x_m, float).ravel(), np.asarray(y_m, float).ravel())
        if y_order > 0:
            return np.zeros((x_m.size, self.mode_count))
        phi = self.x_functions.evaluate(x_m / self.length_m, x_order) / self.length_m**x_order
        return (phi @ self.coefficients) * self._scale * self._on_deck(x_m)[:, None]

    @property
    def _scale(self) -> float:
        return 1.0 / np.sqrt(self.mass_per_length_kg_m * self.length_m)

    def path_coefficients(self, y_m: float) -> np.ndarray:
        """C with Phi_k(x) = sum_i phi_i(x) C_ik, normalised (the same on every line).

        Parameters
        ----------
        y_m : float
            The line's lateral position [m] (unused: the beam's shapes do not depend on y).

        Returns
        -------
        numpy.ndarray
            Shape (I, modes).
        """
        return self.coefficients * self._scale


def _singular(bridge: Bridge, problem: str, otherwise: str) -> None:
    """Raise ValueError for an eigenproblem whose eigenvalues are not all positive: with damage, naming the
    softest cell's field (:func:`softest_cell`); else ``otherwise``."""
    softest = softest_cell(bridge)
    if softest is None:
        raise ValueError(otherwise or f"{problem} has eigenvalues that are not all positive")
    raise ValueError(
        f"{softest[2]}: a deck this soft has no positive lowest eigenvalue in {problem} (f1 -> 0, an unbounded "
        f"static deflection); the linear model stands behind a static deflection of at most span/"
        f"{MIN_SPAN_OVER_DEFLECTION:g} (docs/validity.md)")


def uniform_load_modal_forces(model, pressure_pa: float) -> np.ndarray:
    """F_k = -p times the integral of Phi_k over the deck: eq 2's modal force of a uniform downward pressure.

    Gauss–Legendre on every span (the basis functions are smooth within a span) and across the width.

    Parameters
    ----------
    model : PlateModalModel or ContinuousBeamModalModel
        The deck's modes.
    pressure_pa : float
        The pressure p [Pa], downwards.

    Returns
    -------
    numpy.ndarray
        One force per mode [N kg^-1/2] (the shapes are mass-normalised).
    """
    support = np.concatenate(([0.0], np.cumsum(model.x_functions.span_fractions))) * model.length_m
    count_x = model.x_functions.count + 16
    count_y = getattr(model, "y_functions", None)
    count_y = (count_y.count if count_y is not None else 1) + 16
    nodes_x, weights_x = np.polynomial.legendre.leggauss(count_x)
    nodes_y, weights_y = np.polynomial.legendre.leggauss(count_y)
    y = 0.5 * model.width_m * (nodes_y + 1.0)
    w_y = 0.5 * model.width_m * weights_y
    forces = np.zeros(model.mode_count)
    for start, stop in zip(support[:-1], support[1:]):
        x = start + 0.5 * (stop - start) * (nodes_x + 1.0)
        w_x = 0.5 * (stop - start) * weights_x
        grid_x, grid_y = np.meshgrid(x, y, indexing="ij")
        forces -= pressure_pa * np.outer(w_x, w_y).ravel() @ model.shapes(grid_x.ravel(), grid_y.ravel())
    return forces


#: The linear model's validity bound (docs/validity.md): the deck's largest static deflection, under its own
#: weight and a vehicle's, at most its span divided by this.
MIN_SPAN_OVER_DEFLECTION = 100.0


def _plate_stiffness(e: dict, f: dict, aspect: float, ratios: tuple[float, float, float, float]) -> np.ndarray:
    """The strain-energy matrix of eq 13 (divided by D_x) from the integrals E, F of eq 14 over one region.

    ``ratios`` are (D_x, D_y, D_1, D_xy) / D_x of U = 1/2 int [D_x w_xx^2 + 2 D_1 w_xx w_yy + D_y w_yy^2 +
    4 D_xy w_xy^2] dA; the isotropic (1, 1, nu, (1 - nu) / 2) give eq 13 exactly."""
    d_x, d_y, d_1, d_xy = ratios
    return (
        d_x * np.kron(e[2, 2], f[0, 0])
        + d_y * aspect**4 * np.kron(e[0, 0], f[2, 2])
        + d_1 * aspect**2 * (np.kron(e[0, 2], f[2, 0]) + np.kron(e[2, 0], f[0, 2]))
        + 4.0 * d_xy * aspect**2 * np.kron(e[1, 1], f[1, 1])
    )


def _plate_mode_kinds(vectors: np.ndarray, y_functions: FreeFreeBeamFunctions) -> tuple[str, ...]:
    """Torsional where more than half a mode's Ritz coefficients' energy lies on the antisymmetric y-functions."""
    antisymmetric = ~y_functions.is_symmetric()
    energy = vectors.reshape(-1, y_functions.count, vectors.shape[1]) ** 2
    torsional_share = energy[:, antisymmetric, :].sum(axis=(0, 1)) / energy.sum(axis=(0, 1))
    return tuple(TORSIONAL if share > 0.5 else FLEXURAL for share in torsional_share)


def plate_modal_model(bridge: Bridge, terms: tuple[int, int] | None = None) -> PlateModalModel:
    """Solve eq 13 for the scenario's plate with I x J terms.

    D(x, y) is D times the temperature's modulus factor, times each damage cell's factor on that cell
    (:func:`stiffness_cells`, the eq 14 integrals over the cell, exact by Gauss–Legendre per piece). An
    orthotropic deck (``bridge.orthotropy``) has D_x, D_y, D_1, D_xy in eq 13's place (:func:`_plate_stiffness`),
    and the factors multiply all four.

    Parameters
    ----------
    bridge : Bridge
        The scenario's bridge.
    terms : tuple of int, optional
        (I, J); default: the scenario's modal basis.

    Returns
    -------
    PlateModalModel
        The lowest ``modal_basis.modes`` modes, mass-normalised (eq 3), labelled flexural or torsional.

    Raises
    ------
    ValueError
        If the eigenproblem has eigenvalues that are not all positive (a deck too slender, or damage too soft).
    """
    basis = bridge.modal_basis
    count_x, count_y = terms or (basis.longitudinal_terms, basis.transverse_terms)
    length, width = bridge.length_m, bridge.width_m
    x_functions = MultiSpanBeamFunctions(bridge.span_lengths_m, count_x)
    y_functions = FreeFreeBeamFunctions(count_y)
    e = overlap_integrals(x_functions)
    f = overlap_integrals(y_functions)
    aspect = length / width
    ratios = bridge.rigidity_ratios
    stiffness = _plate_stiffness(e, f, aspect, ratios)
    for x_start, x_stop, y_start, y_stop, factor in stiffness_cells(bridge):
        stiffness += (factor - 1.0) * _plate_stiffness(
            interval_overlap_integrals(x_functions, x_start / length, x_stop / length),
            interval_overlap_integrals(y_functions, y_start / width, y_stop / width), aspect, ratios)
    mass = np.kron(e[0, 0], f[0, 0])
    stiffness = 0.5 * (stiffness + stiffness.T)
    mass = 0.5 * (mass + mass.T)
    modes = min(basis.modes, count_x * count_y)
    eigenvalues, vectors = scipy.linalg.eigh(stiffness, mass, subset_by_index=[0, modes - 1])
    if not (np.all(np.isfinite(eigenvalues)) and eigenvalues[0] > 0):
        _singular(bridge, "the plate eigenproblem (eq 13)", (
            f"bridge.span_lengths_m: the plate eigenproblem (eq 13) is numerically singular for a deck of length "
            f"{length:g} m and width {width:g} m (L/b = {aspect:.3g}): its eigenvalues are not all positive; "
            "use the beam model for so slender a deck"))
    rigidity = bridge.flexural_rigidity_n_m * bridge.temperature.modulus_factor
    density = bridge.mass_per_area_kg_m2
    omegas = np.sqrt(eigenvalues * rigidity / (density * length**4))
    coefficients = vectors / np.sqrt(density * length * width)
    return PlateModalModel(length_m=length, width_m=width, angular_frequencies_rad_s=omegas,
                           damping_ratios=modal_damping_ratios(bridge.damping, omegas),
                           kinds=_plate_mode_kinds(vectors, y_functions), x_functions=x_functions,
                           y_functions=y_functions, coefficients=coefficients)


#: Beam functions per mode of the Ritz basis of a damaged beam (a local loss needs many more than it has modes).
DAMAGED_BEAM_TERMS_PER_MODE = 12


def continuous_beam_modal_model(bridge: Bridge, modes: int | None = None) -> ContinuousBeamModalModel:
    """The beam model of Table 1: omega_k = (k_k / L)^2 sqrt(EI / m b) with EI = E b h^3 / 12.

    E is E_x on an orthotropic deck; EI carries the temperature's modulus factor. With damage, EI(x) is the width
    average of the damage cells' factors, and the modes are the Ritz solution on the uniform beam's functions, which
    are mass-orthonormal (M = I; K_ij = integral of EI phi_i'' phi_j'', eq 14).

    Parameters
    ----------
    bridge : Bridge
        The scenario's bridge.
    modes : int, optional
        Modes kept; default: ``modal_basis.modes``.

    Returns
    -------
    ContinuousBeamModalModel
        The modes, flexural.

    Raises
    ------
    ValueError
        If the damaged beam's eigenproblem has eigenvalues that are not all positive.
    """
    modes = modes or bridge.modal_basis.modes
    damping = bridge.damping
    solved = max(modes, damping.mode_a, damping.mode_b) if isinstance(damping, RayleighDamping) else modes
    bending_stiffness = (bridge.youngs_modulus_x_pa * bridge.temperature.modulus_factor * bridge.width_m
                         * bridge.thickness_m**3 / 12.0)
    mass_per_length = bridge.mass_per_area_kg_m2 * bridge.width_m
    cells = stiffness_cells(bridge)
    terms = solved * DAMAGED_BEAM_TERMS_PER_MODE if cells else solved
    x_functions = MultiSpanBeamFunctions(bridge.span_lengths_m, terms)
    eigenvalues = x_functions.wavenumbers**4
    coefficients = np.eye(terms)
    if cells:
        stiffness = np.diag(eigenvalues) + sum(
            (factor - 1.0) * (y1 - y0) / bridge.width_m * interval_overlap_integrals(
                x_functions, x0 / bridge.length_m, x1 / bridge.length_m)[2, 2]
            for x0, x1, y0, y1, factor in cells)
        eigenvalues, coefficients = scipy.linalg.eigh(0.5 * (stiffness + stiffness.T), subset_by_index=[0, solved - 1])
        if not (np.all(np.isfinite(eigenvalues)) and eigenvalues[0] > 0):
            _singular(bridge, "the damaged beam's Ritz eigenproblem (eq 14)", "")
    omegas = np.sqrt(eigenvalues[:solved]) / bridge.length_m**2 * np.sqrt(bending_stiffness / mass_per_length)
    ratios = modal_damping_ratios(damping, omegas)
    return ContinuousBeamModalModel(
        length_m=bridge.length_m,
        width_m=bridge.width_m,
        angular_frequencies_rad_s=omegas[:modes],
        damping_ratios=ratios[:modes],
        kinds=(FLEXURAL,) * modes,
        x_functions=x_functions,
        mass_per_length_kg_m=mass_per_length,
        coefficients=coefficients[:, :modes],
    )


def bridge_modal_model(
    bridge: Bridge, model: str = BRIDGE_MODEL.default, terms: tuple[int, int] | None = None
) -> PlateModalModel | ContinuousBeamModalModel:
    """The deck's modal model by name: 'plate' (Rayleigh–Ritz, eqs 12–14) or 'beam' (Table 1).

    Parameters
    ----------
    bridge : Bridge
        The scenario's bridge.
    model : str
        One of :data:`vbi_common.choices.BRIDGE_MODEL`'s choices (default plate).
    terms : tuple of int, optional
        The plate's (I, J); default: the scenario's modal basis.

    Returns
    -------
    PlateModalModel or ContinuousBeamModalModel

    Raises
    ------
    ValueError
        For another model name, or from the model's eigenproblem.
    """
    if model == "plate":
        return plate_modal_model(bridge, terms)
    if model == "beam":
        return continuous_beam_modal_model(bridge)
    raise ValueError(f"model must be one of {', '.join(BRIDGE_MODEL.choices)}, got {model!r}")
