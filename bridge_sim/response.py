"""The bridge half of Figure 4: modal response to moving tyre loads by superposition (eqs 2, 6–8).

Given tyre loads P_l(t) (positive upwards) at positions x_l(t), the modal forces are
F_k(t) = sum_l Phi_k(x_l(t)) P_l(t) (eq 6 for point loads) and the normal coordinates T_k follow
T_k'' + 2 zeta_k omega_k T_k' + omega_k^2 T_k = F_k exactly for piecewise-linear F_k (the convolution of eq 8
with the impulse responses of eq 7, evaluated exactly to the time step by the first-order-hold recurrence).
The deck deflection (eq 2) under each tyre and its rate as the tyre sees it,
d/dt w(x_l(t), t) = sum_k [Phi_k(x_l) T_k' + x_l' dPhi_k/dx(x_l) T_k], go back to the vehicle half.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse

from vbi_common.lti import apply_matrix, join_consecutive, lfilter


@dataclass(frozen=True)
class BridgeWindow:
    """One window's bridge solution. T, T' and the modal forces are (batch, modes, samples), so that every
    filtered series is contiguous; the deflection and its rate under each tyre are (batch, samples, tyres)."""

    modal_displacement: np.ndarray
    modal_velocity: np.ndarray
    modal_forces_bms: np.ndarray
    deflection_m: np.ndarray
    deflection_rate_m_s: np.ndarray

    @property
    def modal_states(self) -> np.ndarray:
        """[T, T'] as (batch, samples, 2M)."""
        return np.concatenate([self.modal_displacement, self.modal_velocity], axis=1).transpose(0, 2, 1)

    @property
    def modal_forces(self) -> np.ndarray:
        """F_k as (batch, samples, M)."""
        return self.modal_forces_bms.transpose(0, 2, 1)

    @property
    def final_state(self) -> np.ndarray:
        """[T, T'] at the window's last sample, (batch, 2M)."""
        return np.concatenate([self.modal_displacement[:, :, -1], self.modal_velocity[:, :, -1]], axis=1)


def join_windows(parts: list[BridgeWindow]) -> BridgeWindow:
    """Consecutive windows, each starting at the last sample of the one before, as one window over all their
    samples (the shared samples once); a single window is returned as it is."""
    if len(parts) == 1:
        return parts[0]
    return BridgeWindow(*(join_consecutive([getattr(part, name) for part in parts], axis) for name, axis in (
        ("modal_displacement", 2), ("modal_velocity", 2), ("modal_forces_bms", 2), ("deflection_m", 1),
        ("deflection_rate_m_s", 1))))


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


@dataclass(frozen=True)
class TyreShapes:
    """Phi_k and dPhi_k/dx under each tyre over a window's samples, kept only on the samples [first, stop) where
    the tyre can be on the deck (zero elsewhere in that range): values[l], slopes[l] are (batch, modes, n_l)."""

    sample_count: int
    ranges: tuple[tuple[int, int], ...]
    values: tuple[np.ndarray, ...]
    slopes: tuple[np.ndarray, ...]

    def window(self, start: int, stop: int) -> TyreShapes:
        """The shapes of samples start..stop-1 (a view)."""
        ranges, values, slopes = [], [], []
        for (first, end), value, slope in zip(self.ranges, self.values, self.slopes):
            low, high = max(first, start), min(end, stop)
            if high <= low:
                low = high = start
            ranges.append((low - start, high - start))
            values.append(value[:, :, low - first : high - first])
            slopes.append(slope[:, :, low - first : high - first])
        return TyreShapes(stop - start, tuple(ranges), tuple(values), tuple(slopes))

    def dense(self) -> tuple[np.ndarray, np.ndarray]:
        """Values and slopes as (batch, tyres, modes, samples), zero where a tyre is off the deck: for short
        windows, whose cost is the number of array operations rather than their size."""
        batch, modes = self.values[0].shape[:2]
        values = np.zeros((batch, len(self.ranges), modes, self.sample_count))
        slopes = np.zeros_like(values)
        for tyre, ((first, stop), value, slope) in enumerate(zip(self.ranges, self.values, self.slopes)):
            values[:, tyre, :, first:stop] = value
            slopes[:, tyre, :, first:stop] = slope
        return values, slopes


class TyrePathShapes:
    """Phi_k(x, y_l) and dPhi_k/dx along the tyre paths y = y_l. Along a line y = y_l the modes are fixed
    combinations of the longitudinal functions, Phi_k(x, y_l) = sum_i phi_i(x) C_ik(y_l) (eq 12 summed over j),
    so only the I functions phi_i are interpolated, once per axle (its two tyres share x), on a fine x grid by
    cubic Hermite interpolation from their tabulated values and derivatives (error ~ h^4 max|d4 phi/dx4| / 384,
    below 1e-9 of the shapes' scale at the default 0.01 m), then combined per tyre by one product; zero off
    the deck."""

    def __init__(self, model, tyre_y_m: np.ndarray, spacing_m: float = 0.01):
        self.length_m = model.length_m
        intervals = int(np.ceil(model.length_m / spacing_m))
        self.spacing_m = model.length_m / intervals
        grid = np.linspace(0.0, model.length_m, intervals + 1)
        self.tyre_y_m = np.asarray(tyre_y_m, dtype=float)
        value, slope, curvature = (model.x_basis(grid, order) for order in range(3))
        # Rows: grid points' [phi, phi'] then their [phi', phi'']; a position's four Hermite weights pick the
        # rows of the grid points around it, so interpolating phi and phi' is one sparse product.
        self.table = np.block([[value, slope], [slope, curvature]])
        self.function_count = value.shape[1]
        # Per tyre, [Phi; dPhi/dx] (2M rows) = blockdiag(C^T, C^T) [phi, phi']^T.
        self.path_coefficients = [scipy.linalg.block_diag(*[model.path_coefficients(y).T] * 2) for y in self.tyre_y_m]
        self.mode_count = model.mode_count

    def _basis_along(self, position: np.ndarray, on_deck: np.ndarray) -> np.ndarray:
        """[phi_i, phi_i'] at positions (batch, n), zero off the deck: (batch n, 2I)."""
        h, points = self.spacing_m, self.table.shape[0] // 2
        scaled = (np.clip(position, 0.0, self.length_m) / h).ravel()
        index = np.minimum(scaled.astype(np.intp), points - 2)
        t = scaled - index
        t2 = t * t
        t3 = t2 * t
        weights = np.stack([2.0 * t3 - 3.0 * t2 + 1.0, (t3 - 2.0 * t2 + t) * h,
                            3.0 * t2 - 2.0 * t3, (t3 - t2) * h], axis=1)
        weights *= on_deck.reshape(-1, 1)
        columns = np.stack([index, index + points, index + 1, index + 1 + points], axis=1)
        count = index.size
        hermite = scipy.sparse.csr_matrix((weights.ravel(), columns.ravel(), np.arange(0, 4 * count + 1, 4)),
                                          shape=(count, 2 * points))
        return hermite @ self.table

    def along_tyres(self, tyre_x_m: np.ndarray) -> TyreShapes:
        """Shapes under every tyre at positions (batch, samples, tyres)."""
        x = np.asarray(tyre_x_m, dtype=float)
        batch, samples, tyres = x.shape
        ranges, values, slopes, interpolated = [], [], [], []
        for tyre in range(tyres):
            position = x[:, :, tyre]
            on_deck = (position >= 0.0) & (position <= self.length_m)
            columns = np.flatnonzero(on_deck.any(axis=0))
            first, stop = (int(columns[0]), int(columns[-1]) + 1) if columns.size else (0, 0)
            position = position[:, first:stop]
            shared = next((basis for (bounds, other), basis in interpolated
                           if bounds == (first, stop) and np.array_equal(other, position)), None)
            if shared is None:
                shared = self._basis_along(position, on_deck[:, first:stop])
                interpolated.append((((first, stop), position), shared))
            combined = (self.path_coefficients[tyre] @ shared.T).reshape(2, self.mode_count, batch, stop - first)
            ranges.append((first, stop))
            values.append(np.ascontiguousarray(combined[0].transpose(1, 0, 2)))
            slopes.append(np.ascontiguousarray(combined[1].transpose(1, 0, 2)))
        return TyreShapes(samples, tuple(ranges), tuple(values), tuple(slopes))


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

    Long windows run the same recurrence in real arithmetic: with a = e^{lambda h}, 2 eta = N(q) y where
    y is F through the real all-pole filter 1 / ((1 - a q^-1)(1 - conj(a) q^-1)) (one ``lfilter`` per mode)
    and N(q) a three-tap numerator, so T = Re N(q) y and T' = Re lambda N(q) y are short FIR sums over all
    modes at once; the two samples of y before the window are chosen to reproduce the initial state. The
    price is rounding of ~eps / (omega h)^2 relative (the pole pair sits near 1), 6e-13 for mode 1 at 1 ms.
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
        # The factor 2 of T = 2 Re(eta) is folded into the gains and the initial coordinate: the recurrence runs
        # on 2 eta.
        self.start_gain = (2.0 * coupling * (h * np.expm1(z) / z - ramp))[:, None]
        self.end_gain = (2.0 * coupling * ramp)[:, None]
        self._conjugate = np.conj(self.eigenvalues)
        self._modal_scale = 2.0 / (self._conjugate - self.eigenvalues)
        self.mode_count = omega.size
        start_gain, end_gain, transition = self.start_gain[:, 0], self.end_gain[:, 0], self.transition
        # 2 eta = N(q) y, N = G_e + (G_s - G_e conj(a)) q^-1 - G_s conj(a) q^-2, y = F / D(q) (all-pole, real).
        numerator = np.stack([end_gain, start_gain - end_gain * np.conj(transition),
                              -start_gain * np.conj(transition)])
        self._pole_sum, self._pole_product = 2.0 * transition.real, np.abs(transition) ** 2
        self._pole_filters = [np.array([1.0, -total, product])
                              for total, product in zip(self._pole_sum, self._pole_product)]
        self._displacement_taps = numerator.real[:, :, None]
        self._velocity_taps = (self.eigenvalues * numerator).real[:, :, None]
        self._history_gain = end_gain * transition + start_gain

    def to_modal(self, state: np.ndarray) -> np.ndarray:
        """2 eta from [T, T'] (..., 2M)."""
        count = self.mode_count
        return (self._conjugate * state[..., :count] - state[..., count:]) * self._modal_scale

    def propagate(self, initial_state: np.ndarray, forces: np.ndarray, at=None) -> tuple[np.ndarray, np.ndarray]:
        """T and T' (batch, modes, samples) from initial_state [T, T'] (batch, 2M) and forces (batch, modes,
        samples); with ``at`` (an index array or slice of the samples) only at those samples, the same values."""
        if forces.shape[2] <= _DIRECT_STEPS:
            displacement, velocity = self._recurrence(initial_state, forces)
            return (displacement, velocity) if at is None else (displacement[:, :, at], velocity[:, :, at])
        batch, count, steps = forces.shape
        # y_{-2}, y_{-1} such that (N y)_0 = 2 eta_0, given y_0 = F_0 + 2 Re(a) y_{-1} - |a|^2 y_{-2}.
        history = (self.to_modal(initial_state) - self.end_gain[:, 0] * forces[:, :, 0]) / self._history_gain
        before_last = history.imag / self.transition.imag
        last = history.real + self.transition.real * before_last
        filtered = np.empty((batch, count, steps + 2))
        filtered[:, :, 0], filtered[:, :, 1] = before_last, last
        # lfilter's state (transposed direct form II) after the outputs y_{-2}, y_{-1}.
        initial = np.stack([self._pole_sum * last - self._pole_product * before_last, -self._pole_product * last],
                           axis=-1)
        for index, pole_filter in enumerate(self._pole_filters):
            filtered[:, index, 2:], _ = lfilter([1.0], pole_filter, forces[:, index], zi=initial[:, index])
        current, previous, earlier = filtered[:, :, 2:], filtered[:, :, 1:-1], filtered[:, :, :-2]
        if at is not None:
            current, previous, earlier = current[:, :, at], previous[:, :, at], earlier[:, :, at]
        scratch = np.empty_like(current)
        outputs = []
        for taps in (self._displacement_taps, self._velocity_taps):
            output = np.multiply(taps[0], current)
            output += np.multiply(taps[1], previous, out=scratch)
            output += np.multiply(taps[2], earlier, out=scratch)
            outputs.append(output)
        return outputs[0], outputs[1]

    def _recurrence(self, initial_state: np.ndarray, forces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The complex recurrence step by step: fewer array operations for short windows."""
        batch, count, steps = forces.shape
        modal = np.empty((batch, count, steps), dtype=complex)
        modal[:, :, 0] = self.to_modal(initial_state)
        forcing = self.start_gain * forces[:, :, :-1] + self.end_gain * forces[:, :, 1:]
        transition = self.transition
        for k in range(steps - 1):
            modal[:, :, k + 1] = transition * modal[:, :, k] + forcing[:, :, k]
        displacement = np.ascontiguousarray(modal.real)
        velocity = self.eigenvalues.real[:, None] * displacement - self.eigenvalues.imag[:, None] * modal.imag
        return displacement, velocity


_DIRECT_STEPS = 64
_SHORT_WINDOW_SAMPLES = 16


class BridgeSystem:
    """The deck's modal equations discretised at the time step, and the shapes along the tyre paths; built once
    per scenario and shared by every crossing."""

    def __init__(self, model, time_step_s: float, tyre_y_m: np.ndarray):
        self.model = model
        self.time_step_s = time_step_s
        self.tyre_y_m = np.asarray(tyre_y_m, dtype=float)
        self.oscillators = ModalOscillators(model, time_step_s)
        self.path_shapes = TyrePathShapes(model, self.tyre_y_m)
        self._crossing: tuple[np.ndarray, TyreShapes] | None = None

    def at_model(self, model) -> BridgeSystem:
        """The same tyre paths with another model of the same shapes (the deck at another temperature): its modal
        equations, the path shapes and the last crossing's shapes shared."""
        other = copy.copy(self)
        other.model = model
        other.oscillators = ModalOscillators(model, self.time_step_s)
        return other

    def crossing_shapes(self, tyre_x_m: np.ndarray) -> TyreShapes:
        """The shapes under the tyres at positions (batch, samples, tyres); the last answer is reused while the
        positions repeat (every road profile at one speed, every iteration of a window off the crossing plan)."""
        last = self._crossing
        if last is not None and last[0].shape == tyre_x_m.shape and np.array_equal(last[0], tyre_x_m):
            return last[1]
        shapes = self.path_shapes.along_tyres(tyre_x_m)
        self._crossing = (np.array(tyre_x_m, copy=True), shapes)
        return shapes


def modal_forces(shapes: TyreShapes, loads: np.ndarray) -> np.ndarray:
    """F_k = sum_l Phi_k(x_l) P_l (eq 6 for point loads) as (batch, modes, samples) from loads (batch, samples,
    tyres), summed tyre by tyre in a fixed order (no BLAS, whose vector paths depend on memory alignment), so
    that every process agrees bit for bit."""
    batch, modes = shapes.values[0].shape[:2]
    forces = np.zeros((batch, modes, shapes.sample_count))
    scratch = np.empty((batch, modes, max(stop - first for first, stop in shapes.ranges)))
    for tyre, ((first, stop), values) in enumerate(zip(shapes.ranges, shapes.values)):
        if stop > first:
            product = np.multiply(values, loads[:, None, first:stop, tyre], out=scratch[:, :, : stop - first])
            forces[:, :, first:stop] += product
    return forces


def _sum_over_modes(shapes: np.ndarray, coordinates: np.ndarray) -> np.ndarray:
    """sum_k shapes[:, k] * coordinates[:, k] over (batch, modes, n) -> (batch, n), with the modes added in
    order for every sample (einsum's elementwise loop; for a single sample einsum would reduce over the modes in
    its own order, so that case takes the product and sum), so that every process agrees bit for bit."""
    if shapes.shape[2] == 1:
        return (shapes * coordinates).sum(axis=1)
    return np.einsum("bmn,bmn->bn", shapes, coordinates)


def under_tyres(shapes: TyreShapes, displacement: np.ndarray, velocity: np.ndarray,
                tyre_speed_m_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """w(x_l, t) = sum_k Phi_k(x_l) T_k (eq 2) and its rate as the tyre sees it,
    sum_k [Phi_k T_k' + x_l' dPhi_k/dx T_k], as (batch, samples, tyres) each."""
    batch, samples = displacement.shape[0], shapes.sample_count
    tyres = len(shapes.ranges)
    deflection = np.zeros((batch, samples, tyres))
    rate = np.zeros((batch, samples, tyres))
    speed = np.asarray(tyre_speed_m_s, dtype=float)
    for tyre, ((first, stop), values, slopes) in enumerate(zip(shapes.ranges, shapes.values, shapes.slopes)):
        if stop <= first:
            continue
        position = displacement[:, :, first:stop]
        tyre_speed = speed.reshape(-1, 1) if speed.ndim <= 1 else speed[:, first:stop, tyre]
        deflection[:, first:stop, tyre] = _sum_over_modes(values, position)
        convective = _sum_over_modes(slopes, position)
        convective *= tyre_speed
        rate[:, first:stop, tyre] = _sum_over_modes(values, velocity[:, :, first:stop]) + convective
    return deflection, rate


class BridgeHalf:
    """The committed modal state of a batch of crossings; solves windows of the iteration.

    ``tyre_x_m`` (batch, samples, tyres), when the whole crossing's tyre positions are known in advance,
    tabulates the shapes under the tyres once; windows whose positions match are sliced from it. A
    ``background`` [T, T'] (samples, 2M) over the crossing's samples is the response the deck has besides the
    tyres' (its free vibration and other loads, e.g. :mod:`bridge_sim.ambient`): by superposition (the model is
    linear) the tyres see its deflection added to their own response's, which the half solves from rest."""

    def __init__(self, system: BridgeSystem, batch: int = 1, tyre_x_m: np.ndarray | None = None,
                 background: np.ndarray | None = None):
        self.system = system
        self.model = system.model
        self.batch = batch
        self.state = np.zeros((batch, 2 * system.model.mode_count))
        self.background = None if background is None else np.asarray(background, dtype=float).T[None]
        self._crossing_x = None if tyre_x_m is None else np.asarray(tyre_x_m, dtype=float)
        self._crossing_shapes = None if tyre_x_m is None else system.crossing_shapes(self._crossing_x)
        self._crossing_dense: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def mode_count(self) -> int:
        return self.model.mode_count

    def _on_crossing(self, tyre_x_m: np.ndarray, start: int | None) -> bool:
        """Whether a window's positions are the crossing's from sample ``start`` on."""
        crossing = self._crossing_x
        if crossing is None or start is None or start + tyre_x_m.shape[1] > crossing.shape[1]:
            return False
        window = crossing[:, start : start + tyre_x_m.shape[1]]
        return window.shape == tyre_x_m.shape and bool((window == tyre_x_m).all())

    def tyre_shapes(self, tyre_x_m: np.ndarray, start: int | None) -> TyreShapes:
        """The shapes under the tyres for a window starting at sample ``start`` of the crossing: sliced from the
        crossing's table when the positions match it, else evaluated (and reused while the positions repeat)."""
        if self._on_crossing(tyre_x_m, start):
            return self._crossing_shapes.window(start, start + tyre_x_m.shape[1])
        return self.system.crossing_shapes(tyre_x_m)

    def solve(self, tyre_x_m: np.ndarray, tyre_speed_m_s: np.ndarray, tyre_loads_n: np.ndarray,
              start: int | None = None, initial_state: np.ndarray | None = None) -> BridgeWindow:
        """Bridge response over a window whose first sample is the committed state (eqs 6–8), or
        ``initial_state`` [T, T'] (batch, 2M) if given.

        tyre_x_m, tyre_loads_n: (batch, samples, tyres); tyre_speed_m_s: the tyres' dx/dt, (batch,) or like
        tyre_x_m; start: the window's first sample in the crossing, if known.
        """
        tyre_x = np.asarray(tyre_x_m, dtype=float)
        state = self.state if initial_state is None else initial_state
        if tyre_x.shape[1] <= _SHORT_WINDOW_SAMPLES and self._on_crossing(tyre_x, start):
            return self._solve_short(start, tyre_x.shape[1], tyre_speed_m_s, tyre_loads_n, state)
        shapes = self.tyre_shapes(tyre_x, start)
        forces = modal_forces(shapes, tyre_loads_n)
        displacement, velocity = self.system.oscillators.propagate(state, forces)
        deflection, rate = under_tyres(shapes, *self._with_background(displacement, velocity, start),
                                       tyre_speed_m_s)
        return BridgeWindow(displacement, velocity, forces, deflection, rate)

    def _with_background(self, displacement: np.ndarray, velocity: np.ndarray,
                         start: int | None) -> tuple[np.ndarray, np.ndarray]:
        """T and T' (batch, modes, samples) of a window from sample ``start`` with the background added."""
        if self.background is None:
            return displacement, velocity
        if start is None:
            raise ValueError("a bridge half with a background solves windows at known samples (start)")
        count, stop = self.mode_count, start + displacement.shape[2]
        return (displacement + self.background[:, :count, start:stop],
                velocity + self.background[:, count:, start:stop])

    def _solve_short(self, start: int, samples: int, tyre_speed_m_s, tyre_loads_n, state) -> BridgeWindow:
        """The same sums as :func:`modal_forces` and :func:`under_tyres`, in the same order, over dense shapes:
        a step-by-step window costs a dozen array operations instead of a dozen per tyre."""
        if self._crossing_dense is None:
            self._crossing_dense = self._crossing_shapes.dense()
        values, slopes = (table[..., start : start + samples] for table in self._crossing_dense)
        loads = np.asarray(tyre_loads_n, dtype=float).transpose(0, 2, 1)[:, :, None, :]
        forces = (values * loads).sum(axis=1)
        displacement, velocity = self.system.oscillators.propagate(state, forces)
        seen_displacement, seen_velocity = self._with_background(displacement, velocity, start)
        position = seen_displacement[:, None]
        deflection = (values * position).sum(axis=2)
        convective = (slopes * position).sum(axis=2)
        speed = np.asarray(tyre_speed_m_s, dtype=float)
        convective *= speed.reshape(-1, 1, 1) if speed.ndim <= 1 else speed.transpose(0, 2, 1)
        rate = (values * seen_velocity[:, None]).sum(axis=2) + convective
        return BridgeWindow(displacement, velocity, forces, deflection.transpose(0, 2, 1), rate.transpose(0, 2, 1))

    def commit(self, window: BridgeWindow) -> None:
        self.state = window.final_state


def point_response(model, modal_states: np.ndarray, modal_forces: np.ndarray,
                   point_shapes: np.ndarray) -> PointResponse:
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
