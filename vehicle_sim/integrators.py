"""Time integration of the vehicle's state equations x' = A x + B w under sampled contact input (§2.3).

The input w = [u, u'] (contact displacement and velocity of every tyre, eq 15) is given at the samples
t_k = k dt and taken as linear in between. Two integrators, both vectorised over a batch of runs:

* ``rk4`` — classical fourth-order Runge–Kutta, as in the paper;
* ``exact`` — the exact discrete-time solution for piecewise-linear input (first-order hold through the
  matrix exponential of the augmented system), with the recurrence run mode by mode by ``scipy.signal.lfilter``.

Both return states at every sample and the tyre loads P_l on the bridge (positive upwards, eq 8).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.signal

from vehicle_sim.vehicle import LinearVehicle

METHODS = ("exact", "rk4")
_MAX_EIGENVECTOR_CONDITION = 1e8
_CHUNK_ELEMENTS = 1 << 20  # runs are integrated in chunks of about this many state values (cache-sized)


@dataclass(frozen=True)
class VehicleResponse:
    """States x_k = [q, q'] (batch, steps, 2n), tyre loads on the bridge P (batch, steps, Nt) and DOF
    accelerations q'' (batch, steps, n), at the input samples."""

    states: np.ndarray
    tyre_loads_n: np.ndarray
    accelerations: np.ndarray

    @property
    def final_state(self) -> np.ndarray:
        return self.states[:, -1, :]


def _apply(array: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """array @ matrix.T over the last axis, as one BLAS product (batched 3-D matmul is far slower)."""
    flat = np.ascontiguousarray(array).reshape(int(np.prod(array.shape[:-1])), array.shape[-1])
    return (flat @ matrix.T).reshape(array.shape[:-1] + (matrix.shape[0],))


def _as_batch(array: np.ndarray) -> tuple[np.ndarray, bool]:
    array = np.asarray(array, dtype=float)
    if array.ndim == 2:
        return array[None], True
    if array.ndim != 3:
        raise ValueError("contact input must have shape (steps, tyres) or (batch, steps, tyres)")
    return array, False


class VehicleIntegrator:
    """Integrates one vehicle at a fixed time step; the discretisation is computed once and reused."""

    def __init__(self, vehicle: LinearVehicle, time_step_s: float, method: str = "exact"):
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        if not (time_step_s > 0 and np.isfinite(time_step_s)):
            raise ValueError(f"time step must be positive and finite, got {time_step_s}")
        self.vehicle = vehicle
        self.time_step_s = time_step_s
        self.method = method
        self.a, self.b = vehicle.state_matrices()
        self.c, self.d = vehicle.contact_force_matrices()
        if method == "exact" and vehicle.state_size:
            self._discretise()

    def _discretise(self) -> None:
        """Phi, Gamma_0, Gamma_1 with x_{k+1} = Phi x_k + Gamma_0 w_k + Gamma_1 (w_{k+1} - w_k) / dt."""
        n, m = self.a.shape[0], self.b.shape[1]
        augmented = np.zeros((n + 2 * m, n + 2 * m))
        augmented[:n, :n] = self.a
        augmented[:n, n : n + m] = self.b
        augmented[n : n + m, n + m :] = np.eye(m)
        exponential = scipy.linalg.expm(augmented * self.time_step_s)
        self.transition = exponential[:n, :n]
        self.input_gain = exponential[:n, n : n + m]
        self.ramp_gain = exponential[:n, n + m :]
        eigenvalues, vectors = np.linalg.eig(self.transition)
        self._modal = None
        if np.linalg.cond(vectors) < _MAX_EIGENVECTOR_CONDITION:
            # Of each complex-conjugate pair keep one mode and double its real part; keep real modes once.
            keep = eigenvalues.imag >= 0
            real = np.abs(eigenvalues.imag) <= 1e-12 * np.abs(eigenvalues)
            if np.count_nonzero(keep & ~real) == np.count_nonzero(~keep) and np.all(keep | ~real):
                weights = np.where(real[keep], 1.0, 2.0)
                inverse = np.linalg.inv(vectors)
                self._modal = (eigenvalues[keep], vectors[:, keep] * weights, inverse[keep])

    def initial_state(self, batch: int = 1) -> np.ndarray:
        """Static equilibrium on a level road: zero state (q is measured from it)."""
        return np.zeros((batch, self.vehicle.state_size))

    def simulate(self, contact_displacement_m, contact_velocity_m_s, initial_state=None) -> VehicleResponse:
        """Integrate from ``initial_state`` (batch, 2n) at the first sample over all samples of the input."""
        displacement, single = _as_batch(contact_displacement_m)
        velocity, _ = _as_batch(contact_velocity_m_s)
        if displacement.shape != velocity.shape or displacement.shape[2] != self.vehicle.tyre_count:
            raise ValueError(
                f"contact displacement and velocity must both have {self.vehicle.tyre_count} tyre columns "
                f"and equal shapes, got {displacement.shape} and {velocity.shape}"
            )
        batch, steps, _ = displacement.shape
        inputs = np.concatenate([displacement, velocity], axis=2)
        state = self.initial_state(batch) if initial_state is None else np.asarray(initial_state, float).reshape(batch, -1)
        if self.vehicle.state_size == 0:
            states = np.zeros((batch, steps, 0))
        elif self.method == "rk4":
            states = self._rk4(state, inputs)
        else:
            chunk = max(1, _CHUNK_ELEMENTS // (steps * self.vehicle.state_size))
            states = np.concatenate(
                [self._exact(state[i : i + chunk], inputs[i : i + chunk]) for i in range(0, batch, chunk)], axis=0
            )
        dynamic = _apply(states, self.c) + _apply(inputs, self.d)
        loads = -(self.vehicle.static_tyre_loads_n + dynamic)
        n = self.vehicle.dof_count
        accelerations = _apply(states, self.a[n:]) + _apply(inputs, self.b[n:])
        response = VehicleResponse(states, loads, accelerations)
        if single:
            return VehicleResponse(states[0:1], loads[0:1], accelerations[0:1])
        return response

    def _rk4(self, state: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        dt = self.time_step_s
        a_t = self.a.T
        forcing = _apply(inputs, self.b)
        states = np.empty((state.shape[0], inputs.shape[1], state.shape[1]))
        states[:, 0] = state
        for k in range(inputs.shape[1] - 1):
            start, end = forcing[:, k], forcing[:, k + 1]
            middle = 0.5 * (start + end)
            k1 = state @ a_t + start
            k2 = (state + 0.5 * dt * k1) @ a_t + middle
            k3 = (state + 0.5 * dt * k2) @ a_t + middle
            k4 = (state + dt * k3) @ a_t + end
            state = state + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            states[:, k + 1] = state
        return states

    def _exact(self, state: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        slopes = np.diff(inputs, axis=1) / self.time_step_s
        forcing = _apply(inputs[:, :-1], self.input_gain) + _apply(slopes, self.ramp_gain)
        batch, steps = inputs.shape[0], inputs.shape[1]
        if self._modal is None:
            states = np.empty((batch, steps, state.shape[1]))
            states[:, 0] = state
            transition_t = self.transition.T
            for k in range(steps - 1):
                state = state @ transition_t + forcing[:, k]
                states[:, k + 1] = state
            return states
        eigenvalues, vectors, inverse = self._modal
        modal_forcing = np.moveaxis(_apply(forcing, inverse), 2, 0).copy()
        modal_initial = _apply(state, inverse)
        modal = np.empty((eigenvalues.size, batch, steps), dtype=complex)
        modal[:, :, 0] = modal_initial.T
        if steps > 1:
            for index, eigenvalue in enumerate(eigenvalues):
                modal[index, :, 1:], _ = scipy.signal.lfilter(
                    [1.0], [1.0, -eigenvalue], modal_forcing[index], axis=1,
                    zi=(eigenvalue * modal_initial[:, index])[:, None],
                )
        return _apply(np.moveaxis(modal, 0, 2), vectors).real
