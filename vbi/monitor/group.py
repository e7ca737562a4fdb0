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
        full = np.zeros((samples, 2 * states.mode_count))
        full[first:last + 1] = states_here
        pieces.append(Piece(first, last, interval, BridgeHalf(system, 1, tyre_x[None], background=full)))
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
        half = VehicleHalf.on_surfaces(model.integrators[variant], [plan], index, [model.surface])
        tyres = [tyre.name for tyre in model.vehicles[variant].tyres]
        clients.append(VehicleClient("timeline", name, "", half, tyres, tyre_x[:, columns], speeds[columns],
                                     keep_history=False))
    run_in_process(session, clients)
    return GroupSolution(modal_states[1:], modal_forces[1:], session.statistics.iterations)
