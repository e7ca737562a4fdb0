"""Exact discrete-time propagation of a linear system x' = A x + B w under piecewise-linear input.

Shared by the vehicle (14 state equations, §2.3) and the bridge (the modal equations 6, whose exact solution
for piecewise-linear loads is the convolution of eq 8 with the impulse responses of eq 7, evaluated exactly to
the time step). With w linear between samples, x_{k+1} = Phi x_k + G0 w_k + G1 (w_{k+1} - w_k) / dt, where
Phi, G0 and G1 come from the matrix exponential of the augmented system (first-order hold).

Long runs are propagated mode by mode with :func:`lfilter` (each complex-conjugate pair once); short windows
(step-by-step coupling) by the direct recurrence, which has less overhead.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import math
import sys
from functools import cache
from pathlib import Path

import numpy as np
import scipy.linalg

_MAX_EIGENVECTOR_CONDITION = 1e8
_CHUNK_ELEMENTS = 1 << 24
_DIRECT_RECURRENCE_MAX_STEPS = 64


@cache
def scipy_extension(name: str):
    """The C extension module ``name`` (e.g. scipy.signal._sigtools) loaded by file, without importing its
    package, whose import costs far more than a crossing (bench/README.md); None if it is not there."""
    if name in sys.modules:
        return sys.modules[name]
    package, _, leaf = name.rpartition(".")
    scipy_dir = Path(importlib.util.find_spec("scipy").submodule_search_locations[0])
    for path in scipy_dir.joinpath(*package.split(".")[1:]).glob(f"{leaf}.*"):
        loader = importlib.machinery.ExtensionFileLoader(name, str(path))
        module = importlib.util.module_from_spec(importlib.util.spec_from_loader(name, loader))
        loader.exec_module(module)
        sys.modules.pop(name, None)  # not an import: the package, if imported later, loads it as its own
        return module
    return None


def lfilter(b: np.ndarray, a: np.ndarray, x: np.ndarray, zi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``scipy.signal.lfilter(b, a, x, axis=-1, zi=zi)`` for a denominator of two or more taps: the C filter it
    calls, so the same numbers."""
    b, a, x, zi = np.atleast_1d(b), np.atleast_1d(a), np.asarray(x), np.asarray(zi)
    sigtools = scipy_extension("scipy.signal._sigtools")
    if sigtools is None:
        from scipy.signal import lfilter as public

        return public(b, a, x, axis=-1, zi=zi)
    return sigtools._linear_filter(b, a, x, -1, zi)


def apply_matrix(array: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """array @ matrix.T over the last axis, as one BLAS product (a stacked 3-D matmul is far slower)."""
    rows = math.prod(array.shape[:-1])
    flat = np.ascontiguousarray(array).reshape(rows, array.shape[-1])
    return (flat @ matrix.T).reshape(array.shape[:-1] + (matrix.shape[0],))


def join_consecutive(arrays: list[np.ndarray], axis: int) -> np.ndarray:
    """Series of consecutive propagations, each starting at the last sample of the one before, joined along the
    sample ``axis`` with the shared samples once (a single one as it is)."""
    if len(arrays) == 1:
        return arrays[0]
    tail = (slice(None),) * axis + (slice(1, None),)
    return np.concatenate([arrays[0], *(array[tail] for array in arrays[1:])], axis=axis)


class Trajectory:
    """The states of a propagation at every sample, as computed: the states themselves (short runs), or the
    complex modal coordinates z (batch, modes, steps) with x = Re(V z) (long runs). States, or outputs y = M x,
    are formed from z on demand, so a caller that needs only a few outputs never forms the states."""

    def __init__(self, states: np.ndarray | None = None, modal: np.ndarray | None = None,
                 output: np.ndarray | None = None):
        self._states, self._modal, self._output = states, modal, output

    def states(self) -> np.ndarray:
        """x (batch, steps, n)."""
        if self._states is None:
            self._states = np.ascontiguousarray(np.matmul(self._output, self._modal).real.transpose(0, 2, 1))
        return self._states

    def outputs(self, matrix: np.ndarray) -> np.ndarray:
        """x @ matrix^T (batch, steps, p)."""
        if self._states is not None:
            return apply_matrix(self._states, matrix)
        return np.matmul(matrix @ self._output, self._modal).real.transpose(0, 2, 1)

    def final_state(self) -> np.ndarray:
        """x at the last sample (batch, n)."""
        if self._states is not None:
            return self._states[:, -1]
        return (self._modal[:, :, -1] @ self._output.T).real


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
        """Eigenvalues a_i of the transition (one of each conjugate pair), the output map V (states = Re V z),
        the projection of a state on z, and the real gains [Re G0; Im G0; Re G1; Im G1] of w_k and w_{k+1}."""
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
        gains = np.vstack([start_gain.real, start_gain.imag, end_gain.real, end_gain.imag])
        return eigenvalues[keep], vectors[:, keep] * weights, inverse, gains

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
        return self.trajectory(initial_state, inputs).states()

    def trajectory(self, initial_state: np.ndarray, inputs: np.ndarray) -> Trajectory:
        """The propagation from initial_state (batch, n) at sample 0 under inputs (batch, steps, m): mode by
        mode with :func:`lfilter` for long runs, by the direct recurrence for short ones."""
        batch, steps = inputs.shape[0], inputs.shape[1]
        if self.state_size == 0:
            return Trajectory(states=np.zeros((batch, steps, 0)))
        if steps <= _DIRECT_RECURRENCE_MAX_STEPS or self._modal is None:
            return Trajectory(states=self._recurrence(initial_state, self.forcing(inputs)))
        eigenvalues, output = self._modal[:2]
        chunk = max(1, _CHUNK_ELEMENTS // (steps * eigenvalues.size))
        modal = np.empty((batch, eigenvalues.size, steps), dtype=complex)
        for i in range(0, batch, chunk):
            modal[i : i + chunk] = self._modal_filter(initial_state[i : i + chunk], inputs[i : i + chunk])
        return Trajectory(modal=modal, output=output)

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
        """z (batch, modes, steps): z_{k+1} = a z_k + G0 w_k + G1 w_{k+1}, each mode's series contiguous."""
        eigenvalues, _, inverse, gains = self._modal
        count = eigenvalues.size
        batch, steps = inputs.shape[0], inputs.shape[1]
        parts = np.matmul(gains, inputs.transpose(0, 2, 1))  # (batch, 4 modes, steps)
        forcing = np.empty((batch, count, steps - 1), dtype=complex)
        np.add(parts[:, :count, :-1], parts[:, 2 * count : 3 * count, 1:], out=forcing.real)
        np.add(parts[:, count : 2 * count, :-1], parts[:, 3 * count :, 1:], out=forcing.imag)
        modal = np.empty((batch, count, steps), dtype=complex)
        modal[:, :, 0] = state @ inverse.T
        for index, eigenvalue in enumerate(eigenvalues):
            modal[:, index, 1:], _ = lfilter([1.0], [1.0, -eigenvalue], forcing[:, index],
                                             zi=eigenvalue * modal[:, index, :1])
        return modal
