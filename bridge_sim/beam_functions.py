"""Beam eigenfunctions used as admissible functions of the Rayleigh–Ritz series (eq 12).

* :class:`MultiSpanBeamFunctions` — phi_i(xi): Euler–Bernoulli beam simply supported at both ends and on
  N-1 rigid interior supports (any span lengths), the x-functions of §2.2.
* :class:`FreeFreeBeamFunctions` — psi_j(eta): free–free beam, the two rigid-body functions first, the
  y-functions of §2.2.

Both are written with bounded terms only (sin, cos and decaying exponentials instead of sinh/cosh), so
high-order functions keep full precision: no cosh - cos cancellation. All are normalised to unit mean
square on [0, 1] and are exact solutions of phi'''' = k^4 phi in each span, with k the dimensionless
wavenumber (k^4 = E^(22)_ii of eq 14).
"""

from __future__ import annotations

from functools import cache, cached_property

import numpy as np
from numpy.polynomial.legendre import leggauss

from vbi_common.lti import scipy_extension

_QUADRATURE_POINTS = 96


def brentq(f, a: float, b: float, xtol: float, rtol: float) -> float:
    """``scipy.optimize.brentq(f, a, b, xtol=xtol, rtol=rtol)``: its C solver, without importing scipy.optimize."""
    zeros = scipy_extension("scipy.optimize._zeros")
    if zeros is None:
        from scipy.optimize import brentq as public

        return public(f, a, b, xtol=xtol, rtol=rtol)

    def finite(x: float) -> float:
        value = f(x)
        if np.isnan(value):
            raise ValueError(f"brentq: the function is NaN at x = {x}")
        return value

    return zeros._brentq(finite, a, b, xtol, rtol, 100, (), False, True)


@cache
def _legendre_rule(count: int) -> tuple[np.ndarray, np.ndarray]:
    return leggauss(count)


def _gauss_nodes(start: float, stop: float, count: int = _QUADRATURE_POINTS) -> tuple[np.ndarray, np.ndarray]:
    nodes, weights = _legendre_rule(count)
    half = 0.5 * (stop - start)
    return start + half * (nodes + 1.0), half * weights


def _trig_derivative(arg: np.ndarray, order: int, kind: str) -> np.ndarray:
    """Normalised d^r/ds^r of sin(ks) or cos(ks), divided by k^r."""
    shift = 0.5 * np.pi * order
    return np.sin(arg + shift) if kind == "sin" else np.cos(arg + shift)


class MultiSpanBeamFunctions:
    """Eigenfunctions of a beam on multiple rigid supports, simply supported at both ends (phi_i of eq 12).

    In span j (local coordinate s in [0, l_j], lengths as fractions of the total length) the function is
    A sin ks + B cos ks + C e^{-ks} + D e^{-k(l_j - s)}. Deflection and bending moment vanish at the ends;
    at each interior support the deflection vanishes on both sides and slope and moment are continuous.
    The wavenumbers k are the roots of the determinant of this 4N x 4N system, bracketed by a scan of
    its sign and refined by Brent's method.
    """

    def __init__(self, span_lengths: list[float] | np.ndarray, count: int):
        lengths = np.asarray(span_lengths, dtype=float)
        if lengths.ndim != 1 or lengths.size < 1 or np.any(lengths <= 0):
            raise ValueError("span_lengths must be a non-empty list of positive lengths")
        if count < 1:
            raise ValueError("count must be at least 1")
        self.span_fractions = lengths / lengths.sum()
        self.support_positions = np.concatenate(([0.0], np.cumsum(self.span_fractions)))
        self.support_positions[-1] = 1.0
        self.count = count
        self.wavenumbers = self._find_wavenumbers(count)
        self.coefficients = np.array([self._coefficients(k) for k in self.wavenumbers])

    @property
    def span_count(self) -> int:
        return self.span_fractions.size

    def _system(self, k: np.ndarray) -> np.ndarray:
        """The 4N x 4N boundary/continuity matrix for each wavenumber in k (rows divided by k^r)."""
        k = np.atleast_1d(k)
        n = self.span_count
        matrix = np.zeros((k.size, 4 * n, 4 * n))

        def row(span: int, at_end: bool, order: int) -> np.ndarray:
            length = self.span_fractions[span]
            s = length if at_end else 0.0
            values = np.zeros((k.size, 4 * n))
            values[:, 4 * span + 0] = _trig_derivative(k * s, order, "sin")
            values[:, 4 * span + 1] = _trig_derivative(k * s, order, "cos")
            values[:, 4 * span + 2] = (-1.0) ** order * np.exp(-k * s)
            values[:, 4 * span + 3] = np.exp(-k * (length - s))
            return values

        equations = [row(0, False, 0), row(0, False, 2), row(n - 1, True, 0), row(n - 1, True, 2)]
        for span in range(n - 1):
            equations.append(row(span, True, 0))
            equations.append(row(span + 1, False, 0))
            equations.append(row(span, True, 1) - row(span + 1, False, 1))
            equations.append(row(span, True, 2) - row(span + 1, False, 2))
        for index, values in enumerate(equations):
            matrix[:, index, :] = values
        return matrix

    def _determinant(self, k: float) -> float:
        return float(np.linalg.det(self._system(np.array([k]))[0]))

    def _find_wavenumbers(self, count: int) -> np.ndarray:
        step = np.pi / (40.0 * self.span_count)
        roots: list[float] = []
        low = 0.5 * step
        while len(roots) < count:
            grid = low + step * np.arange(40 * self.span_count * (count + self.span_count + 1) + 1)
            determinants = np.linalg.det(self._system(grid))
            changes = np.nonzero(np.sign(determinants[:-1]) * np.sign(determinants[1:]) < 0)[0]
            for index in changes:
                roots.append(brentq(self._determinant, grid[index], grid[index + 1], xtol=1e-14, rtol=1e-15))
                if len(roots) == count:
                    break
            low = grid[-1]
        return np.array(roots)

    def _coefficients(self, k: float) -> np.ndarray:
        _, _, vh = np.linalg.svd(self._system(np.array([k]))[0])
        coefficients = vh[-1].reshape(1, self.span_count, 4)
        nodes, weights = self.quadrature
        values = self._series(coefficients, np.array([k]), nodes, 0)[:, 0]
        coefficients = coefficients / np.sqrt(np.sum(weights * values**2))
        if self._series(coefficients, np.array([k]), np.array([0.0]), 1)[0, 0] < 0:
            coefficients = -coefficients
        return coefficients[0]

    def _series(self, coefficients: np.ndarray, wavenumbers: np.ndarray, xi: np.ndarray, order: int) -> np.ndarray:
        """d^r/dxi^r of the span series with coefficients (functions, spans, 4) at xi; (points, functions)."""
        span = np.clip(np.searchsorted(self.support_positions, xi, side="right") - 1, 0, self.span_count - 1)
        s = (xi - self.support_positions[span])[:, None]
        remaining = self.span_fractions[span][:, None] - s
        k = wavenumbers[None, :]
        c = coefficients[:, span, :]
        return (
            c[:, :, 0].T * _trig_derivative(k * s, order, "sin")
            + c[:, :, 1].T * _trig_derivative(k * s, order, "cos")
            + c[:, :, 2].T * (-1.0) ** order * np.exp(-k * s)
            + c[:, :, 3].T * np.exp(-k * remaining)
        ) * k**order

    def evaluate(self, xi: np.ndarray, order: int = 0) -> np.ndarray:
        """d^r phi_i / d xi^r at the points xi (in [0, 1]); shape (len(xi), count), all functions at once."""
        return self._series(self.coefficients, self.wavenumbers, np.asarray(xi, dtype=float).ravel(), order)

    @cached_property
    def quadrature(self) -> tuple[np.ndarray, np.ndarray]:
        """Gauss–Legendre nodes and weights on [0, 1], one rule per span (exact to round-off here)."""
        parts = [_gauss_nodes(a, b) for a, b in zip(self.support_positions[:-1], self.support_positions[1:])]
        return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])

    def span_wavenumbers(self) -> np.ndarray:
        """k l_j / L for the first span: the 'beta l' values tabulated for equal-span beams."""
        return self.wavenumbers * self.span_fractions[0]


class FreeFreeBeamFunctions:
    """Free–free beam functions psi_j(eta) on [0, 1] (y-functions of eq 12).

    psi_1 = 1 and psi_2 = sqrt(3)(1 - 2 eta) are the rigid-body translation and rotation; the elastic ones,
    with k the roots of cos k cosh k = 1, are written about the centre zeta = eta - 1/2 as
    cos k zeta + cos(k/2) cosh(k zeta)/cosh(k/2) (symmetric) or
    sin k zeta + sin(k/2) sinh(k zeta)/sinh(k/2) (antisymmetric), with the hyperbolic ratios evaluated
    through decaying exponentials. Function j (0-based) is symmetric about the centreline iff j is even.
    """

    def __init__(self, count: int):
        if count < 1:
            raise ValueError("count must be at least 1")
        self.count = count
        elastic = [
            brentq(lambda k: np.cos(k) - 1.0 / np.cosh(k), n * np.pi, (n + 1) * np.pi, xtol=1e-14, rtol=1e-15)
            for n in range(1, max(count - 2, 0) + 1)
        ]
        self.wavenumbers = np.array([0.0, 0.0] + elastic)[:count]
        nodes, weights = self.quadrature
        self._scale = np.ones(count)
        raw = self.evaluate(nodes)
        self._scale = 1.0 / np.sqrt(weights @ raw**2)

    @cached_property
    def quadrature(self) -> tuple[np.ndarray, np.ndarray]:
        return _gauss_nodes(0.0, 1.0)

    def is_symmetric(self) -> np.ndarray:
        """True where psi_j is symmetric about the centreline eta = 1/2."""
        return np.arange(self.count) % 2 == 0

    def evaluate(self, eta: np.ndarray, order: int = 0) -> np.ndarray:
        """d^r psi_j / d eta^r at the points eta; shape (len(eta), count)."""
        eta = np.asarray(eta, dtype=float).ravel()
        zeta = (eta - 0.5)[:, None]
        values = np.zeros((eta.size, self.count))
        if order == 0:
            values[:, 0] = 1.0
        if self.count > 1 and order <= 1:
            values[:, 1] = -2.0 * np.sqrt(3.0) * (zeta[:, 0] if order == 0 else 1.0)
        if self.count > 2:
            index = np.arange(2, self.count)
            k = self.wavenumbers[index][None, :]
            grow, decay = np.exp(k * (zeta - 0.5)), np.exp(-k * (zeta + 0.5))
            symmetric = (index % 2 == 0)[None, :]
            shift = 0.5 * np.pi * order
            trig = np.where(symmetric, np.cos(k * zeta + shift), np.sin(k * zeta + shift))
            even_part = grow + decay if order % 2 == 0 else grow - decay
            odd_part = grow - decay if order % 2 == 0 else grow + decay
            hyperbolic = np.where(
                symmetric,
                np.cos(0.5 * k) * even_part / (1.0 + np.exp(-k)),
                np.sin(0.5 * k) * odd_part / (1.0 - np.exp(-k)),
            )
            values[:, 2:] = (trig + hyperbolic) * k**order
        return values * self._scale


def overlap_integrals(
    functions: MultiSpanBeamFunctions | FreeFreeBeamFunctions, max_order: int = 2
) -> dict[tuple[int, int], np.ndarray]:
    """E^(rs)_mi = integral of d^r f_m d^s f_i over [0, 1] (eq 14), by per-span Gauss–Legendre quadrature."""
    nodes, weights = functions.quadrature
    derivatives = [functions.evaluate(nodes, order) for order in range(max_order + 1)]
    return {
        (r, s): (derivatives[r] * weights[:, None]).T @ derivatives[s]
        for r in range(max_order + 1)
        for s in range(max_order + 1)
    }


def interval_overlap_integrals(
    functions: MultiSpanBeamFunctions | FreeFreeBeamFunctions, start: float, stop: float, max_order: int = 2
) -> dict[tuple[int, int], np.ndarray]:
    """The integrals of eq 14 over [start, stop] only (in [0, 1]): Gauss–Legendre on every piece between the
    functions' own breakpoints (the supports), so that the integrand is smooth on each piece and a region edge
    between quadrature points is not smeared; at least four points per function on each piece."""
    breakpoints = np.asarray(getattr(functions, "support_positions", [0.0, 1.0]))
    edges = np.unique(np.concatenate(([start, stop], breakpoints[(breakpoints > start) & (breakpoints < stop)])))
    order = max(_QUADRATURE_POINTS, 4 * functions.count)
    parts = [_gauss_nodes(a, b, order) for a, b in zip(edges[:-1], edges[1:])]
    nodes, weights = np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])
    derivatives = [functions.evaluate(nodes, order) for order in range(max_order + 1)]
    return {
        (r, s): (derivatives[r] * weights[:, None]).T @ derivatives[s]
        for r in range(max_order + 1)
        for s in range(max_order + 1)
    }
