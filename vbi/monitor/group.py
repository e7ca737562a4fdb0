"""One coupled group of a timeline (:class:`vbi.monitor.model.Group`): its vehicles and the bridge solved by the
paper's iteration (Figure 4: the protocol's bridge session and one vehicle client each, in one process), on a
deck that is already moving.

By superposition (the model is linear) the deck's response is its *background* — the free vibration from its
state at the group's first step plus the ambient load, through every state interval the group spans — plus the
tyres' own response from rest; the tyres see both (:class:`bridge_sim.response.BridgeHalf`'s ``background``).
The windows are cut at every state change, and :class:`TimelineBridgeHalf` carries the tyres' modal state over
it as :meth:`vbi.monitor.states.BridgeStates.carry` does the background's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bridge_sim.response import BridgeHalf, BridgeWindow
from vbi.bridge_session import BridgeCommit, BridgeSession
from vbi.coupling import run_in_process
from vbi.monitor.model import Group, TimelineModel
from vbi.protocol import crossing_windows
from vbi.vehicle_client import VehicleClient
from vbi_common.crossing import TrafficPlan
from vehicle_sim.crossing import VehicleHalf
from vehicle_sim.integrators import VehicleResponse, join_responses

#: Longest window of a group's iteration [steps] (a long group's windows are cut so: their arrays stay small).
MAX_WINDOW_STEPS = 2**15


@dataclass
class Piece:
    """The group's samples [first, last] in one state interval, with the bridge half that solves them."""

    first: int
    last: int
    interval: int
    half: BridgeHalf


class TimelineBridgeHalf:
    """The bridge half of a group across state intervals: each window is solved by its interval's half, from the
    committed state carried into that interval."""

    def __init__(self, pieces: list[Piece], states):
        self.pieces = pieces
        self.states = states
        self.state = np.zeros((1, 2 * states.mode_count))
        self._committed = 0
        self._solving = 0

    def solve(self, tyre_x_m, tyre_speed_m_s, tyre_loads_n, start: int | None = None,
              initial_state: np.ndarray | None = None) -> BridgeWindow:
        """As :meth:`bridge_sim.response.BridgeHalf.solve`, by the half of the interval the window lies in."""
        index = next(i for i, piece in enumerate(self.pieces) if piece.first <= start < piece.last)
        self._solving = index
        if initial_state is None:
            initial_state = self.states.carry(self.state, self.pieces[self._committed].interval,
                                              self.pieces[index].interval)
        return self.pieces[index].half.solve(tyre_x_m, tyre_speed_m_s, tyre_loads_n, start, initial_state)

    def commit(self, window: BridgeWindow) -> None:
        self.state = window.final_state
        self._committed = self._solving


class HeldResponse:
    """A vehicle's loads and state held over samples where it no longer acts on the deck (a response's
    ``tyre_loads_n`` and ``final_state``)."""

    def __init__(self, tyre_loads_n: np.ndarray, final_state: np.ndarray, samples: int):
        self.tyre_loads_n = np.repeat(tyre_loads_n[:, -1:], samples, axis=1)
        self.final_state = final_state


class DeckSpanVehicleHalf(VehicleHalf):
    """The half of a vehicle in a group of several: it costs iterations only while on the deck. Before its first
    tyre comes on the deck it sees no deflection, in every iteration the same, so that stretch of a window is
    integrated once (then answered again); after its last tyre has left, its loads act on nothing (the deck's
    shapes are zero there) and its loads and state are held instead of integrated. The deck's response is the
    same (to rounding: the integration restarts where the vehicle comes on)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.deck_samples = (0, 0)
        self._before_deck: dict[int, tuple[tuple[np.ndarray, ...], VehicleResponse]] = {}

    def solve(self, start: int, deflection_m: np.ndarray, deflection_rate_m_s: np.ndarray,
              initial_state: np.ndarray | None = None):
        """As :meth:`vehicle_sim.crossing.VehicleHalf.solve` (the response of the stretches joined)."""
        state = self.state if initial_state is None else initial_state
        stop, (enter, leave) = start + deflection_m.shape[1] - 1, self.deck_samples
        parts, first = [], start
        if start < enter - 1:
            first = min(stop, enter - 1)
            parts.append(self._road_only(start, state, deflection_m[:, : first - start + 1],
                                         deflection_rate_m_s[:, : first - start + 1]))
            state = parts[-1].final_state
        if first < stop or not parts:
            last = max(first, min(stop, leave))
            rows = slice(first - start, last - start + 1)
            parts.append(super().solve(first, deflection_m[:, rows], deflection_rate_m_s[:, rows], state))
            first, state = last, parts[-1].final_state
        if first < stop:
            parts.append(HeldResponse(parts[-1].tyre_loads_n, state, stop - first + 1))
        return join_responses(parts)

    def _road_only(self, start: int, state: np.ndarray, deflection_m: np.ndarray,
                   deflection_rate_m_s: np.ndarray) -> VehicleResponse:
        """The stretch before the deck from ``start``: integrated once, answered again while its inputs repeat."""
        inputs = (state, deflection_m, deflection_rate_m_s)
        last = self._before_deck.get(start)
        if last is not None and all(np.array_equal(old, new) for old, new in zip(last[0], inputs)):
            return last[1]
        response = super().solve(start, deflection_m, deflection_rate_m_s, state)
        self._before_deck[start] = (tuple(np.array(value, copy=True) for value in inputs), response)
        return response

    def commit(self, response) -> None:
        self.state = np.array(response.final_state, copy=True)
        self._before_deck = {}


def _deck_samples(tyre_x: np.ndarray, deck_length_m: float) -> tuple[int, int]:
    """The first and the last sample at which one of these tyres (samples, tyres) is on the deck."""
    on_deck = np.flatnonzero(((tyre_x >= 0.0) & (tyre_x <= deck_length_m)).any(axis=1))
    return (int(on_deck[0]), int(on_deck[-1])) if on_deck.size else (0, 0)


@dataclass
class GroupSolution:
    """The tyres' part of a group's bridge response at its samples 1..S (sample 0 is the state it starts from):
    [T, T'] and F in the coordinates of the interval of each sample."""

    modal_states: np.ndarray
    modal_forces: np.ndarray
    iterations: int


def group_plan(model: TimelineModel, group: Group) -> TrafficPlan:
    """The group's samples: its first step to its last, every vehicle's motion."""
    steps = group.last_step - group.first_step
    motions = tuple(model.motions[row] for row in group.vehicles)
    return TrafficPlan(motions, model.timeline.time_step_s, group.first_step * model.timeline.time_step_s, steps,
                       steps)


def _windows(plan: TrafficPlan, tyre_x: np.ndarray, model: TimelineModel, cuts: list[int]) -> list[tuple[int, int]]:
    """The crossing's windows (:func:`vbi.protocol.crossing_windows`), cut at the state changes and to at most
    :data:`MAX_WINDOW_STEPS`."""
    scenario = model.scenario
    windows = []
    for start, stop in crossing_windows(tyre_x, scenario.solver.window_steps, scenario.bridge.length_m):
        edges = sorted({start, stop} | {cut for cut in cuts if start < cut < stop})
        for first, last in zip(edges[:-1], edges[1:]):
            windows += [(a, min(a + MAX_WINDOW_STEPS, last)) for a in range(first, last, MAX_WINDOW_STEPS)]
    return windows


def solve_group(model: TimelineModel, group: Group, background: list[tuple[int, int, int, np.ndarray]]
                ) -> GroupSolution:
    """The tyres' response of a group on a moving deck.

    Parameters
    ----------
    model : vbi.monitor.model.TimelineModel
    group : vbi.monitor.model.Group
    background : list of (int, int, int, numpy.ndarray)
        Per state interval the group spans: its samples [first, last] (of the group), the interval, and the
        background [T, T'] at those samples (last - first + 1, 2M), in that interval's coordinates.

    Returns
    -------
    GroupSolution

    Raises
    ------
    vbi_common.convergence.CouplingError
        If the iteration of a window diverges.
    """
    scenario, states = model.scenario, model.states
    plan = group_plan(model, group)
    tyre_x, speeds = plan.tyre_x_m(), plan.tyre_speed_m_s()
    tyre_y = plan.tyre_y_m
    samples = plan.sample_count
    pieces = []
    for first, last, interval, states_here in background:
        system = model.bridge_system(interval, tyre_y)
        system.crossing_shapes(tyre_x[None])  # the structure's intervals share it
        system = system.at_model(states.model(interval))
        full = np.zeros((2 * states.mode_count, samples))  # each coordinate's series contiguous, as the half adds it
        full[:, first:last + 1] = states_here.T
        pieces.append(Piece(first, last, interval, BridgeHalf(system, 1, tyre_x[None], background=full.T)))
    modal_states = np.zeros((samples, 2 * states.mode_count))
    modal_forces = np.zeros((samples, states.mode_count))

    def keep(commit: BridgeCommit) -> None:
        modal_states[commit.samples] = commit.modal_states
        modal_forces[commit.samples] = commit.modal_forces

    names = [motion.name for motion in plan.vehicles]
    variants = [model.variant(row) for row in group.vehicles]
    session = BridgeSession(
        "timeline", "", None, tyre_x, speeds, names, plan.tyre_slices,
        _windows(plan, tyre_x, model, [piece.first for piece in pieces[1:]]), scenario.solver.tolerance,
        scenario.solver.max_iterations, on_commit=keep, deck_length_m=scenario.bridge.length_m,
        half=TimelineBridgeHalf(pieces, states))
    clients = []
    for index, (name, variant, columns) in enumerate(zip(names, variants, plan.tyre_slices)):
        if len(names) > 1:
            half = DeckSpanVehicleHalf.on_surfaces(model.integrators[variant], [plan], index, [model.surface])
            half.deck_samples = _deck_samples(tyre_x[:, columns], scenario.bridge.length_m)
        else:
            half = VehicleHalf.on_surfaces(model.integrators[variant], [plan], index, [model.surface])
        tyres = [tyre.name for tyre in model.vehicles[variant].tyres]
        clients.append(VehicleClient("timeline", name, "", half, tyres, tyre_x[:, columns], speeds[columns],
                                     keep_history=False))
    run_in_process(session, clients)
    return GroupSolution(modal_states[1:], modal_forces[1:], session.statistics.iterations)
