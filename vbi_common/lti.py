"""Exact discrete-time propagation of a linear system x' = A x + B w under piecewise-linear input.

Shared by the vehicle (14 state equations, §2.3) and the bridge (the modal equations 6, whose exact solution
for piecewise-linear loads is the convolution of eq 8 with the impulse responses of eq 7, evaluated exactly to
the time step). With w linear between samples, x_{k+1} = Phi x_k + G0 w_k + G1 (w_{k+1} - w_k) / dt, where
Phi, G0 and G1 come from the matrix exponential of the augmented system (first-order hold).

Long runs are propagated mode by mode with ``scipy.signal.lfilter`` (each complex-conjugate pair once);
short windows (step-by-step coupling) by the direct recurrence, which has less overhead.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg
import scipy.signal

_MAX_EIGENVECTOR_CONDITION = 1e8
_CHUNK_ELEMENTS = 1 << 24
_DIRECT_RECURRENCE_MAX_STEPS = 64


def apply_matrix(array: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """array @ matrix.T over the last axis, as one BLAS product (a stacked 3-D matmul is far slower)."""
    rows = math.prod(array.shape[:-1])
    flat = np.ascontiguousarray(array).reshape(rows, array.shape[-1])
    return (flat @ matrix.T).reshape(array.shape[:-1] + (matrix.shape[0],))


class DiscreteLTI:
    """First-order-hold discretisation of (A, B) at a fixed step, reused for every propagation."""

    def __init__(self, a: np.ndarray, b: np.ndarray, time_step_s: float):
        self.a = np.asarray(a, dtype=float)
        self.b = np.asarray(b, dtype=float)
        self.time_step_s = float(time_step_s)
        n, m = self.b.shape
        augmented = np.zeros((n + 2 * m, n + 2 * m))
        augmented[:n, :n] = self.a
        augmented[:n, n : n + m] = self.b
        augmented[n : n + m, n + m :] = np.eye(m)
        exponential = scipy.linalg.expm(augmented * self.time_step_s)
        self.transition = exponential[:n, :n]
        self.input_gain = exponential[:n, n : n + m]
        self.ramp_gain = exponential[:n, n + m :] / self.time_step_s
        self._hold_gains = np.vstack([self.input_gain - self.ramp_gain, self.ramp_gain])
        self._modal = self._modal_form()

    def _modal_form(self):
        if self.transition.size == 0:
            return None
        eigenvalues, vectors = np.linalg.eig(self.transition)
        if not np.all(np.isfinite(eigenvalues)) or np.linalg.cond(vectors) > _MAX_EIGENVECTOR_CONDITION:
            return None
        keep = eigenvalues.imag >= 0
        real = np.abs(eigenvalues.imag) <= 1e-12 * np.abs(eigenvalues)
        if np.count_nonzero(keep & ~real) != np.count_nonzero(~keep):
            return None
        weights = np.where(real[keep], 1.0, 2.0)
        inverse = np.linalg.inv(vectors)[keep]
        start_gain = inverse @ (self.input_gain - self.ramp_gain)
        end_gain = inverse @ self.ramp_gain
        # Real forms with Re and Im interleaved, so that a product's float columns are the complex array itself:
        # rows (Re g_0, Im g_0, Re g_1, ...), and x = Re(V y) = sum_i Re V_i Re y_i - Im V_i Im y_i.
        interleave = lambda matrix: np.stack([matrix.real, matrix.imag], axis=1).reshape(-1, matrix.shape[1])  # noqa: E731
        output = vectors[:, keep] * weights
        output = np.stack([output.real, -output.imag], axis=2).reshape(output.shape[0], -1)
        forcing = np.vstack([interleave(start_gain), interleave(end_gain)])
        return eigenvalues[keep], output, interleave(inverse), forcing

    @property
    def state_size(self) -> int:
        return self.a.shape[0]

    def forcing(self, inputs: np.ndarray) -> np.ndarray:
        """f_k = G0 w_k + G1 (w_{k+1} - w_k) for every step of inputs (batch, steps, m)."""
        n = self.state_size
        gains = apply_matrix(inputs, self._hold_gains)
        return gains[:, :-1, :n] + gains[:, 1:, n:]

    def propagate(self, initial_state: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """States at every input sample (batch, steps, n), starting from initial_state (batch, n) at sample 0."""
        coordinates, to_states = self.propagate_coordinates(initial_state, inputs)
        return coordinates if to_states is None else apply_matrix(coordinates, to_states)

    @property
    def modal_output(self) -> np.ndarray | None:
        """The map from modal coordinates (Re and Im interleaved) to states, if the modal form exists."""
        return None if self._modal is None else self._modal[1]

    def propagate_coordinates(self, initial_state: np.ndarray, inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Coordinates c (batch, steps, r) and the map with states = c @ to_states^T: the modal coordinates
        for long runs (map :attr:`modal_output`), the states themselves for short ones (map None)."""
        batch, steps = inputs.shape[0], inputs.shape[1]
        if self.state_size == 0:
            return np.zeros((batch, steps, 0)), None
        if steps <= _DIRECT_RECURRENCE_MAX_STEPS or self._modal is None:
            return self._recurrence(initial_state, self.forcing(inputs)), None
        to_states = self._modal[1]
        chunk = max(1, _CHUNK_ELEMENTS // (steps * to_states.shape[1]))
        coordinates = np.empty((batch, steps, to_states.shape[1]))
        for i in range(0, batch, chunk):
            coordinates[i : i + chunk] = self._modal_filter(initial_state[i : i + chunk], inputs[i : i + chunk])
        return coordinates, to_states

    def _recurrence(self, state: np.ndarray, forcing: np.ndarray) -> np.ndarray:
        batch, steps = forcing.shape[0], forcing.shape[1] + 1
        states = np.empty((batch, steps, self.state_size))
        states[:, 0] = state
        transition_t = self.transition.T
        for k in range(steps - 1):
            state = state @ transition_t + forcing[:, k]
            states[:, k + 1] = state
        return states

    def _modal_filter(self, state: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        eigenvalues, output, inverse, forcing_gains = self._modal
        count = eigenvalues.size
        batch, steps = inputs.shape[0], inputs.shape[1]
        gains = apply_matrix(inputs, forcing_gains)  # G0 w_k and G1 w_k of every sample, in modal coordinates
        modal_forcing = (gains[:, :-1, : 2 * count] + gains[:, 1:, 2 * count :]).view(complex)
        modal_forcing = np.ascontiguousarray(modal_forcing.transpose(0, 2, 1))  # each mode's series contiguous
        modal_initial = apply_matrix(state, inverse).view(complex)
        modal = np.empty((batch, count, steps), dtype=complex)
        modal[:, :, 0] = modal_initial
        for index, eigenvalue in enumerate(eigenvalues):
            modal[:, index, 1:], _ = scipy.signal.lfilter(
                [1.0], [1.0, -eigenvalue], modal_forcing[:, index], axis=-1,
                zi=(eigenvalue * modal_initial[:, index])[:, None],
            )
        return np.ascontiguousarray(modal.transpose(0, 2, 1)).view(float)
