"""Independent finite-element reference for the deck: a thin (Kirchhoff) plate in scikit-fem.

Used only by tests and studies, as a check of the Rayleigh–Ritz model of ``bridge_sim`` (it shares no code
with it). The deck of Marchesiello et al. (1999, §2.2): an isotropic Kirchhoff plate of length
L = sum(spans) along x and width b along y, simply supported (w = 0) along the whole lines x = 0, x = L and
every interior support line x = x_j, free along y = 0 and y = b (or, as an option for checks, simply
supported there too). Flexural rigidity D(x, y) = D0 * product of the ``stiffness_factor`` of the rectangles
that contain (x, y); the mass per area is uniform.

Method
------
Element: the Argyris triangle (``skfem.ElementTriArgyris``; quintic, C1-conforming, 21 DOFs: w, its gradient
and Hessian at the vertices and the normal slope at mid-edges). Being conforming, its frequencies converge
from above, fast (O(h^8) for smooth modes), and a point load is fine (w is H2). The weak form is
the plate energy of eq 10, a(w, v) = ∫ D [(1 - ν) w,ij v,ij + ν Δw Δv] dA, and m(w, v) = ∫ m̄ w v dA.
The Morley triangle (non-conforming, quadratic, O(h^2)) is available as ``element="morley"`` for comparison.

Supports: w = 0 along a line x = c is imposed exactly by fixing, at every mesh node on the line, w, w_y and
w_yy (the quintic trace along an edge of the line is fixed by those six values); on y = c lines (all-edges
simply supported option) w, w_x and w_xx. The moments vanish naturally (simple support), the free edges
carry only natural conditions.

Mesh: a structured mesh of right triangles (``MeshTri.init_tensor``) whose grid lines include every support
line and every rectangle edge (clipped to the deck), so no element straddles a change of D; D is evaluated
per element at its centroid. ``elements_x`` / ``elements_y`` are the target numbers of grid intervals along
x / y, spread over the intervals between breakpoints in proportion to their length (at least one each);
within an interval the lines are clustered towards its ends (``grading="cosine"``, the default) or uniform
(``"uniform"``). The cosine grading pays off on the multi-span deck, whose modes are singular where an
interior support line meets a free edge (uniform meshes converge there only as ~h^1.8); on a smooth problem
(a single SS-F-SS-F or SSSS plate) uniform meshes are somewhat better.

Accuracy (paper deck, three 26.4 m spans, b = 10.7 m; default cosine grading; relative errors of the first
five frequencies against 192x32, which agrees with 96x16 to 5e-7 on the first eight): 8e-5 at 24x4 (0.2 s),
4e-6 at 48x8 (0.5 s), 2e-7 at 96x16 (3.7 s); uniform grids 5e-4, 1.3e-4, 3e-5. The three Levy-type modes
(1, 4, 6) are within 2e-7 of the exact Levy values already at 24x4. Converged: 4.74901, 6.13698, 9.03892,
16.63159, 17.50403, 19.21132, 19.46233, 21.98365 Hz, 0.11-0.57 % below the paper's Table 1 Ritz values at
17x9 (upper bounds). A square SS-F-SS-F plate at 8x8 (uniform) matches Levy to 1e-6; the central point-load
deflection of an SSSS square plate is within 8e-4 (8x8, uniform) / 5e-4 (16x16, cosine) of Navier's series
(the error at a load point is O(h^2)), ~1e-6 away from the load.

Sign convention: as the project's, z and deflections are positive upward; a load given as ``force_n`` > 0
acts downward, so it produces a negative deflection.

Eigenproblem: condensed K, M (sparse) solved by ``scipy.sparse.linalg.eigsh`` in shift-invert mode about 0
(K is positive definite once the support lines are imposed). Mode shapes are mass-normalised
(∫ m̄ Φ_k Φ_l dA = δ_kl, units kg^-1/2), signed so that their largest |w| nodal value is positive.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse.linalg
from skfem import (
    Basis,
    BilinearForm,
    ElementTriArgyris,
    ElementTriMorley,
    ElementTriP0,
    MeshTri,
    asm,
)
from skfem.element.discrete_field import DiscreteField
from skfem.helpers import dd

__all__ = [
    "PlateModes",
    "Rectangle",
    "ReferencePlate",
    "plate_frequencies_hz",
    "plate_modes",
    "plate_static_deflection",
]

class _LocalPowerBasis:
    """scikit-fem's global elements (``ElementGlobal``) build each element's basis from monomials in the
    global coordinates and invert the 21x21 (Argyris) Vandermonde matrix per element. Far from the origin
    compared with the element size this is ill-conditioned: on the 79.2 m deck the worst V V^-1 - I is 2e-7
    at 24x4, 5e-6 at 48x8 and 2e-4 at 96x16 (conformity lost at that level). This mixin uses monomials in
    the element's own coordinates (xi, eta) = ((x - x_c) / extent_x, (y - y_c) / extent_y) instead (the same
    polynomial space, so the same element; x_c the centroid, extents of the element's bounding box);
    derivatives carry the 1 / extent factors. V V^-1 - I is then below 1e-11 (96x16, cosine grading).
    The code follows ``ElementGlobal.gbasis`` / ``_eval_dofs`` of scikit-fem 12.0.2."""

    def _frame(self, mesh):
        if getattr(self, "_centre", None) is None:
            vertices = mesh.p[:, mesh.t]  # (2, 3, elements)
            self._centre = vertices.mean(axis=1)
            self._scale = vertices.max(axis=1) - vertices.min(axis=1)  # (2, elements)
        return self._centre, self._scale

    def gbasis(self, mapping, X, i, tind=None):
        if tind is None:
            tind = np.arange(mapping.mesh.t.shape[1])
        if self.V is None:
            self._pbasis_init(self.maxdeg, self.dim, self.derivatives, self.tensorial_basis)
            self.V = np.linalg.inv(self._eval_dofs(mapping.mesh))
        monomials = self._monomials(mapping, X, tind)
        coefficients = self.V[tind][:, :, i]  # (elements, monomials)
        shape = monomials[()].shape[1:]
        U = [np.zeros((self.dim,) * k + shape) for k in range(self.derivatives + 1)]
        for k in range(self.derivatives + 1):
            for diff in itertools.product(*((list(range(self.dim)),) * k)):
                U[k][diff] = np.einsum("en,ne...->e...", coefficients, monomials[tuple(sorted(diff))])
        hod = {f"grad{k + 3}": U[k + 3] for k in range(self.derivatives - 2)}
        return (DiscreteField(value=U[0], grad=U[1], hess=U[2], **hod),)

    def _monomials(self, mapping, X, tind):
        """x-derivatives of every monomial at the points, {sorted diff: (monomials, elements, ...)}; cached
        for the last (X, tind), as a basis asks for its functions one at a time at the same points."""
        cached = getattr(self, "_monomial_cache", None)
        if cached is not None and cached[0] is X and np.array_equal(cached[1], tind):
            return cached[2]
        centre, scale = self._frame(mapping.mesh)
        x = mapping.F(X, tind=tind)
        h = scale[:, tind].reshape((2, -1) + (1,) * (x.ndim - 2))
        xi = (x - centre[:, tind].reshape((2, -1) + (1,) * (x.ndim - 2))) / h
        values = {}
        for k in range(self.derivatives + 1):
            for diff in itertools.product(*((list(range(self.dim)),) * k)):
                key = tuple(sorted(diff))
                if key not in values:
                    factor = np.prod([h[d] for d in key], axis=0) if key else 1.0
                    values[key] = np.array([np.broadcast_to(f(*xi), xi[0].shape) for f in self._pbasis[key]]) / factor
        self._monomial_cache = (X, np.array(tind, copy=True), values)
        return values

    def _eval_dofs(self, mesh, tind=None):
        from skfem.assembly import FacetBasis

        if tind is None:
            tind = np.arange(mesh.t.shape[1])
        centre, scale = self._frame(mesh)
        centre, scale = centre[:, tind], scale[:, tind]
        N = len(self._pbasis[()])
        V = np.zeros((len(tind), N, N))
        nv = mesh.t.shape[0]
        w = {"v": np.array([mesh.p[:, mesh.t[itr, tind]] for itr in range(nv)])}
        w["e"] = np.array([0.5 * (w["v"][itr] + w["v"][(itr + 1) % nv]) for itr in range(nv)])
        w["n"] = np.array([w["v"][itr] - w["v"][(itr + 1) % nv] for itr in range(nv)])
        w["n"][2] = -w["n"][2]  # direction swapped due to mesh numbering
        for itr in range(3):
            w["n"][itr] = np.array([w["n"][itr, 1, :], -w["n"][itr, 0, :]])
            w["n"][itr] /= np.linalg.norm(w["n"][itr], axis=0)
        fb = FacetBasis(mesh, mesh.elem(), intorder=0)
        ix = np.isin(mesh.t2f, mesh.boundary_facets())
        sortix = np.argsort(mesh.t2f[ix])
        norms1 = np.vstack((w["n"][:, 0, :][ix][sortix], w["n"][:, 1, :][ix][sortix]))
        signs = np.diag(norms1.T @ fb.normals[:, :, 0])
        signs1 = signs.copy()
        signs1[sortix] = signs
        w["n"][:, 0, :][ix] *= signs1
        w["n"][:, 1, :][ix] *= signs1
        # vertex and mid-edge points in local coordinates (the normals stay global unit vectors)
        w["v"] = (w["v"] - centre[None]) / scale[None]
        w["e"] = (w["e"] - centre[None]) / scale[None]

        def in_x(f, diff):
            factor = np.prod([scale[d] for d in diff], axis=0) if diff else 1.0
            return lambda *xi: f(*xi) / factor

        for itr in range(N):
            F = {k: in_x(self._pbasis[k][itr], k) for k in self._pbasis}
            for jtr in range(N):
                V[:, jtr, itr] = self.gdof(F, w, jtr)
        return V


class _Argyris(_LocalPowerBasis, ElementTriArgyris):
    """The Argyris triangle, basis built in element coordinates."""


class _Morley(_LocalPowerBasis, ElementTriMorley):
    """The Morley triangle, basis built in element coordinates."""


_ELEMENTS = {"argyris": _Argyris, "morley": _Morley}


@dataclass(frozen=True)
class Rectangle:
    """A region of the deck whose flexural rigidity is multiplied by ``stiffness_factor``."""

    x_m: tuple[float, float]
    y_m: tuple[float, float]
    stiffness_factor: float


def _as_rectangle(region: Any) -> Rectangle:
    """A rectangle from a :class:`Rectangle`, an object with ``x_m``, ``y_m``, ``stiffness_factor``
    attributes (e.g. the scenario's damage region), a mapping with those keys, or a tuple (x_m, y_m, factor)."""
    if isinstance(region, Rectangle):
        return region
    if isinstance(region, dict):
        x_m, y_m, factor = region["x_m"], region["y_m"], region["stiffness_factor"]
    elif hasattr(region, "stiffness_factor"):
        x_m, y_m, factor = region.x_m, region.y_m, region.stiffness_factor
    else:
        x_m, y_m, factor = region
    x1, x2 = (float(v) for v in x_m)
    y1, y2 = (float(v) for v in y_m)
    if not (x1 < x2 and y1 < y2):
        raise ValueError(f"region needs x1 < x2 and y1 < y2, got x_m={x_m}, y_m={y_m}")
    if not float(factor) > 0.0:
        raise ValueError(f"stiffness_factor must be positive, got {factor}")
    return Rectangle((x1, x2), (y1, y2), float(factor))


def _grid(breakpoints: Iterable[float], low: float, high: float, target: int, grading: str) -> np.ndarray:
    """Grid coordinates on [low, high] containing every breakpoint inside it, about ``target`` intervals,
    spread over the intervals between breakpoints in proportion to their length (at least one each); within
    an interval uniform (``grading="uniform"``) or clustered towards its ends as 0.5 (1 - cos(pi t))
    (``"cosine"``)."""
    if grading not in ("uniform", "cosine"):
        raise ValueError(f"grading must be 'uniform' or 'cosine', got {grading!r}")
    if target < 1:
        raise ValueError(f"the number of elements must be at least 1, got {target}")
    length = high - low
    tol = 1e-9 * length
    points = sorted({low, high, *(float(p) for p in breakpoints if low + tol < p < high - tol)})
    merged = [points[0]]
    for p in points[1:]:
        if p - merged[-1] > tol:
            merged.append(p)
    merged[-1] = high
    coords = [np.array([merged[0]])]
    for a, b in itertools.pairwise(merged):
        n = max(1, round(target * (b - a) / length))
        t = np.linspace(0.0, 1.0, n + 1)[1:]
        if grading == "cosine":
            t = 0.5 * (1.0 - np.cos(np.pi * t))
        coords.append(a + (b - a) * t)
    grid = np.concatenate(coords)
    grid[-1] = high
    return grid


@dataclass
class PlateModes:
    """Natural frequencies and mass-normalised mode shapes of a :class:`ReferencePlate`.

    ``vectors`` holds the full DOF vectors (one column per mode); ``at(points)`` evaluates w of every mode at
    points given as an (n, 2) array of (x, y), returning (n, count); ``values`` is ``at(points)`` for the
    points passed to :func:`plate_modes` (None otherwise)."""

    frequencies_hz: np.ndarray
    vectors: np.ndarray
    plate: ReferencePlate
    values: np.ndarray | None = None

    def at(self, points: Any) -> np.ndarray:
        return self.plate.probe(points) @ self.vectors

    def __call__(self, x: Any, y: Any) -> np.ndarray:
        """Mode values at (x, y) (scalars or equal-length arrays): shape (n, count)."""
        xs, ys = np.broadcast_arrays(np.atleast_1d(np.asarray(x, float)), np.atleast_1d(np.asarray(y, float)))
        return self.at(np.column_stack([xs.ravel(), ys.ravel()]))


class ReferencePlate:
    """The assembled plate: stiffness K and mass M with the support lines imposed.

    Parameters are in SI units; ``regions`` is a sequence of rectangles (see :func:`_as_rectangle`);
    ``simply_supported_y_edges=True`` also supports the edges y = 0 and y = b (an all-round simply supported
    plate, for the Navier check)."""

    def __init__(
        self,
        span_lengths_m: Sequence[float],
        width_m: float,
        thickness_m: float,
        youngs_modulus_pa: float,
        poisson_ratio: float,
        mass_per_area_kg_m2: float,
        regions: Sequence[Any] = (),
        elements_x: int = 48,
        elements_y: int = 8,
        *,
        element: str = "argyris",
        simply_supported_y_edges: bool = False,
        grading: str = "cosine",
    ) -> None:
        spans = [float(s) for s in span_lengths_m]
        if not spans or min(spans) <= 0.0:
            raise ValueError("span_lengths_m must be positive")
        if element not in _ELEMENTS:
            raise ValueError(f"element must be one of {sorted(_ELEMENTS)}, got {element!r}")
        self.supports_x = np.concatenate([[0.0], np.cumsum(spans)])
        self.length_m = float(self.supports_x[-1])
        self.width_m = float(width_m)
        self.poisson_ratio = float(poisson_ratio)
        self.mass_per_area = float(mass_per_area_kg_m2)
        self.d0 = youngs_modulus_pa * thickness_m**3 / (12.0 * (1.0 - poisson_ratio**2))
        self.regions = [_as_rectangle(r) for r in regions]
        self.element = element
        self.simply_supported_y_edges = simply_supported_y_edges

        x_breaks = list(self.supports_x) + [v for r in self.regions for v in r.x_m]
        y_breaks = [v for r in self.regions for v in r.y_m]
        self.grading = grading
        self.grid_x = _grid(x_breaks, 0.0, self.length_m, elements_x, grading)
        self.grid_y = _grid(y_breaks, 0.0, self.width_m, elements_y, grading)
        self.mesh = MeshTri.init_tensor(self.grid_x, self.grid_y)
        self.basis = Basis(self.mesh, _ELEMENTS[element]())

        # flexural rigidity per element, at its centroid
        centroid = self.mesh.p[:, self.mesh.t].mean(axis=1)
        rigidity = np.full(self.mesh.t.shape[1], self.d0)
        for r in self.regions:
            inside = ((centroid[0] > r.x_m[0]) & (centroid[0] < r.x_m[1])
                      & (centroid[1] > r.y_m[0]) & (centroid[1] < r.y_m[1]))
            rigidity[inside] *= r.stiffness_factor
        self.rigidity = rigidity
        d_field = self.basis.with_element(ElementTriP0()).interpolate(rigidity)
        nu = self.poisson_ratio

        @BilinearForm
        def bending(u, v, w):
            # D [(1 - nu) w,ij v,ij + nu (w,xx + w,yy)(v,xx + v,yy)]: eq 10's energy density
            a, b = dd(u), dd(v)
            return w["D"] * ((1.0 - nu) * (a[0, 0] * b[0, 0] + a[0, 1] * b[0, 1] + a[1, 0] * b[1, 0]
                                           + a[1, 1] * b[1, 1])
                             + nu * (a[0, 0] + a[1, 1]) * (b[0, 0] + b[1, 1]))

        @BilinearForm
        def mass(u, v, w):
            return u * v

        self.K = asm(bending, self.basis, D=d_field).tocsr()
        self.M = (self.mass_per_area * asm(mass, self.basis)).tocsr()
        self.basis.elem._monomial_cache = None  # the quadrature points' monomials are no longer needed
        self.fixed = self._fixed_dofs()
        self.free = np.setdiff1d(np.arange(self.basis.N), self.fixed)
        self._probe_cache: dict[bytes, Any] = {}

    def _fixed_dofs(self) -> np.ndarray:
        p = self.mesh.p
        names = self.basis.elem.dofnames
        tol_x = 1e-9 * self.length_m
        tol_y = 1e-9 * self.width_m
        on_x_line = np.any(np.abs(p[0][:, None] - self.supports_x[None, :]) < tol_x, axis=1)
        if self.element == "argyris":
            along_y, along_x = ("u", "u_y", "u_yy"), ("u", "u_x", "u_xx")
        else:  # Morley: vertex values only (the slope DOFs are normal derivatives at mid-edges)
            along_y, along_x = ("u",), ("u",)
        fixed = [self.basis.nodal_dofs[names.index(n), on_x_line] for n in along_y]
        if self.simply_supported_y_edges:
            on_y_edge = (np.abs(p[1]) < tol_y) | (np.abs(p[1] - self.width_m) < tol_y)
            fixed += [self.basis.nodal_dofs[names.index(n), on_y_edge] for n in along_x]
        return np.unique(np.concatenate(fixed))

    # -- evaluation -------------------------------------------------------------------------------------
    def probe(self, points: Any) -> Any:
        """Sparse (n, N) matrix giving w at the points ((n, 2) array of (x, y)) from a full DOF vector.
        Points on the deck's boundary are nudged inside by 1e-9 of the size (w is continuous)."""
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        if pts.shape[1] != 2:
            raise ValueError("points must be an (n, 2) array of (x, y)")
        key = pts.tobytes()
        if key not in self._probe_cache:
            eps_x, eps_y = 1e-9 * self.length_m, 1e-9 * self.width_m
            if np.any((pts[:, 0] < -eps_x) | (pts[:, 0] > self.length_m + eps_x)
                      | (pts[:, 1] < -eps_y) | (pts[:, 1] > self.width_m + eps_y)):
                raise ValueError("points must lie on the deck")
            inside = np.column_stack([np.clip(pts[:, 0], eps_x, self.length_m - eps_x),
                                      np.clip(pts[:, 1], eps_y, self.width_m - eps_y)])
            self._probe_cache[key] = self.basis.probes(inside.T).tocsr()
        return self._probe_cache[key]

    # -- analyses ---------------------------------------------------------------------------------------
    def modes(self, count: int) -> PlateModes:
        """The first ``count`` modes (shift-invert Lanczos about 0)."""
        n_free = self.free.size
        if not 1 <= count < n_free - 1:
            raise ValueError(f"count must be in [1, {n_free - 2}] for this mesh, got {count}")
        free = self.free
        K = self.K[free][:, free].tocsc()
        M = self.M[free][:, free].tocsc()
        eigenvalues, vectors = scipy.sparse.linalg.eigsh(K, k=count, M=M, sigma=0.0, which="LM")
        order = np.argsort(eigenvalues)
        eigenvalues, vectors = eigenvalues[order], vectors[:, order]
        full = np.zeros((self.basis.N, count))
        full[self.free] = vectors
        # sign: largest |w| nodal value positive
        w_dofs = self.basis.nodal_dofs[0]
        peak = full[w_dofs][np.argmax(np.abs(full[w_dofs]), axis=0), np.arange(count)]
        full *= np.where(peak < 0.0, -1.0, 1.0)
        frequencies = np.sqrt(np.maximum(eigenvalues, 0.0)) / (2.0 * np.pi)
        return PlateModes(frequencies_hz=frequencies, vectors=full, plate=self)

    def static_solution(self, loads: Sequence[Sequence[float]]) -> np.ndarray:
        """Full DOF vector of the static deflection under point loads (x, y, force_n downward)."""
        loads = np.atleast_2d(np.asarray(loads, dtype=float))
        if loads.shape[1] != 3:
            raise ValueError("loads must be rows (x_m, y_m, force_n)")
        f = -np.asarray(self.probe(loads[:, :2]).T @ loads[:, 2]).ravel()  # downward force: -z
        u = np.zeros(self.basis.N)
        free = self.free
        u[free] = scipy.sparse.linalg.spsolve(self.K[free][:, free].tocsc(), f[free])
        return u

    def static_deflection(self, loads: Sequence[Sequence[float]], points: Any) -> np.ndarray:
        """Deflection w (m, positive upward) at the points under the point loads."""
        return self.probe(points) @ self.static_solution(loads)


def _plate(span_lengths_m, width_m, thickness_m, youngs_modulus_pa, poisson_ratio, mass_per_area_kg_m2,
           regions, elements_x, elements_y, **options) -> ReferencePlate:
    return ReferencePlate(span_lengths_m, width_m, thickness_m, youngs_modulus_pa, poisson_ratio,
                          mass_per_area_kg_m2, regions or (), elements_x, elements_y, **options)


def plate_frequencies_hz(
    span_lengths_m: Sequence[float],
    width_m: float,
    thickness_m: float,
    youngs_modulus_pa: float,
    poisson_ratio: float,
    mass_per_area_kg_m2: float,
    regions: Sequence[Any] = (),
    count: int = 8,
    elements_x: int = 48,
    elements_y: int = 8,
    **options: Any,
) -> np.ndarray:
    """The first ``count`` natural frequencies (Hz), ascending. ``options``: ``element`` ("argyris" or
    "morley"), ``simply_supported_y_edges`` (bool), ``grading`` ("cosine" or "uniform")."""
    plate = _plate(span_lengths_m, width_m, thickness_m, youngs_modulus_pa, poisson_ratio, mass_per_area_kg_m2,
                   regions, elements_x, elements_y, **options)
    return plate.modes(count).frequencies_hz


def plate_modes(
    span_lengths_m: Sequence[float],
    width_m: float,
    thickness_m: float,
    youngs_modulus_pa: float,
    poisson_ratio: float,
    mass_per_area_kg_m2: float,
    regions: Sequence[Any] = (),
    count: int = 8,
    elements_x: int = 48,
    elements_y: int = 8,
    points: Any = None,
    **options: Any,
) -> PlateModes:
    """Frequencies and mass-normalised mode shapes; with ``points`` ((n, 2) of (x, y)), ``values`` holds the
    shapes there, (n, count). The result is callable: ``modes(x, y)`` evaluates every shape."""
    plate = _plate(span_lengths_m, width_m, thickness_m, youngs_modulus_pa, poisson_ratio, mass_per_area_kg_m2,
                   regions, elements_x, elements_y, **options)
    result = plate.modes(count)
    if points is not None:
        result.values = result.at(points)
    return result


def plate_static_deflection(
    span_lengths_m: Sequence[float],
    width_m: float,
    thickness_m: float,
    youngs_modulus_pa: float,
    poisson_ratio: float,
    mass_per_area_kg_m2: float,
    regions: Sequence[Any] = (),
    loads: Sequence[Sequence[float]] = (),
    points: Any = None,
    elements_x: int = 48,
    elements_y: int = 8,
    **options: Any,
) -> np.ndarray:
    """Static deflection (m, positive upward) at ``points`` ((n, 2) of (x, y); default: the load points) under
    point loads given as rows (x_m, y_m, force_n), force_n > 0 downward. ``mass_per_area_kg_m2`` is unused
    (kept for a uniform signature)."""
    plate = _plate(span_lengths_m, width_m, thickness_m, youngs_modulus_pa, poisson_ratio, mass_per_area_kg_m2,
                   regions, elements_x, elements_y, **options)
    loads_array = np.atleast_2d(np.asarray(loads, dtype=float))
    if points is None:
        points = loads_array[:, :2]
    return plate.static_deflection(loads_array, points)


