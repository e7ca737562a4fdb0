"""The bridge's side of the lockstep protocol (:mod:`vbi.protocol`, Figure 4): the state machine that waits for
every vehicle, then drives the iteration window by window, summing every vehicle's tyre loads and checking the
convergence over all tyres."""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from bridge_sim.response import BridgeHalf, BridgeSystem, BridgeWindow, join_windows
from vbi.protocol import (
    Commit,
    Deflection,
    Finish,
    Hello,
    Loads,
    Message,
    ProtocolError,
    check_hello,
    new_samples,
    part_bounds,
)
from vbi_common.convergence import IterationMonitor, deflection_residual
from vbi_common.crossing import contact_step_count
from vbi_common.errors import InputError
from vbi_common.lti import join_consecutive

#: Largest difference between a vehicle's tyre positions and the bridge's plan accepted (m).
POSITION_TOLERANCE_M = 1e-6


@dataclass(frozen=True)
class BridgeCommit:
    """What the bridge's commit of a window made final (:func:`vbi.protocol.new_samples`): each sample of the
    crossing once.

    Attributes
    ----------
    window : int
        The window committed.
    samples : numpy.ndarray
        The new samples' indices.
    modal_states : numpy.ndarray
        [T, T'] at them, (samples, 2M).
    modal_forces : numpy.ndarray
        F at them, (samples, M).
    """

    window: int
    samples: np.ndarray
    modal_states: np.ndarray
    modal_forces: np.ndarray


@dataclass
class SessionStatistics:
    """A session's iterations: their total and most in one window, the largest residual at a commit, the windows
    committed and the vehicles' answers superseded (sent for parts of a window that had converged already)."""

    iterations: int = 0
    max_window_iterations: int = 0
    max_residual: float = 0.0
    windows: int = 0
    superseded: int = 0


class BridgeSession:
    """The bridge's side: waits for every vehicle, then drives the iteration window by window.

    With ``window_parts`` P > 1 each window's iteration is exchanged in P consecutive parts (:func:`part_bounds`):
    the bridge solves part k of iteration i + 1 as soon as every vehicle answered part k of iteration i, while
    the vehicles integrate part k + 1, so the two halves overlap; the iterates, the convergence test and the
    committed solution are those of whole windows. Given ``deck_length_m``, a window from the sample on which no
    tyre touches the deck again (:func:`vbi_common.crossing.contact_step_count`) has nothing to iterate: the
    bridge sends its iteration 0 and commits it at once (the vehicles' answers to it are superseded), the same
    solution as iterating, since loads off the deck add no modal force.

    Parameters
    ----------
    run_id, scenario_hash : str
        The run's identity and the scenario's hash, as every message and hello carries them.
    system : bridge_sim.response.BridgeSystem
        The bridge on the tyres' lines; the session solves with it from rest.
    tyre_x_m : numpy.ndarray
        The bridge's own plan of every tyre's position, (samples, tyres), vehicles in ``vehicles`` order.
    tyre_speed_m_s : numpy.ndarray
        Every tyre's dx/dt, (tyres,).
    vehicles : list of str
        The traffic's vehicles, each answering with its own client.
    tyre_slices : list of slice
        Each vehicle's columns among the tyres.
    windows : list of (int, int)
        The windows (:func:`crossing_windows`).
    tolerance : float
        The relative change of the deflection under the tyres at which a window converged.
    max_iterations : int
        The most iterations of one window.
    on_commit : callable, optional
        Handed each commit's new samples, a :class:`BridgeCommit`.
    window_parts : int
        P, the parts each iteration is exchanged in.
    deck_length_m : float, optional
        L, to commit the free-vibration tail at once.
    tyre_names : dict, optional
        Vehicle -> its tyre names, checked against each hello's.
    half : object, optional
        What solves and commits the windows, as :class:`bridge_sim.response.BridgeHalf` (default: one on
        ``system``, from rest; a monitoring timeline's changes state and carries a background,
        :class:`vbi.monitor.group.TimelineBridgeHalf`).

    Raises
    ------
    InputError
        If ``tolerance`` is not positive, ``max_iterations`` or ``window_parts`` below 1.
    """

    def __init__(self, run_id: str, scenario_hash: str, system: BridgeSystem, tyre_x_m: np.ndarray,
                 tyre_speed_m_s: np.ndarray, vehicles: list[str], tyre_slices: list[slice],
                 windows: list[tuple[int, int]], tolerance: float, max_iterations: int,
                 on_commit: Callable[[BridgeCommit], None] | None = None, window_parts: int = 1,
                 deck_length_m: float | None = None, tyre_names: dict[str, list[str]] | None = None,
                 half: BridgeHalf | None = None):
        if not (tolerance > 0 and np.isfinite(tolerance)):
            raise InputError(f"tolerance must be positive, got {tolerance}")
        if max_iterations < 1:
            raise InputError(f"max_iterations must be at least 1, got {max_iterations}")
        if window_parts < 1:
            raise InputError(f"window_parts must be at least 1, got {window_parts}")
        self.run_id, self.scenario_hash = run_id, scenario_hash
        self.tyre_x_m = np.asarray(tyre_x_m, dtype=float)
        self.half = half or BridgeHalf(system, 1, self.tyre_x_m[None])  # it solves a batch: of this event
        self.tyre_speed_m_s = np.broadcast_to(np.asarray(tyre_speed_m_s, dtype=float), tyre_x_m.shape[1:]).copy()
        self.vehicles = list(vehicles)
        self.slices = dict(zip(self.vehicles, tyre_slices))
        self.tyre_names = {name: tuple(names) for name, names in (tyre_names or {}).items()}
        self.windows = windows
        self.tolerance, self.max_iterations = tolerance, max_iterations
        self.window_parts = window_parts
        self.free_from_sample = tyre_x_m.shape[0] if deck_length_m is None else \
            contact_step_count(self.tyre_x_m, deck_length_m)
        self.on_commit = on_commit
        self.state = "joining"
        self.joined: dict[str, Hello] = {}
        self.dropped: Counter = Counter()
        self.statistics = SessionStatistics()
        self.window = 0
        self.iteration = 0  # the iteration whose loads are awaited
        self._held_n = np.zeros(tyre_x_m.shape[1])
        self._parts: list[tuple[int, int]] = []  # the current window's parts
        self._part = 0  # the part of ``iteration`` whose loads come next
        self._loads_n: dict[tuple[int, int], dict[str, np.ndarray]] = {}  # (iteration, part) -> vehicle -> loads
        self._previous: BridgeWindow | None = None  # the last whole iterate
        self._solved: list[tuple[BridgeWindow, np.ndarray]] = []  # parts of the next iterate and their loads
        self._superseded_from: list[int] = []  # per committed window: the first iteration no longer awaited
        self._monitor: IterationMonitor | None = None

    # --- joining ------------------------------------------------------------------------------------
    @property
    def ready(self) -> bool:
        """Every vehicle of the traffic has joined."""
        return self.state == "joining" and len(self.joined) == len(self.vehicles)

    @property
    def missing(self) -> list[str]:
        """The vehicles the session waits for: not joined yet, or not answered the awaited part yet."""
        if self.state == "joining":
            return [name for name in self.vehicles if name not in self.joined]
        if self.state == "running":
            answered = self._loads_n.get((self.iteration, self._part), {})
            return [name for name in self.vehicles if name not in answered]
        return []

    def join(self, hello: Hello) -> None:
        """Accept a vehicle's hello; repeats of an accepted one, hellos of another run or an unknown vehicle are
        dropped (counted in :attr:`dropped`).

        Parameters
        ----------
        hello : Hello
            The vehicle's hello, with its initial loads.

        Raises
        ------
        ProtocolError
            For a vehicle of this run that loaded another scenario, has other tyres than the bridge's plan
            (:func:`check_hello`) or sent no initial loads.
        """
        if hello.run_id != self.run_id:
            return self._drop("other_run")
        if hello.vehicle not in self.slices:
            return self._drop("unknown_vehicle")
        if hello.vehicle in self.joined or self.state != "joining":
            return self._drop("duplicate")
        columns = self.slices[hello.vehicle]
        names = self.tyre_names.get(hello.vehicle, (None,) * (columns.stop - columns.start))
        check_hello(hello, self.scenario_hash, names)
        if hello.initial_loads_n is None:
            raise ProtocolError(f"vehicle {hello.vehicle!r} sent no initial_loads_n")
        self.joined[hello.vehicle] = hello
        self._held_n[columns] = np.asarray(hello.initial_loads_n, dtype=float)

    def start(self) -> list[Message]:
        """Start the iteration, once every vehicle joined.

        Returns
        -------
        list of Message
            Iteration 0 of the first window for every vehicle (and the commits of tail windows that need no
            answer).

        Raises
        ------
        ProtocolError
            If a vehicle has not joined yet (naming the missing).
        """
        if not self.ready:
            raise ProtocolError(f"cannot start: waiting for {', '.join(self.missing)}")
        self.state = "running"
        return self._open_from(0)

    # --- the iteration ------------------------------------------------------------------------------
    def _open_from(self, window: int) -> list[Message]:
        """Open window ``window``; windows of the free-vibration tail are committed at once, and the next opened."""
        messages: list[Message] = []
        while True:
            messages += self._open_window(window)
            if self.windows[window][0] < self.free_from_sample:
                return messages
            self.iteration = 1
            messages += self._commit_window(self._previous, self._held_n, 0.0, superseded_from=0)
            if window + 1 == len(self.windows):
                return messages + self._finish()
            window += 1

    def _open_window(self, window: int) -> list[Message]:
        self.window, self.iteration, self._part = window, 0, 0
        start, stop = self.windows[window]
        self._parts = part_bounds(start, stop, self.window_parts)
        self._loads_n, self._solved = {}, []
        self._monitor = IterationMonitor(self.tolerance, self.max_iterations, window=window)
        held = np.repeat(self._held_n[None, :], stop - start + 1, axis=0)
        self._previous = self._solve(start, stop, held)
        return [message for part in range(len(self._parts))
                for message in self._deflections(0, part, self._previous, held, start)]

    def _solve(self, start: int, stop: int, loads_n: np.ndarray, initial_state: np.ndarray | None = None
               ) -> BridgeWindow:
        tyre_x = self.tyre_x_m[start : stop + 1]
        speeds = np.broadcast_to(self.tyre_speed_m_s, tyre_x.shape)
        return self.half.solve(tyre_x[None], speeds[None], loads_n[None], start, initial_state=initial_state)

    def _deflections(self, iteration: int, part: int, solution: BridgeWindow, loads_n: np.ndarray,
                     first: int) -> list[Message]:
        """Part ``part`` of iteration ``iteration`` for every vehicle, from a solution (and its loads) whose
        first sample is ``first``."""
        start, stop = self._parts[part]
        rows = slice(start - first, stop - first + 1)
        deflection, rate = _under_tyres(solution)
        return [Deflection(self.run_id, name, self.window, iteration, start, deflection[rows, columns],
                           rate[rows, columns], loads_n[rows, columns]) for name, columns in self.slices.items()]

    def on_loads(self, message: Loads) -> list[Message]:
        """Take a vehicle's answer; a message that does not answer the awaited part is dropped (counted by reason
        in :attr:`dropped`).

        Parameters
        ----------
        message : Loads
            A vehicle's tyre loads.

        Returns
        -------
        list of Message
            When it completes a part: that part of the next iteration; after the last part the next iteration's
            last part, or the commit (and the next window's iteration 0, or the finish).

        Raises
        ------
        vbi_common.convergence.CouplingError
            If the window's iteration diverges or runs out of iterations.
        """
        reason, part = self._check_loads(message)
        if reason == "superseded":
            self.statistics.superseded += 1
            return []
        if reason:
            self._drop(reason)
            return []
        self._loads_n.setdefault((message.iteration, part), {})[message.vehicle] = np.asarray(message.loads_n,
                                                                                              dtype=float)
        outgoing: list[Message] = []
        while self.state == "running" and len(self._loads_n.get((self.iteration, self._part), ())) == \
                len(self.vehicles):
            outgoing += self._advance()
        return outgoing

    def _advance(self) -> list[Message]:
        """Solve the awaited part of the next iterate from every vehicle's loads."""
        answers = self._loads_n.pop((self.iteration, self._part))
        loads = np.concatenate([answers[name] for name in self.vehicles], axis=1)
        start, stop = self._parts[self._part]
        initial = self._solved[-1][0].final_state if self._solved else None
        solution = self._solve(start, stop, loads, initial)
        self._solved.append((solution, loads))
        self._part += 1
        if self._part < len(self._parts):
            return self._deflections(self.iteration + 1, self._part - 1, solution, loads, start)
        whole = join_windows([solved for solved, _ in self._solved])
        used = join_consecutive([used for _, used in self._solved], axis=0)
        residual, magnitude = deflection_residual(_under_tyres(whole)[0][1:], _under_tyres(self._previous)[0][1:])
        self.iteration += 1
        self._previous, self._solved, self._part = whole, [], 0
        if not self._monitor.converged(residual, magnitude):
            return self._deflections(self.iteration, len(self._parts) - 1, solution, loads, start)
        return self._commit(whole, used, residual)

    def _check_loads(self, message: Loads) -> tuple[str, int]:
        """Why a vehicle's loads are dropped ("" if not), and the part they answer."""
        if message.run_id != self.run_id:
            return "other_run", 0
        if message.vehicle not in self.slices:
            return "unknown_vehicle", 0
        if 0 <= message.window < len(self._superseded_from):
            if message.iteration >= self._superseded_from[message.window]:
                return "superseded", 0  # answers to parts sent before their window was committed
            return "duplicate", 0  # every answer to a committed window's earlier iterations has been used
        if self.state != "running" or message.window != self.window:
            return "unexpected_window_or_iteration", 0
        part = next((index for index, (start, _) in enumerate(self._parts) if start == message.start), None)
        if part is None:
            return "wrong_size", 0
        if message.iteration < self.iteration or (message.iteration == self.iteration and part < self._part):
            return "duplicate", part  # every vehicle's answer to these parts has been used
        if message.iteration > self.iteration + 1 or (message.iteration == self.iteration + 1 and part >= self._part):
            return "unexpected_window_or_iteration", part
        if message.vehicle in self._loads_n.get((message.iteration, part), ()):
            return "duplicate", part
        start, stop = self._parts[part]
        columns = self.slices[message.vehicle]
        expected = (stop - start + 1, columns.stop - columns.start)
        arrays = [np.asarray(values, dtype=float) for values in (message.loads_n, message.tyre_x_m)]
        if any(values.shape != expected for values in arrays):
            return "wrong_size", part
        if not all(np.isfinite(values).all() for values in arrays):
            return "not_finite", part
        planned = self.tyre_x_m[start : stop + 1, columns]
        if np.abs(arrays[1] - planned).max(initial=0.0) > POSITION_TOLERANCE_M:
            return "wrong_positions", part
        return "", part

    def _commit(self, solution: BridgeWindow, loads: np.ndarray, residual: float) -> list[Message]:
        """Commit the converged window, then open the next one or finish."""
        messages = self._commit_window(solution, loads[-1], residual, superseded_from=self.iteration)
        if self.window + 1 < len(self.windows):
            return messages + self._open_from(self.window + 1)
        return messages + self._finish()

    def _commit_window(self, solution: BridgeWindow, last_loads_n: np.ndarray, residual: float,
                       superseded_from: int) -> list[Message]:
        window = self.window
        start, stop = self.windows[window]
        self.half.commit(solution)
        self._held_n = last_loads_n.copy()
        statistics = self.statistics
        statistics.iterations += self.iteration
        statistics.max_window_iterations = max(statistics.max_window_iterations, self.iteration)
        statistics.max_residual = max(statistics.max_residual, residual)
        statistics.windows += 1
        self._superseded_from.append(superseded_from)
        if self.on_commit is not None:
            samples, first_row = new_samples(window, start, stop)
            self.on_commit(BridgeCommit(window, samples, solution.modal_states[0, first_row:],
                                        solution.modal_forces[0, first_row:]))
        deflection, rate = _under_tyres(solution)
        return [Commit(self.run_id, name, window, self.iteration, start, stop, deflection[:, columns],
                       rate[:, columns]) for name, columns in self.slices.items()]

    def _finish(self) -> list[Message]:
        self.state = "finished"
        self._loads_n = {}
        return [Finish(self.run_id, name, len(self.windows)) for name in self.vehicles]

    def _drop(self, reason: str) -> None:
        self.dropped[reason] += 1


def _under_tyres(solution: BridgeWindow) -> tuple[np.ndarray, np.ndarray]:
    """The deflection and its rate under every tyre (samples, tyres) of the session's one event."""
    return solution.deflection_m[0], solution.deflection_rate_m_s[0]
