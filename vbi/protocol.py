"""The lockstep protocol of the coupled solution (Figure 4), written once: typed messages and the two state
machines, the bridge's :class:`BridgeSession` and each vehicle's :class:`VehicleClient`. No transport here:
``vbi simulate`` connects them in one process (:func:`run_in_process`), the ROS nodes move their messages over
topics (:mod:`vbi.ros.lockstep`, ``docs/protocol.md``). A session solves one traffic event; its arrays are
(samples, tyres).

The bridge drives. Every vehicle of the scenario's traffic joins with a :class:`Hello` (its tyres and their
loads at the window's first sample). For each window [s, e] of W steps (sample s already committed):

0. the bridge solves with every tyre load held at its committed value P_l(s) and sends each vehicle the
   deflection and its rate under that vehicle's tyres (:class:`Deflection`, iteration 0);
1. each vehicle integrates from its committed state on deck + road and answers its tyre loads for the same
   iteration (:class:`Loads`);
2. once every vehicle has answered, the bridge solves with the sum of all vehicles' loads (the modal forces add
   over every tyre) -> the next deflections;
3. when max|w_new - w_old| / max|w_new| over all tyres <= tol (:mod:`vbi_common.convergence`) the bridge
   commits and sends each vehicle a :class:`Commit` (the converged deflection; the vehicle commits its response
   to the iteration before); else it sends the new deflections as the next iteration (back to 1).

Each iteration may be exchanged in consecutive parts of the window (``window_parts``): the bridge solves part k
of the next iteration while the vehicles integrate part k + 1. Windows of the free-vibration tail (no tyre on
the deck any more) are committed after iteration 0 without waiting for the vehicles.

After the last window the bridge sends :class:`Finish`. Messages of another run, of an unknown vehicle, of
another window or iteration than the one awaited, repeated, of the wrong shape or not finite are dropped and
counted by reason; they never change the solution. W = the whole crossing is the paper's procedure (the
free-vibration tail is a second window), W = 1 is step-by-step coupling. Every commit hands its consumer
(``on_commit``) the samples it made final, each sample of the crossing once (:class:`BridgeCommit`,
:class:`VehicleCommit`).
"""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from bridge_sim.response import BridgeHalf, BridgeSystem, BridgeWindow, join_windows
from vbi_common.convergence import IterationMonitor, deflection_residual
from vbi_common.crossing import contact_step_count
from vbi_common.errors import InputError
from vbi_common.lti import join_consecutive
from vehicle_sim.crossing import VehicleHalf
from vehicle_sim.integrators import JoinedResponse, VehicleResponse, join_responses

#: Largest difference between a vehicle's tyre positions and the bridge's plan accepted (m).
POSITION_TOLERANCE_M = 1e-6


@dataclass(frozen=True)
class Hello:
    """A vehicle joins: its name, the scenario it loaded, its tyres and their loads at sample 0 (N, up)."""

    run_id: str
    vehicle: str
    scenario_hash: str
    tyre_names: tuple[str, ...]
    initial_loads_n: np.ndarray | None  # (tyres,); None: a plan request (docs/protocol.md)


@dataclass(frozen=True)
class Deflection:
    """Bridge -> vehicle: iteration ``iteration`` of window ``window`` from sample ``start``: the deflection
    under each of the vehicle's tyres (m, up), its rate as the tyre sees it (m/s), the loads solved for (N)."""

    run_id: str
    vehicle: str
    window: int
    iteration: int
    start: int
    deflection_m: np.ndarray
    deflection_rate_m_s: np.ndarray
    loads_n: np.ndarray


@dataclass(frozen=True)
class Loads:
    """Vehicle -> bridge: the tyre loads (N, up) answering the deflection of the same window and iteration, with
    the tyre positions (m) and dx/dt (m/s) the vehicle integrated them at."""

    run_id: str
    vehicle: str
    window: int
    iteration: int
    start: int
    tyre_x_m: np.ndarray
    tyre_speed_m_s: np.ndarray
    loads_n: np.ndarray


@dataclass(frozen=True)
class Commit:
    """Bridge -> vehicle: window ``window`` converged at ``iteration``; samples start..stop are final with this
    deflection and rate under the vehicle's tyres."""

    run_id: str
    vehicle: str
    window: int
    iteration: int
    start: int
    stop: int
    deflection_m: np.ndarray
    deflection_rate_m_s: np.ndarray


@dataclass(frozen=True)
class Finish:
    """Bridge -> vehicle: every window is committed."""

    run_id: str
    vehicle: str
    windows: int


Message = Hello | Deflection | Loads | Commit | Finish


class ProtocolError(InputError):
    """A peer broke the protocol in a way the run cannot survive (names the vehicle and what it sent)."""


def check_hello(hello: Hello, scenario_hash: str, tyre_names: tuple) -> None:
    """ProtocolError, in one line naming the vehicle and what differs, unless the hello's scenario hash, tyre names
    (``None`` entries: only their count is known) and initial loads (absent for a plan request) fit the bridge's."""
    vehicle = hello.vehicle
    if hello.scenario_hash != scenario_hash:
        raise ProtocolError(f"vehicle {vehicle!r} loaded a different scenario (scenario_hash {hello.scenario_hash!r}, "
                            f"the bridge's {scenario_hash!r})")
    names, expected = list(hello.tyre_names), list(tyre_names)
    if len(names) != len(expected):
        raise ProtocolError(f"vehicle {vehicle!r} has {len(names)} tyres ({', '.join(names) or 'none'}), the "
                            f"scenario gives it {len(expected)}")
    if any(name != want for name, want in zip(names, expected) if want is not None):
        raise ProtocolError(f"vehicle {vehicle!r} names its tyres {', '.join(names)}; the scenario's are "
                            f"{', '.join(expected)} (tyre_names: these, in this order)")
    if hello.initial_loads_n is None:
        return
    loads = np.asarray(hello.initial_loads_n, dtype=float)
    if loads.shape != (len(expected),):
        raise ProtocolError(f"vehicle {vehicle!r} sent {loads.size} initial_loads_n for its {len(expected)} tyres "
                            "(one per tyre, N)")
    if not np.isfinite(loads).all():
        raise ProtocolError(f"vehicle {vehicle!r} sent non-finite initial_loads_n")


def window_bounds(step_count: int, window_steps: int, contact_steps: int | None = None) -> list[tuple[int, int]]:
    """Windows [s, e] of W steps covering samples 0..step_count.

    W = 0 is the whole crossing in one window; when ``contact_steps`` (the first sample from which no tyre
    touches the deck) comes before the end, the free-vibration tail after it is a second window: nothing couples
    the two halves there, so it converges at the first iteration instead of being re-solved by every one."""
    if window_steps < 0:
        raise InputError(f"window_steps must be >= 1 (or 0 for the whole crossing), got {window_steps}")
    if window_steps == 0:
        if contact_steps is not None and 0 < contact_steps < step_count:
            return [(0, contact_steps), (contact_steps, step_count)]
        return [(0, step_count)]
    return [(start, min(start + window_steps, step_count)) for start in range(0, max(step_count, 1), window_steps)]


def crossing_windows(tyre_x_m: np.ndarray, window_steps: int, deck_length_m: float) -> list[tuple[int, int]]:
    """The windows of a crossing with tyre positions (samples, tyres): :func:`window_bounds` with the
    free-vibration tail split off where no tyre touches the deck any more."""
    return window_bounds(tyre_x_m.shape[0] - 1, window_steps, contact_step_count(tyre_x_m, deck_length_m))


def part_bounds(start: int, stop: int, parts: int) -> list[tuple[int, int]]:
    """Window [start, stop] as up to ``parts`` consecutive parts of about equal steps, each starting at the last
    sample of the one before (at least one step each)."""
    count = max(1, min(parts, stop - start))
    edges = [start + (stop - start) * k // count for k in range(count + 1)]
    return list(zip(edges[:-1], edges[1:]))


def _first_new_row(window: int) -> int:
    """How many leading samples of committed window ``window`` an earlier commit made final: 0 for the first
    window, 1 for every other (a window starts at the last sample of the one before)."""
    return 0 if window == 0 else 1


@dataclass(frozen=True)
class BridgeCommit:
    """What the bridge's commit of window ``window`` made final, each sample once over the crossing: the sample
    indices, their modal states [T, T'] (samples, 2M) and modal forces F (samples, M)."""

    window: int
    samples: np.ndarray
    modal_states: np.ndarray
    modal_forces: np.ndarray

    @classmethod
    def of_window(cls, window: int, start: int, stop: int, solution: BridgeWindow) -> BridgeCommit:
        first = _first_new_row(window)
        return cls(window, np.arange(start + first, stop + 1), solution.modal_states[0, first:],
                   solution.modal_forces[0, first:])


class VehicleCommit:
    """What a vehicle's commit of window ``window`` made final, each sample once over the crossing: the sample
    indices, the tyre loads P (samples, tyres), the deflection w and its rate under the tyres, the contact input
    u = w + r and u' (eq 15) and, formed when first asked for, the states [q, q'] and q''."""

    def __init__(self, window: int, start: int, stop: int, response: VehicleResponse | JoinedResponse,
                 deflection_m: np.ndarray, deflection_rate_m_s: np.ndarray, half: VehicleHalf):
        first = _first_new_row(window)
        self.window = window
        self.samples = np.arange(start + first, stop + 1)
        self.tyre_loads_n = response.tyre_loads_n[0, first:]  # the vehicle half solves a batch: of this event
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
class SessionStatistics:
    iterations: int = 0
    max_window_iterations: int = 0
    max_residual: float = 0.0
    windows: int = 0
    superseded: int = 0


class BridgeSession:
    """The bridge's side: waits for every vehicle, then drives the iteration window by window.

    ``tyre_x_m`` (samples, tyres) and ``tyre_speed_m_s`` (tyres,) are the bridge's own plan of every tyre,
    vehicles in ``vehicles`` order with ``tyre_slices``; ``on_commit(commit)`` is handed each window's
    :class:`BridgeCommit`. With ``window_parts`` P > 1 each window's iteration is exchanged in P consecutive parts
    (:func:`part_bounds`): the bridge solves part k of iteration i + 1 as soon as every vehicle answered part k of
    iteration i, while the vehicles integrate part k + 1, so the two halves overlap; the iterates, the convergence
    test and the committed solution are those of whole windows. Given ``deck_length_m``, a window from the sample
    on which no tyre touches the deck again (:func:`vbi_common.crossing.contact_step_count`) has nothing to
    iterate: the bridge sends its iteration 0 and commits it at once (the vehicles' answers to it are superseded),
    the same solution as iterating, since loads off the deck add no modal force. ``tyre_names`` (vehicle ->
    names), if given, are checked against each hello's."""

    def __init__(self, run_id: str, scenario_hash: str, system: BridgeSystem, tyre_x_m: np.ndarray,
                 tyre_speed_m_s: np.ndarray, vehicles: list[str], tyre_slices: list[slice],
                 windows: list[tuple[int, int]], tolerance: float, max_iterations: int,
                 on_commit: Callable[[BridgeCommit], None] | None = None, window_parts: int = 1,
                 deck_length_m: float | None = None, tyre_names: dict[str, list[str]] | None = None):
        if not (tolerance > 0 and np.isfinite(tolerance)):
            raise InputError(f"tolerance must be positive, got {tolerance}")
        if max_iterations < 1:
            raise InputError(f"max_iterations must be at least 1, got {max_iterations}")
        if window_parts < 1:
            raise InputError(f"window_parts must be at least 1, got {window_parts}")
        self.run_id, self.scenario_hash = run_id, scenario_hash
        self.tyre_x_m = np.asarray(tyre_x_m, dtype=float)
        self.half = BridgeHalf(system, 1, self.tyre_x_m[None])  # the bridge half solves a batch: of this event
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
        """Accept a vehicle's hello (repeats of an accepted one are ignored); ProtocolError (:func:`check_hello`)
        for a vehicle of this run that loaded another scenario or has other tyres than the bridge's plan."""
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
        """Iteration 0 of the first window, once every vehicle joined."""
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
        """A vehicle's answer; when it completes a part: that part of the next iteration, and after the last
        part the next iteration's last part or the commit."""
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
            self.on_commit(BridgeCommit.of_window(window, start, stop, solution))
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

    ``tyre_x_m`` (samples, tyres) and ``tyre_speed_m_s`` (tyres,) are the vehicle's own kinematics;
    ``on_commit(commit)`` is handed each window's :class:`VehicleCommit`; with ``keep_history`` the committed
    samples are also kept in :attr:`history`."""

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
        return Hello(self.run_id, self.name, self.scenario_hash, tuple(self.tyre_names), self.initial_loads_n)

    def handle(self, message: Message) -> list[Message]:
        """One message from the bridge; the answer, if any."""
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
        """q'' at every committed sample (once, from the committed states and contact inputs)."""
        history = self.history
        return self.half.accelerations(history.vehicle_states[None], history.deflection_m[None],
                                       history.deflection_rate_m_s[None])[0]


@dataclass
class InProcessTransport:
    """Delivers messages between a session and its clients at once, in order (``vbi simulate``)."""

    session: BridgeSession
    clients: dict[str, VehicleClient]
    delivered: int = 0
    queue: deque = field(default_factory=deque)

    def run(self) -> None:
        """Join every client, start, and deliver until the session has finished."""
        for client in self.clients.values():
            self.session.join(client.hello())
        self.queue.extend(self.session.start())
        while self.queue:
            message = self.queue.popleft()
            self.delivered += 1
            if isinstance(message, Loads):
                self.queue.extend(self.session.on_loads(message))
            else:
                self.queue.extend(self.clients[message.vehicle].handle(message))
        if self.session.state != "finished":
            raise ProtocolError(f"the session stopped in state {self.session.state!r} (missing: "
                                f"{', '.join(self.session.missing) or 'none'})")


def run_in_process(session: BridgeSession, clients: list[VehicleClient]) -> None:
    """The whole coupled solution in one process."""
    InProcessTransport(session, {client.name: client for client in clients}).run()
