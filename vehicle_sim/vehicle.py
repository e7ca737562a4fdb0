"""A general linear vehicle on tyres (§2.3): M q'' + C q' + K q = sum of tyre forces.

Any vehicle of this form can cross the bridge ("in principle, allows the introduction of any model of
vehicle", §4): the DOFs q (from static equilibrium), the mass, damping and stiffness of the suspension, and the
tyres. Each tyre l has a position relative to the vehicle reference (x ahead, y to the left), a spring k_l and
a dashpot c_l, and a coupling row g_l so that the tyre's axle point moves as g_l . q. The contact point
moves as u_l = w(x_l, t) + r_l(t) (eq 15), and the tyre pushes the road down with

    N_l = N_static,l + k_l (u_l - g_l . q) + c_l (u'_l - g_l . q'),

so the load on the bridge, positive upwards as in eq 8, is P_l = -N_l. With the state x = [q, q'] and the
input w = [u, u'] this gives the 2n first-order state equations x' = A x + B w (14 for the 7-DOF vehicle).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vbi_common.constants import GRAVITY_M_S2


@dataclass(frozen=True)
class Tyre:
    """One contact point: position relative to the vehicle reference, spring, dashpot and DOF coupling."""

    name: str
    x_offset_m: float
    y_offset_m: float
    stiffness_n_m: float
    damping_n_s_m: float
    coupling: np.ndarray


@dataclass(frozen=True)
class VehicleMode:
    """A complex mode of the vehicle on a rigid road: |lambda| / 2 pi and -Re(lambda) / |lambda|."""

    name: str
    frequency_hz: float
    damping_ratio: float


@dataclass(frozen=True)
class LinearVehicle:
    """Mass, damping and stiffness of the suspended system, its tyres and static tyre loads.

    ``stiffness_matrix`` and ``damping_matrix`` hold the suspension only; the tyres are added by
    :meth:`total_stiffness` and :meth:`total_damping`. ``dof_modes`` names the mode each DOF dominates.
    ``static_tyre_loads_n`` are the downward static forces N_static,l (they sum to the weight).
    """

    name: str
    dof_names: tuple[str, ...]
    dof_modes: tuple[str, ...]
    mass_matrix: np.ndarray
    damping_matrix: np.ndarray
    stiffness_matrix: np.ndarray
    tyres: tuple[Tyre, ...]
    static_tyre_loads_n: np.ndarray

    @property
    def dof_count(self) -> int:
        return len(self.dof_names)

    @property
    def state_size(self) -> int:
        return 2 * self.dof_count

    @property
    def tyre_count(self) -> int:
        return len(self.tyres)

    @property
    def tyre_x_offsets_m(self) -> np.ndarray:
        return np.array([tyre.x_offset_m for tyre in self.tyres])

    @property
    def tyre_y_offsets_m(self) -> np.ndarray:
        return np.array([tyre.y_offset_m for tyre in self.tyres])

    @property
    def track_width_m(self) -> float:
        """Lateral distance between the outermost tyres (0 for a single track)."""
        offsets = self.tyre_y_offsets_m
        return float(offsets.max() - offsets.min()) if offsets.size else 0.0

    @property
    def total_weight_n(self) -> float:
        return float(self.static_tyre_loads_n.sum())

    @property
    def coupling_matrix(self) -> np.ndarray:
        """G: row l maps the DOFs to the axle-point displacement above tyre l."""
        return np.array([tyre.coupling for tyre in self.tyres]).reshape(self.tyre_count, self.dof_count)

    @property
    def tyre_stiffness_n_m(self) -> np.ndarray:
        return np.array([tyre.stiffness_n_m for tyre in self.tyres])

    @property
    def tyre_damping_n_s_m(self) -> np.ndarray:
        return np.array([tyre.damping_n_s_m for tyre in self.tyres])

    def total_stiffness(self) -> np.ndarray:
        coupling = self.coupling_matrix
        return self.stiffness_matrix + coupling.T @ (self.tyre_stiffness_n_m[:, None] * coupling)

    def total_damping(self) -> np.ndarray:
        coupling = self.coupling_matrix
        return self.damping_matrix + coupling.T @ (self.tyre_damping_n_s_m[:, None] * coupling)

    def state_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """A (2n x 2n) and B (2n x 2 Nt) of x' = A x + B [u, u'] (the 14 state equations of §2.3)."""
        n = self.dof_count
        coupling = self.coupling_matrix
        inverse_mass = np.linalg.inv(self.mass_matrix) if n else np.zeros((0, 0))
        a = np.zeros((2 * n, 2 * n))
        a[:n, n:] = np.eye(n)
        a[n:, :n] = -inverse_mass @ self.total_stiffness()
        a[n:, n:] = -inverse_mass @ self.total_damping()
        b = np.zeros((2 * n, 2 * self.tyre_count))
        b[n:, : self.tyre_count] = inverse_mass @ (coupling.T * self.tyre_stiffness_n_m)
        b[n:, self.tyre_count :] = inverse_mass @ (coupling.T * self.tyre_damping_n_s_m)
        return a, b

    def contact_force_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """C (Nt x 2n) and D (Nt x 2 Nt) of the dynamic tyre force N_l - N_static,l = C x + D [u, u']."""
        n = self.dof_count
        coupling = self.coupling_matrix
        stiffness, damping = self.tyre_stiffness_n_m, self.tyre_damping_n_s_m
        output = np.zeros((self.tyre_count, 2 * n))
        output[:, :n] = -stiffness[:, None] * coupling
        output[:, n:] = -damping[:, None] * coupling
        feedthrough = np.hstack([np.diag(stiffness), np.diag(damping)])
        return output, feedthrough

    def static_dofs(self, contact_m: np.ndarray, contact_rate_m_s: np.ndarray) -> np.ndarray:
        """q (batch, n) at rest under the contact input u, u' held (batch, tyres each): the equilibrium of the
        state equations, K q = G^T (k u + c u') with K the suspension and tyre stiffness; exactly 0 where u and u'
        are 0."""
        contact = np.asarray(contact_m, dtype=float)
        rate = np.asarray(contact_rate_m_s, dtype=float)
        dofs = np.zeros((contact.shape[0], self.dof_count))
        loaded = np.any(contact != 0, axis=1) | np.any(rate != 0, axis=1)
        if self.dof_count and np.any(loaded):
            forces = contact[loaded] * self.tyre_stiffness_n_m + rate[loaded] * self.tyre_damping_n_s_m
            dofs[loaded] = np.linalg.solve(self.total_stiffness(), (forces @ self.coupling_matrix).T).T
        return dofs

    def modal_analysis(self) -> list[VehicleMode]:
        """Complex modes on a rigid road (u = 0), named by the DOF holding most kinetic energy (Table 2)."""
        if self.dof_count == 0:
            return []
        a, _ = self.state_matrices()
        eigenvalues, vectors = np.linalg.eig(a)
        n = self.dof_count
        masses = np.diag(self.mass_matrix)
        dominant = np.argmax(np.abs(vectors[:n]) ** 2 * masses[:, None], axis=0)
        modes = []
        for index in np.nonzero(eigenvalues.imag > 1e-9 * np.abs(eigenvalues))[0]:
            magnitude = abs(eigenvalues[index])
            modes.append(
                VehicleMode(self.dof_modes[dominant[index]], magnitude / (2 * np.pi),
                            -eigenvalues[index].real / magnitude)
            )
        real = [i for i in range(eigenvalues.size) if abs(eigenvalues[i].imag) <= 1e-9 * abs(eigenvalues[i])]
        for dof in sorted({int(dominant[i]) for i in real}):
            roots = sorted((eigenvalues[i].real for i in real if dominant[i] == dof), reverse=True)
            while roots:
                pair = roots[:2]
                roots = roots[2:]
                magnitude = float(np.sqrt(np.prod(np.abs(pair)))) if len(pair) == 2 else abs(pair[0])
                ratio = float(-np.sum(pair) / (2 * magnitude)) if len(pair) == 2 else 1.0
                modes.append(VehicleMode(f"{self.dof_modes[dof]} (overdamped)", magnitude / (2 * np.pi), ratio))
        return sorted(modes, key=lambda mode: mode.frequency_hz)


def gravity_static_loads(
    mass_matrix: np.ndarray,
    vertical_dofs: np.ndarray,
    total_stiffness: np.ndarray,
    coupling: np.ndarray,
    tyre_stiffness: np.ndarray,
) -> np.ndarray:
    """Static tyre loads N_static from the weight: solve K q_s = -g m, then N_static = -k G q_s."""
    gravity = -GRAVITY_M_S2 * np.diag(mass_matrix) * vertical_dofs
    settlement = np.linalg.solve(total_stiffness, gravity)
    return -tyre_stiffness * (coupling @ settlement)
