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
import scipy.signal

from vbi_common.lti import apply_matrix


@dataclass(frozen=True)
class BridgeWindow:
    """One window's bridge solution. T, T' and the modal forces are kept mode-major (modes, batch, samples);
    the deflection and its rate under each tyre are (batch, samples, tyres)."""

    modal_displacement: np.ndarray
    modal_velocity: np.ndarray
    modal_forces_kbs: np.ndarray
    deflection_m: np.ndarray
    deflection_rate_m_s: np.ndarray

    @property
    def modal_states(self) -> np.ndarray:
        """[T, T'] as (batch, samples, 2M)."""
        return np.concatenate([self.modal_displacement, self.modal_velocity], axis=0).transpose(1, 2, 0)

    @property
    def modal_forces(self) -> np.ndarray:
        """F_k as (batch, samples, M)."""
        return self.modal_forces_kbs.transpose(1, 2, 0)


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
        # (paths, grid, 3 M): value, slope and curvature of every mode side by side, one gather per node.
        stacked = np.array(tables)  # (paths, orders, grid, modes)
        self.tables = np.concatenate([stacked[:, order] for order in range(3)], axis=-1)
        self.mode_count = model.mode_count

    def evaluate(self, tyre_x_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Values and x-slopes at tyre positions (..., tyres) -> (..., tyres, modes) each."""
        x = np.asarray(tyre_x_m, dtype=float)
        count = self.mode_count
        values = np.zeros(x.shape + (count,))
        slopes = np.zeros(x.shape + (count,))
        on_deck = (x >= 0.0) & (x <= self.length_m)
        path = np.broadcast_to(self._tyre_path, x.shape)[on_deck]
        scaled = x[on_deck] / self.spacing_m
        index = np.minimum(scaled.astype(int), self.tables.shape[1] - 2)
        t = (scaled - index)[:, None]
        h = self.spacing_m
        t2, t3 = t * t, t * t * t
        w0, w1, w2, w3 = 2 * t3 - 3 * t2 + 1, (t3 - 2 * t2 + t) * h, -2 * t3 + 3 * t2, (t3 - t2) * h
        left, right = self.tables[path, index], self.tables[path, index + 1]
        f, df, ddf = slice(0, count), slice(count, 2 * count), slice(2 * count, 3 * count)
        values[on_deck] = w0 * left[:, f] + w1 * left[:, df] + w2 * right[:, f] + w3 * right[:, df]
        slopes[on_deck] = w0 * left[:, df] + w1 * left[:, ddf] + w2 * right[:, df] + w3 * right[:, ddf]
        return values, slopes


def _ramp_integral(z: np.ndarray) -> np.ndarray:
    """(e^z - 1 - z) / z^2, by its series where z is small."""
    small = np.abs(z) < 1e-3
    safe = np.where(small, 1.0, z)
    return np.where(small, 0.5 + z / 6.0 + z * z / 24.0, (np.expm1(safe) - safe) / safe**2)


class ModalOscillators:
    """Exact first-order-hold solution of the uncoupled modal equations (eq 6) for underdamped modes.

    Mode k has the eigenvalue lambda = -zeta omega + i omega sqrt(1 - zeta^2) and the complex coordinate
    eta = (conj(lambda) T - T') / (conj(lambda) - lambda), with eta' = lambda eta + F / (lambda - conj(lambda)),
    T = 2 Re(eta) and T' = 2 Re(lambda eta). Over a step h with F linear:
    eta_{k+1} = e^{lambda h} eta_k + c [F_k ((e^{lambda h} - 1) / lambda - h R) + F_{k+1} h R],
    R = (e^{lambda h} - 1 - lambda h) / (lambda h)^2 — the convolution of eq 8 with eq 7, exact to the step.
    """

    def __init__(self, model, time_step_s: float):
        omega, zeta = model.angular_frequencies_rad_s, model.damping_ratios
        if np.any(zeta >= 1.0):
            raise ValueError("every bridge mode must be underdamped (damping ratio < 1)")
        h = time_step_s
        self.eigenvalues = -zeta * omega + 1j * omega * np.sqrt(1.0 - zeta**2)
        z = self.eigenvalues * h
        self.transition = np.exp(z)
        coupling = 1.0 / (self.eigenvalues - np.conj(self.eigenvalues))
        ramp = h * _ramp_integral(z)
        self.start_gain = coupling * (h * np.expm1(z) / z - ramp)
        self.end_gain = coupling * ramp
        self.mode_count = omega.size

    def to_modal(self, state: np.ndarray) -> np.ndarray:
        count = self.mode_count
        conjugate = np.conj(self.eigenvalues)
        return (conjugate * state[..., :count] - state[..., count:]) / (conjugate - self.eigenvalues)

    def propagate(self, initial_state: np.ndarray, forces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """T and T' (modes, batch, samples) from initial_state [T, T'] (batch, 2M) and forces (modes, batch,
        samples); the mode-major layout keeps every filtered series contiguous."""
        count, batch, steps = forces.shape
        forcing = self.start_gain[:, None, None] * forces[:, :, :-1] + self.end_gain[:, None, None] * forces[:, :, 1:]
        modal = np.empty((count, batch, steps), dtype=complex)
        modal[:, :, 0] = self.to_modal(initial_state).T
        if steps <= _DIRECT_STEPS:
            transition = self.transition[:, None]
            for k in range(steps - 1):
                modal[:, :, k + 1] = transition * modal[:, :, k] + forcing[:, :, k]
        else:
            for index, transition in enumerate(self.transition):
                modal[index, :, 1:], _ = scipy.signal.lfilter(
                    [1.0], [1.0, -transition], forcing[index], axis=1, zi=(transition * modal[index, :, 0])[:, None]
                )
        return 2.0 * modal.real, 2.0 * (self.eigenvalues[:, None, None] * modal).real


_DIRECT_STEPS = 64


class BridgeSystem:
    """The deck's modal equations discretised at the time step, and the shapes along the tyre paths; built once
    per scenario and shared by every crossing."""

    def __init__(self, model, time_step_s: float, tyre_y_m: np.ndarray):
        self.model = model
        self.time_step_s = time_step_s
        self.tyre_y_m = np.asarray(tyre_y_m, dtype=float)
        self.oscillators = ModalOscillators(model, time_step_s)
        self.path_shapes = TyrePathShapes(model, self.tyre_y_m)
        self._shape_cache: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def tyre_shapes(self, tyre_x_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Phi_k and dPhi_k/dx at the tyres, (batch, samples, tyres, M); the last answer is reused while the
        positions repeat (every iteration of a window, every profile at one speed)."""
        cache = self._shape_cache
        if cache is not None and cache[0].shape == tyre_x_m.shape and np.array_equal(cache[0], tyre_x_m):
            return cache[1], cache[2]
        if tyre_x_m.shape[0] > 1 and np.all(tyre_x_m == tyre_x_m[:1]):
            values, slopes = self.path_shapes.evaluate(tyre_x_m[:1])
            values = np.broadcast_to(values, tyre_x_m.shape + values.shape[-1:])
            slopes = np.broadcast_to(slopes, values.shape)
        else:
            values, slopes = self.path_shapes.evaluate(tyre_x_m)
        self._shape_cache = (np.array(tyre_x_m, copy=True), values, slopes)
        return values, slopes


def _contract_tyres(shapes: np.ndarray, loads: np.ndarray) -> np.ndarray:
    """F_k = sum_l Phi_k(x_l) P_l as (modes, batch, samples), summed tyre by tyre in a fixed order: the result
    does not depend on memory alignment (einsum's and BLAS's vector paths do), so every process agrees bit for
    bit."""
    forces = np.zeros((shapes.shape[-1],) + loads.shape[:2])
    for tyre in range(loads.shape[2]):
        forces += np.moveaxis(shapes[:, :, tyre, :], 2, 0) * loads[:, :, tyre]
    return forces


def _contract_modes(shapes: np.ndarray, modal: np.ndarray) -> np.ndarray:
    """sum_k Phi_k(x_l) q_k as (batch, samples, tyres), summed mode by mode in a fixed order."""
    total = np.zeros(shapes.shape[:3])
    for mode in range(modal.shape[0]):
        total += shapes[..., mode] * modal[mode][:, :, None]
    return total


class BridgeHalf:
    """The committed modal state of a batch of crossings; solves windows of the iteration."""

    def __init__(self, system: BridgeSystem, batch: int = 1):
        self.system = system
        self.model = system.model
        self.batch = batch
        self.state = np.zeros((batch, 2 * system.model.mode_count))

    @property
    def mode_count(self) -> int:
        return self.model.mode_count

    def solve(self, tyre_x_m: np.ndarray, tyre_speed_m_s: np.ndarray, tyre_loads_n: np.ndarray) -> BridgeWindow:
        """Bridge response over a window whose first sample is the committed state (eqs 6–8).

        tyre_x_m, tyre_loads_n: (batch, samples, tyres); tyre_speed_m_s: the tyres' dx/dt, (batch,) or like
        tyre_x_m.
        """
        values, slopes = self.system.tyre_shapes(tyre_x_m)
        forces = _contract_tyres(values, tyre_loads_n)
        displacement, velocity = self.system.oscillators.propagate(self.state, forces)
        deflection = _contract_modes(values, displacement)
        speed = np.asarray(tyre_speed_m_s, dtype=float)
        speed = speed.reshape(-1, 1, 1) if speed.ndim <= 1 else speed
        rate = _contract_modes(values, velocity) + speed * _contract_modes(slopes, displacement)
        return BridgeWindow(displacement, velocity, forces, deflection, rate)

    def commit(self, window: BridgeWindow) -> None:
        self.state = np.concatenate([window.modal_displacement[:, :, -1], window.modal_velocity[:, :, -1]]).T.copy()


def point_response(model, modal_states: np.ndarray, modal_forces: np.ndarray, point_shapes: np.ndarray) -> PointResponse:
    """w, w', w'' at fixed points (eq 2) from modal states [T, T'] and forces; T'' from eq 6.

    modal_states (..., 2M), modal_forces (..., M), point_shapes (points, M) -> (..., points) each.
    """
    count = model.mode_count
    omega, zeta = model.angular_frequencies_rad_s, model.damping_ratios
    position, velocity = modal_states[..., :count], modal_states[..., count:]
    acceleration = modal_forces - 2.0 * zeta * omega * velocity - omega**2 * position
    return PointResponse(
        apply_matrix(position, point_shapes),
        apply_matrix(velocity, point_shapes),
        apply_matrix(acceleration, point_shapes),
    )


def static_deflection_history(model, point_shapes: np.ndarray, tyre_x_m: np.ndarray, tyre_y_m: np.ndarray,
                              static_loads_n: np.ndarray) -> np.ndarray:
    """Static deflection (V = 0) at points with the static tyre loads at positions tyre_x_m (samples, tyres):
    w_static = sum_k Phi_k(p) F_k / omega_k^2, with the same modes as the dynamic response; (samples, points)."""
    y = np.broadcast_to(tyre_y_m, tyre_x_m.shape)
    shapes = model.shapes(tyre_x_m.ravel(), y.ravel()).reshape(tyre_x_m.shape + (model.mode_count,))
    forces = np.einsum("stk,t->sk", shapes, -np.asarray(static_loads_n))
    return (forces / model.angular_frequencies_rad_s**2) @ point_shapes.T


def static_deflection_envelope(
    model,
    point_shapes: np.ndarray,
    tyre_x_offsets_m: np.ndarray,
    tyre_y_m: np.ndarray,
    static_loads_n: np.ndarray,
    spacing_m: float = 0.02,
) -> np.ndarray:
    """Maximum downward static deflection at each point (§3.2): the vehicle's static loads moved across the deck
    in steps of ``spacing_m``."""
    front, rear = np.max(tyre_x_offsets_m), np.min(tyre_x_offsets_m)
    reference = np.arange(-front, model.length_m - rear + spacing_m, spacing_m)
    tyre_x = reference[:, None] + np.asarray(tyre_x_offsets_m)[None, :]
    return np.max(-static_deflection_history(model, point_shapes, tyre_x, tyre_y_m, static_loads_n), axis=0)
