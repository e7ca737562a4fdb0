"""A vehicle's side of the lockstep protocol (:mod:`vbi.protocol`, Figure 4): the state machine that answers each
deflection under the vehicle's tyres with its tyre loads and commits its response when the bridge does."""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from vbi.protocol import Commit, Deflection, Finish, Hello, Loads, Message, new_samples
from vehicle_sim.crossing import VehicleHalf
from vehicle_sim.integrators import JoinedResponse, VehicleResponse, join_responses


class VehicleCommit:
    """What a vehicle's commit of a window made final (:func:`vbi.protocol.new_samples`): each sample of the
    crossing once. The states and q'' are formed when first asked for.

    Parameters
    ----------
    window, start, stop : int
        The window committed, its first and last sample.
    response : VehicleResponse or JoinedResponse
        The vehicle half's response over the window (a batch of this one event).
    deflection_m, deflection_rate_m_s : numpy.ndarray
        The converged deflection and its rate under the tyres over the window, (stop - start + 1, tyres).
    half : vehicle_sim.crossing.VehicleHalf
        The vehicle half (its road under the tyres).

    Attributes
    ----------
    samples : numpy.ndarray
        The new samples' indices.
    tyre_loads_n : numpy.ndarray
        P at them (positive upwards, eq 8), (samples, tyres).
    deflection_m, deflection_rate_m_s : numpy.ndarray
        w and its rate under the tyres at them, (samples, tyres).
    """

    def __init__(self, window: int, start: int, stop: int, response: VehicleResponse | JoinedResponse,
                 deflection_m: np.ndarray, deflection_rate_m_s: np.ndarray, half: VehicleHalf):
        self.samples, first = new_samples(window, start, stop)
        self.window = window
        self.tyre_loads_n = response.tyre_loads_n[0, first:]
        self.deflection_m, self.deflection_rate_m_s = deflection_m[first:], deflection_rate_m_s[first:]
        self._response, self._first, self._half = response, first, half

    @cached_property
    def states(self) -> np.ndarray:
        """[q, q'] (samples, 2n)."""
        return self._response.states[0, self._first :]

    @cached_property
    def accelerations(self) -> np.ndarray:
        """q'' (samples, n)."""
        return self._response.accelerations[0, self._first :]

    @property
    def contact_displacement_m(self) -> np.ndarray:
        """u = w + r under each tyre (samples, tyres), eq 15."""
        return self.deflection_m + self._half.road_elevation_m[0, self.samples]

    @property
    def contact_velocity_m_s(self) -> np.ndarray:
        """u' = dw/dt + (dx/dt) dr/dx under each tyre (samples, tyres)."""
        return self.deflection_rate_m_s + self._half.road_rate_m_s[0, self.samples]


@dataclass
class VehicleHistory:
    """What a vehicle client holds after the crossing (samples, ...): committed loads, the deflection and rate
    under its tyres, its states."""

    tyre_loads_n: np.ndarray
    deflection_m: np.ndarray
    deflection_rate_m_s: np.ndarray
    vehicle_states: np.ndarray

    def add(self, commit: VehicleCommit) -> None:
        """Keep a commit's samples."""
        rows = commit.samples
        self.tyre_loads_n[rows] = commit.tyre_loads_n
        self.deflection_m[rows] = commit.deflection_m
        self.deflection_rate_m_s[rows] = commit.deflection_rate_m_s
        self.vehicle_states[rows] = commit.states


class VehicleClient:
    """One vehicle's side: answers each deflection with its tyre loads, commits when told.

    Parameters
    ----------
    run_id, name, scenario_hash : str
        The run, the vehicle's name in the traffic and the hash of the scenario it loaded.
    half : vehicle_sim.crossing.VehicleHalf
        The vehicle on its road (:meth:`vbi.coupling.TrafficModel.vehicle_half`).
    tyre_names : list of str
        Its tyres, in the order of the arrays.
    tyre_x_m : numpy.ndarray
        Its own kinematics: every tyre's position at every sample, (samples, tyres).
    tyre_speed_m_s : numpy.ndarray
        Every tyre's dx/dt, (tyres,).
    keep_history : bool
        Keep the committed samples in :attr:`history` (a :class:`VehicleHistory`).
    on_commit : callable, optional
        Handed each commit's new samples, a :class:`VehicleCommit`.
    """

    def __init__(self, run_id: str, name: str, scenario_hash: str, half: VehicleHalf, tyre_names: list[str],
                 tyre_x_m: np.ndarray, tyre_speed_m_s: np.ndarray, keep_history: bool = True,
                 on_commit: Callable[[VehicleCommit], None] | None = None):
        self.run_id, self.name, self.scenario_hash = run_id, name, scenario_hash
        self.half = half
        self.tyre_names = list(tyre_names)
        self.tyre_x_m = np.asarray(tyre_x_m, dtype=float)
        self.tyre_speed_m_s = np.broadcast_to(np.asarray(tyre_speed_m_s, dtype=float), tyre_x_m.shape[1:]).copy()
        self.on_commit = on_commit
        self.state = "joining"
        self.dropped: Counter = Counter()
        samples, tyres = tyre_x_m.shape
        self.initial_loads_n = self._solve(0, np.zeros((1, tyres)), np.zeros((1, tyres))).tyre_loads_n[0, 0].copy()
        self.history = VehicleHistory(
            np.zeros((samples, tyres)), np.zeros((samples, tyres)), np.zeros((samples, tyres)),
            np.zeros((samples, half.integrator.vehicle.state_size))) if keep_history else None
        if self.history is not None:
            self.history.tyre_loads_n[0] = self.initial_loads_n
        self.windows_committed = 0  # also the window awaited
        self._window_start = 0  # the current window's first sample
        self._answered: dict[int, list[tuple[int, int, VehicleResponse]]] = {}  # iteration -> (start, stop, part)

    def hello(self) -> Hello:
        """This vehicle's hello, with its tyre loads at sample 0."""
        return Hello(self.run_id, self.name, self.scenario_hash, tuple(self.tyre_names), self.initial_loads_n)

    def handle(self, message: Message) -> list[Message]:
        """Handle one message from the bridge; one not for this run and vehicle, or not the awaited one, is dropped
        (counted by reason in :attr:`dropped`).

        Parameters
        ----------
        message : Message
            A deflection, commit or finish.

        Returns
        -------
        list of Message
            The answer to a deflection (its :class:`Loads`); nothing else is answered.
        """
        if message.run_id != self.run_id:
            self.dropped["other_run"] += 1
            return []
        if message.vehicle != self.name:
            self.dropped["other_vehicle"] += 1
            return []
        if isinstance(message, Deflection):
            return self._on_deflection(message)
        if isinstance(message, Commit):
            self._on_commit(message)
        elif isinstance(message, Finish):
            self._on_finish(message)
        else:
            self.dropped["unexpected_message"] += 1
        return []

    def _solve(self, start: int, deflection_m: np.ndarray, deflection_rate_m_s: np.ndarray,
               initial_state: np.ndarray | None = None) -> VehicleResponse:
        """The vehicle half's response (it solves a batch: of this event) from sample ``start``."""
        return self.half.solve(start, deflection_m[None], deflection_rate_m_s[None], initial_state=initial_state)

    def _on_deflection(self, message: Deflection) -> list[Message]:
        """Integrate the part of the window the deflection covers: from the committed state for an iteration's
        first part, from the end of the part before otherwise."""
        window, iteration, start = message.window, message.iteration, message.start
        if window < self.windows_committed or self.state == "finished":
            self.dropped["duplicate"] += 1  # of a committed window: on one topic, in order, nothing comes late
            return []
        if window > self.windows_committed:
            self.dropped["unexpected_window_or_iteration"] += 1
            return []
        parts = self._answered.get(iteration)
        latest = max(self._answered, default=-1)
        if (parts is None and iteration <= latest) or (parts is not None and start < parts[-1][1]):
            self.dropped["duplicate"] += 1
            return []
        if (parts is None and (iteration != latest + 1 or start != self._window_start)) or \
                (parts is not None and start != parts[-1][1]):
            self.dropped["unexpected_window_or_iteration"] += 1
            return []
        deflection = np.asarray(message.deflection_m, dtype=float)
        rate = np.asarray(message.deflection_rate_m_s, dtype=float)
        samples, tyres = self.tyre_x_m.shape
        if deflection.ndim != 2 or deflection.shape != rate.shape or deflection.shape[1] != tyres or \
                deflection.shape[0] < 1 or start + deflection.shape[0] > samples:
            self.dropped["wrong_size"] += 1
            return []
        if not (np.isfinite(deflection).all() and np.isfinite(rate).all()):
            self.dropped["not_finite"] += 1
            return []
        self.state = "running"
        response = self._solve(start, deflection, rate, initial_state=parts[-1][2].final_state if parts else None)
        stop = start + deflection.shape[0] - 1
        self._answered = {kept: value for kept, value in self._answered.items() if kept >= iteration - 1}
        self._answered.setdefault(iteration, []).append((start, stop, response))
        tyre_x = self.tyre_x_m[start : stop + 1]
        speeds = np.broadcast_to(self.tyre_speed_m_s, tyre_x.shape)
        return [Loads(self.run_id, self.name, window, iteration, start, tyre_x, speeds, response.tyre_loads_n[0])]

    def _on_commit(self, message: Commit) -> None:
        """Commit the response that answered the iteration before the converged one (its parts joined)."""
        parts = self._answered.get(message.iteration - 1)
        if message.window < self.windows_committed or self.state == "finished":
            self.dropped["duplicate"] += 1
            return
        if message.window != self.windows_committed or not parts or parts[0][0] != message.start or \
                parts[-1][1] != message.stop:
            self.dropped["unexpected_window_or_iteration"] += 1
            return
        start, stop = message.start, message.stop
        deflection = np.asarray(message.deflection_m, dtype=float)
        rate = np.asarray(message.deflection_rate_m_s, dtype=float)
        if deflection.shape != (stop - start + 1, self.tyre_x_m.shape[1]) or rate.shape != deflection.shape:
            self.dropped["wrong_size"] += 1
            return
        response = join_responses([part for _, _, part in parts])
        self.half.commit(response)
        commit = VehicleCommit(message.window, start, stop, response, deflection, rate, self.half)
        if self.history is not None:
            self.history.add(commit)
        if self.on_commit is not None:
            self.on_commit(commit)
        self.windows_committed += 1
        self._window_start, self._answered = stop, {}

    def _on_finish(self, message: Finish) -> None:
        if self.state == "finished":
            self.dropped["duplicate"] += 1
            return
        if message.windows != self.windows_committed:
            self.dropped["unexpected_window_or_iteration"] += 1
            return
        self.state = "finished"

    def accelerations(self) -> np.ndarray:
        """q'' at every committed sample, once, from the committed states and contact inputs.

        Returns
        -------
        numpy.ndarray
            (samples, n), from :attr:`history` (``keep_history``).
        """
        history = self.history
        return self.half.accelerations(history.vehicle_states[None], history.deflection_m[None],
                                       history.deflection_rate_m_s[None])[0]
