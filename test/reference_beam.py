"""Exact reference for a continuous Euler–Bernoulli beam: natural frequencies, mode shapes, static deflections.

Used only by tests, as an independent check of the beam model of ``bridge_sim`` (it shares no code with it).

Model
-----
A beam of length L = sum(spans) on rigid point supports at x = 0, x_1, ..., L: w = 0 at every support, the
ends simply supported (moment zero), slope and bending moment continuous over every interior support.
Flexural rigidity EI(x) piecewise constant (pieces anywhere, also across supports), mass per length m uniform.
Free vibration: (EI w'')'' = m omega^2 w; statics: (EI w'')'' = sum of point loads.

Method: exact dynamic stiffness + Wittrick–Williams
---------------------------------------------------
On a uniform element of length l, with beta^4 = m omega^2 / EI and lambda = beta l, the exact solution of
EI w'''' = m omega^2 w from its initial state is the transfer relation z(l) = P(lambda) z(0) in the
length-scaled state z = (w, l w', l^2 w'', l^3 w'''), with

    P[i, j] = a_{j-i}(lambda)               for j >= i,
    P[i, j] = lambda^4 a_{j-i+4}(lambda)    for j < i,      a_n(lambda) = sum_k lambda^(4k) / (4k + n)!

(a_0..a_3 are the Krylov–Duncan functions (cosh + cos)/2, (sinh + sin)/2, (cosh - cos)/2, (sinh - sin)/2 of
lambda divided by lambda^n; the series has positive terms only, so it has no cancellation, and it holds at
lambda = 0, the static case). Solving the transfer relation for the end forces conjugate to (w, w') at both
ends, f = (EI w'''(0), -EI w''(0), -EI w'''(l), EI w''(l)) (the boundary terms of the weak form), gives the
element's exact dynamic stiffness matrix K_e(omega), symmetric, 4 x 4. Every uniform piece is cut into
sub-elements of lambda <= 2: the series is then exact to rounding with 10 terms, nothing overflows, and no
sub-element reaches its first clamped–clamped frequency (lambda = 4.7300), so K_e has no pole. Cutting a
uniform piece changes nothing in the exact solution; it only adds nodes.

Assembly over the nodes (supports, ends of EI pieces, load points, sub-element nodes) with w = 0 removed at
the supports gives the structure's dynamic stiffness K(omega). By the Wittrick–Williams theorem the number of
natural frequencies below omega is J(omega) = J_0 + s{K(omega)}, s = the number of negative eigenvalues of K
and J_0 = the clamped–clamped frequencies of the elements below omega, here 0 by construction. The k-th
natural frequency is found by bisection on J (J(lo) < k <= J(hi)) to about 1e-14 relative, so no root is
missed and repeated or near-coincident roots (equal spans) come out as they are. A mode shape is the null
vector of K(omega_k), each element's w(x) rebuilt from its end values through the same transfer relation.
Statics is the same formulation at omega = 0 (the exact cubic element), with nodes at the loads.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg

#: Largest lambda = beta l of a sub-element (below the first clamped–clamped root 4.7300 of cos cosh = 1).
MAX_ELEMENT_LAMBDA = 2.0
#: Terms of the series a_n(lambda); at lambda = 2 the first omitted term is 2^40 / 40! ~ 1e-36.
_SERIES_TERMS = 10
_SERIES_COEFFICIENTS = np.array(
    [[1.0 / math.factorial(4 * k + n) for n in range(4)] for k in range(_SERIES_TERMS)])
#: Relative width at which the bisection on the Wittrick–Williams count stops.
_FREQUENCY_RTOL = 1e-14
#: Breakpoints closer than this fraction of L are one node.
_MERGE_RTOL = 1e-12
_GAUSS_POINTS, _GAUSS_WEIGHTS = np.polynomial.legendre.leggauss(12)


def piecewise_ei(total_length_m: float, base_ei_n_m2: float,
                 factor_segments: Sequence[tuple[float, float, float]] = ()) -> list[tuple[float, float, float]]:
    """EI pieces (x_start_m, x_end_m, EI_n_m2) covering [0, L]: the base EI times the factor of every segment
    (x_start_m, x_end_m, factor) containing the piece (overlapping segments multiply, as the scenario's damage)."""
    edges = {0.0, float(total_length_m)}
    for start, end, _ in factor_segments:
        edges.update((min(max(start, 0.0), total_length_m), min(max(end, 0.0), total_length_m)))
    edges = sorted(edges)
    pieces = []
    for start, end in zip(edges[:-1], edges[1:]):
        middle = 0.5 * (start + end)
        factor = math.prod(f for a, b, f in factor_segments if a <= middle <= b)
        pieces.append((start, end, base_ei_n_m2 * factor))
    return pieces


def continuous_beam_frequencies_hz(span_lengths_m: Sequence[float],
                                   ei_segments: Sequence[tuple[float, float, float]],
                                   mass_per_length_kg_m: float, count: int) -> np.ndarray:
    """The first ``count`` natural frequencies (Hz, ascending, repeated ones repeated) of the continuous beam.

    ``ei_segments``: (x_start_m, x_end_m, EI_n_m2) pieces covering [0, sum(spans)] without gap or overlap
    (see :func:`piecewise_ei`)."""
    beam = _Beam.build(span_lengths_m, ei_segments, mass_per_length_kg_m)
    return beam.circular_frequencies(count) / (2.0 * math.pi)


def mode_shapes(span_lengths_m: Sequence[float], ei_segments: Sequence[tuple[float, float, float]],
                mass_per_length_kg_m: float, count: int, x_m: Sequence[float] | np.ndarray) -> np.ndarray:
    """w(x) of the first ``count`` modes, shape (count, len(x)): row k is the null vector of K(omega_k) rebuilt
    along the beam, mass-normalised (integral of m w^2 over [0, L] = 1) and signed so that w'(0) > 0. For a
    repeated frequency the rows are vectors of the eigenspace, not necessarily orthogonal to each other."""
    beam = _Beam.build(span_lengths_m, ei_segments, mass_per_length_kg_m)
    x = beam.checked_x(x_m)
    shapes = np.empty((count, x.size))
    for k, omega in enumerate(beam.circular_frequencies(count)):
        mesh = beam.mesh(omega)
        stiffness, scale = mesh.scaled_free_stiffness()
        eigenvalues, eigenvectors = np.linalg.eigh(stiffness)
        dofs = np.zeros(2 * mesh.node_x_m.size)
        dofs[mesh.free_dofs] = scale * eigenvectors[:, np.argmin(np.abs(eigenvalues))]
        gauss_x = (mesh.node_x_m[:-1, None] + 0.5 * (1.0 + _GAUSS_POINTS) * mesh.lengths_m[:, None]).ravel()
        gauss_w = (0.5 * _GAUSS_WEIGHTS * mesh.lengths_m[:, None]).ravel()
        modal_mass = beam.mass_per_length_kg_m * np.sum(gauss_w * mesh.deflection(dofs, gauss_x) ** 2)
        shapes[k] = math.copysign(1.0, dofs[1]) * mesh.deflection(dofs, x) / math.sqrt(modal_mass)
    return shapes


def static_deflection(span_lengths_m: Sequence[float], ei_segments: Sequence[tuple[float, float, float]],
                      load_positions_m: Sequence[float], loads_n: Sequence[float],
                      x_m: Sequence[float] | np.ndarray) -> np.ndarray:
    """w(x) under point loads, exact: w has the sign of the loads (a positive load gives a positive deflection
    under it; for the scenario's z up with loads pushing down, negate)."""
    if len(load_positions_m) != len(loads_n):
        raise ValueError("load_positions_m and loads_n must have the same length")
    beam = _Beam.build(span_lengths_m, ei_segments, 1.0, extra_nodes_m=load_positions_m)
    mesh = beam.mesh(0.0)
    forces = np.zeros(2 * mesh.node_x_m.size)
    np.add.at(forces, 2 * mesh.nearest_node(beam.checked_x(load_positions_m)), np.asarray(loads_n, float))
    stiffness, scale = mesh.scaled_free_stiffness()
    dofs = np.zeros_like(forces)
    dofs[mesh.free_dofs] = scale * np.linalg.solve(stiffness, scale * forces[mesh.free_dofs])
    return mesh.deflection(dofs, beam.checked_x(x_m))


def _series(lam: np.ndarray) -> np.ndarray:
    """a_n(lambda) = sum_k lambda^(4k) / (4k + n)!, n = 0..3, shape lam.shape + (4,) (Horner in lambda^4)."""
    t = np.asarray(lam, float)[..., None] ** 4
    result = np.zeros(t.shape[:-1] + (4,))
    for coefficients in _SERIES_COEFFICIENTS[::-1]:
        result = result * t + coefficients
    return result


def _transfer(lam: np.ndarray) -> np.ndarray:
    """P(lambda), shape lam.shape + (4, 4): z(l) = P z(0) for z = (w, l w', l^2 w'', l^3 w''')."""
    a = _series(lam)
    t = np.asarray(lam, float)[..., None] ** 4
    extended = np.concatenate([t * a[..., 1:], a], axis=-1)  # index d + 3 holds the entry for j - i = d
    i, j = np.indices((4, 4))
    return extended[..., j - i + 3]


def _split(lam: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Blocks of P: (w, l w')(l) = A u(0) + B q(0), (l^2 w'', l^3 w''')(l) = C u(0) + D q(0)."""
    p = _transfer(lam)
    return p[..., :2, :2], p[..., :2, 2:], p[..., 2:, :2], p[..., 2:, 2:]


def _element_stiffness(lengths_m: np.ndarray, ei_n_m2: np.ndarray, beta_per_m: np.ndarray) -> np.ndarray:
    """Exact dynamic stiffness of uniform elements, shape (n, 4, 4), DOFs (w(0), w'(0), w(l), w'(l)).

    With q(0) = B^-1 (u(l) - A u(0)) and q(l) = C u(0) + D q(0), the scaled end forces are
    (z3, -z2)(0) = J q(0) and (-z3, z2)(l) = -J q(l), J = [[0, 1], [-1, 0]]; the physical matrix is
    EI / l^3 * S Kbar S with S = diag(1, l, 1, l)."""
    a, b, c, d = _split(beta_per_m * lengths_m)
    b_inv = np.linalg.inv(b)
    rotate = np.array([[0.0, 1.0], [-1.0, 0.0]])
    q0 = np.concatenate([-b_inv @ a, b_inv], axis=-1)
    ql = np.concatenate([c, np.zeros_like(c)], axis=-1) + d @ q0
    scaled = np.concatenate([rotate @ q0, -rotate @ ql], axis=-2)
    s = np.stack([np.ones_like(lengths_m), lengths_m, np.ones_like(lengths_m), lengths_m], axis=-1)
    return (ei_n_m2 / lengths_m**3)[:, None, None] * s[:, :, None] * scaled * s[:, None, :]


@dataclass(frozen=True)
class _Mesh:
    """Nodes and uniform elements at one omega; DOFs (w, w') per node, w fixed at the supports."""

    node_x_m: np.ndarray
    lengths_m: np.ndarray
    ei_n_m2: np.ndarray
    mass_per_length_kg_m: float
    omega_rad_s: float
    free_dofs: np.ndarray

    def betas_per_m(self, ei_n_m2: np.ndarray) -> np.ndarray:
        """beta = (m omega^2 / EI)^(1/4)."""
        return (self.mass_per_length_kg_m * self.omega_rad_s**2 / ei_n_m2) ** 0.25

    def stiffness(self) -> np.ndarray:
        """The assembled dynamic stiffness K(omega), all DOFs."""
        elements = _element_stiffness(self.lengths_m, self.ei_n_m2, self.betas_per_m(self.ei_n_m2))
        dofs = 2 * np.arange(self.lengths_m.size)[:, None] + np.arange(4)
        total = np.zeros((2 * self.node_x_m.size,) * 2)
        np.add.at(total, (dofs[:, :, None], dofs[:, None, :]), elements)
        return total

    def scaled_free_stiffness(self) -> tuple[np.ndarray, np.ndarray]:
        """(S K_free S, s) with S = diag(s), s = 1/sqrt|diag K_free|: a congruence, so the inertia is K's."""
        free = self.stiffness()[np.ix_(self.free_dofs, self.free_dofs)]
        diagonal = np.abs(np.diag(free))
        scale = 1.0 / np.sqrt(np.where(diagonal > 0.0, diagonal, 1.0))
        return scale[:, None] * free * scale[None, :], scale

    def negative_eigenvalues(self) -> int:
        """s{K(omega)}: the Wittrick–Williams sign count, from the eigenvalues of the banded matrix (DOFs in node
        order: half-bandwidth 3)."""
        stiffness, _ = self.scaled_free_stiffness()
        bands = np.zeros((4, stiffness.shape[0]))
        for offset in range(4):
            bands[offset, : stiffness.shape[0] - offset] = np.diagonal(stiffness, -offset)
        return int(np.count_nonzero(scipy.linalg.eigvals_banded(bands, lower=True) < 0.0))

    def nearest_node(self, x_m: np.ndarray) -> np.ndarray:
        """Index of the node nearest to each x."""
        return np.abs(self.node_x_m[None, :] - x_m[:, None]).argmin(axis=1)

    def deflection(self, dofs: np.ndarray, x_m: np.ndarray) -> np.ndarray:
        """w(x) from nodal (w, w'): per element z(0) = (u(0), B^-1 (u(l) - A u(0))), then
        w(xi) = sum_j a_j(beta xi) (xi / l)^j z_j(0)."""
        element = np.clip(np.searchsorted(self.node_x_m, x_m, side="right") - 1, 0, self.lengths_m.size - 1)
        length = self.lengths_m[element]
        beta = self.betas_per_m(self.ei_n_m2[element])
        nodal = dofs.reshape(-1, 2)
        u0 = nodal[element] * np.stack([np.ones_like(length), length], axis=-1)
        ul = nodal[element + 1] * np.stack([np.ones_like(length), length], axis=-1)
        a, b, _, _ = _split(beta * length)
        q0 = np.linalg.solve(b, (ul - (a @ u0[..., None])[..., 0])[..., None])[..., 0]
        z0 = np.concatenate([u0, q0], axis=-1)
        xi = x_m - self.node_x_m[element]
        powers = (xi / length)[:, None] ** np.arange(4)
        return np.sum(_series(beta * xi) * powers * z0, axis=-1)


@dataclass(frozen=True)
class _Beam:
    """The beam as uniform pieces between breakpoints (supports, EI changes, extra nodes)."""

    breakpoints_m: np.ndarray
    piece_ei_n_m2: np.ndarray
    supported: np.ndarray
    mass_per_length_kg_m: float

    @classmethod
    def build(cls, span_lengths_m, ei_segments, mass_per_length_kg_m, extra_nodes_m=()) -> _Beam:
        spans = np.asarray(span_lengths_m, float)
        if spans.ndim != 1 or spans.size == 0 or not np.all(np.isfinite(spans) & (spans > 0.0)):
            raise ValueError("span_lengths_m must be one or more positive lengths")
        if not (math.isfinite(mass_per_length_kg_m) and mass_per_length_kg_m > 0.0):
            raise ValueError("mass_per_length_kg_m must be positive")
        supports = np.concatenate([[0.0], np.cumsum(spans)])
        length = supports[-1]
        segments = sorted((float(a), float(b), float(ei)) for a, b, ei in ei_segments)
        tolerance = _MERGE_RTOL * length
        ends = [0.0] + [b for _, b, _ in segments]
        if (not segments or any(abs(a - previous) > tolerance for (a, _, _), previous in zip(segments, ends))
                or abs(ends[-1] - length) > tolerance
                or any(not (b > a and math.isfinite(ei) and ei > 0.0) for a, b, ei in segments)):
            raise ValueError("ei_segments must be (x_start_m, x_end_m, EI > 0) pieces covering [0, L] "
                             "without gap or overlap")
        candidates = sorted([(x, True) for x in supports] + [(b, False) for _, b, _ in segments[:-1]]
                            + [(float(x), False) for x in extra_nodes_m if 0.0 < x < length])
        points, supported = [], []
        for x, is_support in candidates:
            if points and x - points[-1] <= tolerance:
                supported[-1] = supported[-1] or is_support
                if is_support:
                    points[-1] = x
            else:
                points.append(x)
                supported.append(is_support)
        points = np.array(points)
        starts = np.array([a for a, _, _ in segments])
        middles = 0.5 * (points[:-1] + points[1:])
        piece_ei = np.array([ei for _, _, ei in segments])[np.searchsorted(starts, middles, side="right") - 1]
        return cls(points, piece_ei, np.array(supported), float(mass_per_length_kg_m))

    def mesh(self, omega_rad_s: float) -> _Mesh:
        """Every piece cut into equal sub-elements of beta l <= MAX_ELEMENT_LAMBDA at this omega."""
        lengths = np.diff(self.breakpoints_m)
        betas = (self.mass_per_length_kg_m * omega_rad_s**2 / self.piece_ei_n_m2) ** 0.25
        cuts = np.maximum(1, np.ceil(betas * lengths / MAX_ELEMENT_LAMBDA)).astype(int)
        node_x = [self.breakpoints_m[:1]]
        supported = [self.supported[:1]]
        for start, end, n, end_supported in zip(self.breakpoints_m[:-1], self.breakpoints_m[1:], cuts,
                                                self.supported[1:]):
            node_x.append(np.linspace(start, end, n + 1)[1:])
            supported.append(np.r_[np.zeros(n - 1, bool), end_supported])
        node_x, supported = np.concatenate(node_x), np.concatenate(supported)
        free = np.ones(2 * node_x.size, bool)
        free[0::2] = ~supported
        return _Mesh(node_x, np.diff(node_x), np.repeat(self.piece_ei_n_m2, cuts), self.mass_per_length_kg_m,
                     float(omega_rad_s), np.flatnonzero(free))

    def count_below(self, omega_rad_s: float) -> int:
        """J(omega): natural frequencies below omega (Wittrick–Williams, J_0 = 0)."""
        return self.mesh(omega_rad_s).negative_eigenvalues()

    def circular_frequencies(self, count: int) -> np.ndarray:
        """The first ``count`` omega (rad/s) by bisection on J, every evaluation kept to bracket later roots."""
        if count < 1:
            raise ValueError("count must be at least 1")
        length = self.breakpoints_m[-1]
        # Lower bound of the fundamental: one simply supported span of length L with the smallest EI.
        omega = (math.pi / length) ** 2 * math.sqrt(self.piece_ei_n_m2.min() / self.mass_per_length_kg_m)
        known = {0.0: 0}
        while (j := self.count_below(omega)) < count:
            known[omega] = j
            omega *= 2.0
        known[omega] = j
        roots = np.empty(count)
        for k in range(1, count + 1):
            lo = max(w for w, j in known.items() if j < k)
            hi = min(w for w, j in known.items() if j >= k)
            while hi - lo > _FREQUENCY_RTOL * hi:
                middle = 0.5 * (lo + hi)
                if middle in (lo, hi):
                    break
                known[middle] = self.count_below(middle)
                lo, hi = (middle, hi) if known[middle] < k else (lo, middle)
            roots[k - 1] = 0.5 * (lo + hi)
        return roots

    def checked_x(self, x_m) -> np.ndarray:
        """x as a 1-D array, within [0, L] up to the breakpoint tolerance (then clipped to it)."""
        x = np.atleast_1d(np.asarray(x_m, float))
        length = self.breakpoints_m[-1]
        if not np.all(np.abs(x - 0.5 * length) <= 0.5 * length + _MERGE_RTOL * length):
            raise ValueError(f"x must lie in [0, {length:g}] m")
        return np.clip(x, 0.0, length)
