"""The bridge half of Figure 4: modal response to moving tyre loads by superposition (eqs 2, 6–8).

Given tyre loads P_l(t) (positive upwards) at positions x_l(t), the modal forces are
F_k(t) = sum_l Phi_k(x_l(t)) P_l(t) (eq 6 for point loads) and the normal coordinates T_k follow
T_k'' + 2 zeta_k omega_k T_k' + omega_k^2 T_k = F_k exactly for piecewise-linear F_k (the convolution of eq 8
with the impulse responses of eq 7, evaluated exactly to the time step by the first-order-hold recurrence).
The deck deflection (eq 2) under each tyre and its rate as the tyre sees it,
d/dt w(x_l(t), t) = sum_k [Phi_k(x_l) T_k' + x_l' dPhi_k/dx(x_l) T_k], go back to the vehicle half.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vbi_common.lti import DiscreteLTI, apply_matrix


@dataclass(frozen=True)
class BridgeWindow:
    """One window's bridge solution: modal states [T, T'] (batch, samples, 2M), modal forces (batch, samples,
    M), and the deflection and its rate under each tyre (batch, samples, tyres)."""

    modal_states: np.ndarray
    modal_forces: np.ndarray
    deflection_m: np.ndarray
    deflection_rate_m_s: np.ndarray


@dataclass(frozen=True)
class PointResponse:
    """Vertical displacement, velocity and acceleration at points (batch, samples, points), upwards."""

    displacement_m: np.ndarray
    velocity_m_s: np.ndarray
    acceleration_m_s2: np.ndarray


def modal_state_matrices(model) -> tuple[np.ndarray, np.ndarray]:
    """A, B of the uncoupled modal equations (eq 6) with the state [T, T'] and the input F."""
    omega = model.angular_frequencies_rad_s
    count = omega.size
    a = np.zeros((2 * count, 2 * count))
    a[:count, count:] = np.eye(count)
    a[count:, :count] = -np.diag(omega**2)
    a[count:, count:] = -np.diag(2.0 * model.damping_ratios * omega)
    b = np.zeros((2 * count, count))
    b[count:] = np.eye(count)
    return a, b


class TyrePathShapes:
    """Phi_k(x, y_l) and dPhi_k/dx along the tyre paths y = y_l, tabulated once on a fine x grid with their
    x-derivatives and read back by cubic Hermite interpolation (error ~ h^4 max|d4 Phi/dx4| / 384, below
    1e-9 of the shapes' scale at the default 0.01 m); zero off the deck."""

    def __init__(self, model, tyre_y_m: np.ndarray, spacing_m: float = 0.01):
        self.length_m = model.length_m
        intervals = int(np.ceil(model.length_m / spacing_m))
        self.spacing_m = model.length_m / intervals
        grid = np.linspace(0.0, model.length_m, intervals + 1)
        self.tyre_y_m = np.asarray(tyre_y_m, dtype=float)
        paths, self._tyre_path = np.unique(self.tyre_y_m, return_inverse=True)
        tables = []
        for y in paths:
            ys = np.full_like(grid, y)
            tables.append([model.shapes(grid, ys, x_order=order) for order in range(3)])
        self.tables = np.array(tables)  # (paths, orders, grid, modes)

    def evaluate(self, tyre_x_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Values and x-slopes at tyre positions (..., tyres) -> (..., tyres, modes) each."""
        x = np.asarray(tyre_x_m, dtype=float)
        on_deck = (x >= 0.0) & (x <= self.length_m)
        scaled = np.clip(x, 0.0, self.length_m) / self.spacing_m
        index = np.minimum(scaled.astype(int), self.tables.shape[2] - 2)
        t = (scaled - index)[..., None]
        h = self.spacing_m
        t2, t3 = t * t, t * t * t
        weights = (2 * t3 - 3 * t2 + 1, (t3 - 2 * t2 + t) * h, -2 * t3 + 3 * t2, (t3 - t2) * h)
        tyre = np.broadcast_to(self._tyre_path, x.shape)
        results = []
        for order in (0, 1):
            table, derivative = self.tables[:, order], self.tables[:, order + 1]
            value = (
                weights[0] * table[tyre, index] + weights[1] * derivative[tyre, index]
                + weights[2] * table[tyre, index + 1] + weights[3] * derivative[tyre, index + 1]
            )
            results.append(value * on_deck[..., None])
        return results[0], results[1]


class BridgeSystem:
    """The deck's modal equations discretised at the time step, and the shapes along the tyre paths; built once
    per scenario and shared by every crossing."""

    def __init__(self, model, time_step_s: float, tyre_y_m: np.ndarray):
        self.model = model
        self.time_step_s = time_step_s
        self.tyre_y_m = np.asarray(tyre_y_m, dtype=float)
        a, b = modal_state_matrices(model)
        self.discrete = DiscreteLTI(a, b, time_step_s)
        self.path_shapes = TyrePathShapes(model, self.tyre_y_m)


class BridgeHalf:
    """The committed modal state of a batch of crossings; solves windows of the iteration."""

    def __init__(self, system: BridgeSystem, batch: int = 1):
        self.system = system
        self.model = system.model
        self.batch = batch
        self.state = np.zeros((batch, 2 * system.model.mode_count))
        self._shape_cache: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    @property
    def mode_count(self) -> int:
        return self.model.mode_count

    def tyre_shapes(self, tyre_x_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Phi_k and dPhi_k/dx at the tyres, (batch, samples, tyres, M); reused while positions repeat."""
        if self._shape_cache is not None and np.array_equal(self._shape_cache[0], tyre_x_m):
            return self._shape_cache[1], self._shape_cache[2]
        if tyre_x_m.shape[0] > 1 and np.all(tyre_x_m == tyre_x_m[:1]):
            values, slopes = self.system.path_shapes.evaluate(tyre_x_m[:1])
            values = np.broadcast_to(values, tyre_x_m.shape + values.shape[-1:])
            slopes = np.broadcast_to(slopes, values.shape)
        else:
            values, slopes = self.system.path_shapes.evaluate(tyre_x_m)
        self._shape_cache = (np.array(tyre_x_m, copy=True), values, slopes)
        return values, slopes

    def solve(self, tyre_x_m: np.ndarray, tyre_speed_m_s: np.ndarray, tyre_loads_n: np.ndarray) -> BridgeWindow:
        """Bridge response over a window whose first sample is the committed state (eqs 6–8).

        tyre_x_m, tyre_loads_n: (batch, samples, tyres); tyre_speed_m_s: (batch,) the tyres' dx/dt.
        """
        values, slopes = self.tyre_shapes(tyre_x_m)
        forces = np.einsum("bstk,bst->bsk", values, tyre_loads_n)
        states = self.system.discrete.propagate(self.state, forces)
        count = self.mode_count
        displacement, velocity = states[:, :, :count], states[:, :, count:]
        deflection = np.einsum("bstk,bsk->bst", values, displacement)
        speed = np.asarray(tyre_speed_m_s, dtype=float).reshape(-1, 1, 1)
        rate = np.einsum("bstk,bsk->bst", values, velocity) + speed * np.einsum("bstk,bsk->bst", slopes, displacement)
        return BridgeWindow(states, forces, deflection, rate)

    def commit(self, window: BridgeWindow) -> None:
        self.state = window.modal_states[:, -1].copy()

    def point_response(self, modal_states: np.ndarray, modal_forces: np.ndarray, point_shapes: np.ndarray) -> PointResponse:
        """w, w', w'' at fixed points (eq 2) from modal states; T'' from eq 6. point_shapes: (points, M)."""
        count = self.mode_count
        omega, zeta = self.model.angular_frequencies_rad_s, self.model.damping_ratios
        position, velocity = modal_states[..., :count], modal_states[..., count:]
        acceleration = modal_forces - 2.0 * zeta * omega * velocity - omega**2 * position
        return PointResponse(
            apply_matrix(position, point_shapes),
            apply_matrix(velocity, point_shapes),
            apply_matrix(acceleration, point_shapes),
        )


def static_deflection_envelope(
    model,
    point_shapes: np.ndarray,
    tyre_x_offsets_m: np.ndarray,
    tyre_y_m: np.ndarray,
    static_loads_n: np.ndarray,
    spacing_m: float = 0.02,
) -> np.ndarray:
    """Maximum downward static deflection at each point (V = 0, §3.2): the vehicle's static loads moved across
    the deck, w_static = sum_k Phi_k(p) F_k / omega_k^2 with the same modes as the dynamic response."""
    front, rear = np.max(tyre_x_offsets_m), np.min(tyre_x_offsets_m)
    reference = np.arange(-front, model.length_m - rear + spacing_m, spacing_m)
    tyre_x = reference[:, None] + np.asarray(tyre_x_offsets_m)[None, :]
    y = np.broadcast_to(tyre_y_m, tyre_x.shape)
    shapes = model.shapes(tyre_x.ravel(), y.ravel()).reshape(tyre_x.shape + (model.mode_count,))
    forces = np.einsum("stk,t->sk", shapes, -np.asarray(static_loads_n))
    deflection = (forces / model.angular_frequencies_rad_s**2) @ point_shapes.T
    return np.max(-deflection, axis=0)
