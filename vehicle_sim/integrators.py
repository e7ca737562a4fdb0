"""Time integration of the vehicle's state equations x' = A x + B w under sampled contact input (§2.3).

The input w = [u, u'] (contact displacement and velocity of every tyre, eq 15) is given at the samples
t_k = k dt and taken as linear in between. Two integrators, both vectorised over a batch of runs:

* ``rk4`` — classical fourth-order Runge–Kutta, as in the paper;
* ``exact`` — the exact discrete-time solution for piecewise-linear input (first-order hold through the
  matrix exponential of the augmented system), with the recurrence run mode by mode by ``vbi_common.lti.lfilter``.

Both return states at every sample and the tyre loads P_l on the bridge (positive upwards, eq 8).
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from vbi_common.choices import INTEGRATION_METHOD
from vbi_common.lti import DiscreteLTI, Trajectory, apply_matrix, join_consecutive
from vehicle_sim.vehicle import LinearVehicle


class VehicleResponse:
    """States x_k = [q, q'] (batch, steps, 2n), tyre loads on the bridge P (batch, steps, Nt) and DOF
    accelerations q'' (batch, steps, n), at the input samples.

    The loads come first (the iteration of Figure 4 needs nothing else); states and accelerations are formed
    from the propagation when first asked for, i.e. once per committed window."""

    def __init__(self, integrator: VehicleIntegrator, trajectory: Trajectory, inputs: np.ndarray,
                 tyre_loads_n: np.ndarray):
        self._integrator = integrator
        self._trajectory = trajectory
        self._inputs = inputs
        self.tyre_loads_n = tyre_loads_n

    @cached_property
    def states(self) -> np.ndarray:
        return self._trajectory.states()

    @cached_property
    def accelerations(self) -> np.ndarray:
        return self._integrator.accelerations(self.states, self._inputs)

    @property
    def final_state(self) -> np.ndarray:
        return self._trajectory.final_state()


class JoinedResponse:
    """Consecutive responses, each starting at the last sample of the one before, as one response over all
    their samples (the shared samples once)."""

    def __init__(self, parts: list[VehicleResponse]):
        self._parts = parts
        self.tyre_loads_n = join_consecutive([part.tyre_loads_n for part in parts], axis=1)

    @cached_property
    def states(self) -> np.ndarray:
        return join_consecutive([part.states for part in self._parts], axis=1)

    @cached_property
    def accelerations(self) -> np.ndarray:
        return join_consecutive([part.accelerations for part in self._parts], axis=1)

    @property
    def final_state(self) -> np.ndarray:
        return self._parts[-1].final_state


def join_responses(parts: list[VehicleResponse]) -> VehicleResponse | JoinedResponse:
    """The responses of consecutive parts of a window as one (a single part as it is)."""
    return parts[0] if len(parts) == 1 else JoinedResponse(parts)


def _as_batch(array: np.ndarray) -> np.ndarray:
    array = np.asarray(array, dtype=float)
    if array.ndim == 2:
        return array[None]
    if array.ndim != 3:
        raise ValueError("contact input must have shape (steps, tyres) or (batch, steps, tyres)")
    return array


class VehicleIntegrator:
    """Integrates one vehicle at a fixed time step; the discretisation is computed once and reused."""

    def __init__(self, vehicle: LinearVehicle, time_step_s: float, method: str = INTEGRATION_METHOD.default):
        if method not in INTEGRATION_METHOD.choices:
            raise ValueError(f"method must be one of {INTEGRATION_METHOD.choices}, got {method!r}")
        if not (time_step_s > 0 and np.isfinite(time_step_s)):
            raise ValueError(f"time step must be positive and finite, got {time_step_s}")
        self.vehicle = vehicle
        self.time_step_s = time_step_s
        self.method = method
        self.a, self.b = vehicle.state_matrices()
        self.c, self.d = vehicle.contact_force_matrices()
        n = vehicle.dof_count
        # q'' = [A_q, B_q] [x; w] (the acceleration rows of the state equations).
        self.acceleration_map = np.hstack([self.a[n:], self.b[n:]])
        self._discrete = DiscreteLTI(self.a, self.b, time_step_s) if method == "exact" else None

    def initial_state(self, batch: int = 1) -> np.ndarray:
        """Static equilibrium on a level road: zero state (q is measured from it)."""
        return np.zeros((batch, self.vehicle.state_size))

    def equilibrium_state(self, contact_displacement_m, contact_velocity_m_s) -> np.ndarray:
        """The state (batch, 2n) with x' = A x + B w = 0 under the contact input w = [u, u'] (batch, tyres each):
        q from :meth:`LinearVehicle.static_dofs`, q' = 0; the zero state of :meth:`initial_state` where w = 0."""
        dofs = self.vehicle.static_dofs(contact_displacement_m, contact_velocity_m_s)
        return np.concatenate([dofs, np.zeros_like(dofs)], axis=1)

    def simulate(self, contact_displacement_m, contact_velocity_m_s, initial_state=None) -> VehicleResponse:
        """Integrate from ``initial_state`` (batch, 2n) at the first sample over all samples of the input."""
        displacement = _as_batch(contact_displacement_m)
        velocity = _as_batch(contact_velocity_m_s)
        if displacement.shape != velocity.shape or displacement.shape[2] != self.vehicle.tyre_count:
            raise ValueError(
                f"contact displacement and velocity must both have {self.vehicle.tyre_count} tyre columns "
                f"and equal shapes, got {displacement.shape} and {velocity.shape}"
            )
        batch = displacement.shape[0]
        inputs = np.concatenate([displacement, velocity], axis=2)
        state = (
            self.initial_state(batch) if initial_state is None else np.asarray(initial_state, float).reshape(batch, -1)
        )
        if self.method == "rk4" and self.vehicle.state_size:
            trajectory = Trajectory(states=self._rk4(state, inputs))
        elif self.vehicle.state_size:
            trajectory = self._discrete.trajectory(state, inputs)
        else:
            trajectory = Trajectory(states=np.zeros(inputs.shape[:2] + (0,)))
        return self.response(trajectory, inputs)

    def response(self, trajectory: Trajectory, inputs: np.ndarray) -> VehicleResponse:
        """Tyre loads P = -(N_static + C x + D w) for the trajectory x and inputs w = [u, u']."""
        loads = trajectory.outputs(self.c) + apply_matrix(inputs, self.d)
        loads += self.vehicle.static_tyre_loads_n
        np.negative(loads, out=loads)
        return VehicleResponse(self, trajectory, inputs, loads)

    def accelerations(self, states: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """q'' = [A_q, B_q] [x; w] for states x and inputs w = [u, u'] (batch, steps, ...)."""
        return apply_matrix(np.concatenate([states, inputs], axis=2), self.acceleration_map)

    def _rk4(self, state: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        dt = self.time_step_s
        a_t = self.a.T
        forcing = apply_matrix(inputs, self.b)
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
