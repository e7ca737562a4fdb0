"""The coupled vehicle–bridge solution of a scenario: its model (modes, vehicles, sensor points, the static
envelope) and the solve of crossings or traffic events, each alone, by the protocol's bridge session and vehicle
clients connected in one process (:mod:`vbi.protocol`, where the iteration of Figure 4 is described).

A scenario with one ``vehicle:`` crosses at the speeds given; a scenario with ``traffic:`` is one traffic event
whose vehicles carry their own speeds, lanes, directions and entry times (:mod:`vbi_common.crossing`).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from bridge_sim.modal import bridge_modal_model
from bridge_sim.response import (
    BridgeSystem,
    PointResponse,
    point_response,
    static_deflection_envelope,
    static_deflection_history,
)
from vbi.bridge_session import BridgeCommit, BridgeSession
from vbi.protocol import Loads, ProtocolError, crossing_windows
from vbi.traffic_model import TrafficModel, build_traffic_model, first_contact_loss
from vbi.vehicle_client import VehicleClient
from vbi_common.choices import BRIDGE_MODEL, INTEGRATION_METHOD
from vbi_common.crossing import TrafficPlan, VehicleMotion, check_time_step, plan_traffic
from vbi_common.errors import InputError
from vbi_common.lti import apply_matrix
from vbi_common.scenario import Scenario, SensorPoint
from vbi_common.threads import one_blas_thread
from vehicle_sim.crossing import traffic_surface

#: Spacing of the static load positions of the AF's denominator (§3.2), m.
STATIC_SPACING_M = 0.02


@dataclass
class CrossingModel(TrafficModel):
    """Everything shared by the crossings of one scenario (:func:`build_crossing_model`): the vehicles, the deck's
    modes, sensor points and their shapes, the tyres' deck y and the bridge system on them."""

    bridge_model_name: str
    modal_model: object
    points: list[SensorPoint]
    point_shapes: np.ndarray
    tyre_y_m: np.ndarray
    bridge_system: BridgeSystem

    @cached_property
    def static_max_deflection_m(self) -> np.ndarray:
        """The AF's denominator for a single vehicle (speed-independent): its static loads moved across the deck
        (:func:`static_envelope`); InputError for a traffic of several vehicles."""
        motions = self.motions(1.0 if not self.has_traffic else None)
        if len(motions) != 1:
            raise InputError("a traffic of several vehicles has a static envelope per event (CrossingResult)")
        return static_envelope(self, motions)


def static_envelope(model: CrossingModel, motions: list[VehicleMotion]) -> np.ndarray:
    """Maximum downward static deflection at each point for the same traffic moved quasi-statically (§3.2).

    Parameters
    ----------
    model : CrossingModel
        The scenario's model.
    motions : list of vbi_common.crossing.VehicleMotion
        The traffic: one vehicle's static loads move in steps of :data:`STATIC_SPACING_M` along its path;
        several vehicles with their own speeds and entry times, in time steps in which the fastest moves that far.

    Returns
    -------
    numpy.ndarray
        Per sensor point, m (positive down).
    """
    if len(motions) == 1:
        motion = motions[0]
        vehicle = model.vehicles[0]
        offsets = vehicle.tyre_x_offsets_m if motion.direction > 0 else -vehicle.tyre_x_offsets_m
        return static_deflection_envelope(model.modal_model, model.point_shapes, offsets, motion.tyre_y_m,
                                          vehicle.static_tyre_loads_n, STATIC_SPACING_M)
    start = min(motion.entry_time_s for motion in motions)
    end = max(motion.exit_time_s for motion in motions)
    step = STATIC_SPACING_M / max(motion.speed_m_s for motion in motions)
    times = np.arange(start, end + step, step)
    tyre_x = np.concatenate([motion.tyre_x_m(times) for motion in motions], axis=1)
    tyre_y = np.concatenate([motion.tyre_y_m for motion in motions])
    loads = np.concatenate([vehicle.static_tyre_loads_n for vehicle in model.vehicles])
    history = static_deflection_history(model.modal_model, model.point_shapes, tyre_x, tyre_y, loads)
    return np.max(-history, axis=0)


#: Time step [s] at which :func:`lane_conflicts` compares the vehicles' axle spans.
LANE_CHECK_STEP_S = 0.01


def lane_conflicts(model: CrossingModel) -> list[str]:
    """Pairs of traffic vehicles whose wheel lines overlap across the deck and whose axle spans (first to last axle)
    overlap along it at some time: one following through another, or two meeting head-on in one lane. The model
    superposes their loads all the same; a real traffic cannot, so callers say so.

    Parameters
    ----------
    model : CrossingModel
        The scenario's model.

    Returns
    -------
    list of str
        One sentence per pair (none for a single vehicle).
    """
    if not model.has_traffic or len(model.vehicles) < 2:
        return []
    motions = model.motions()
    start = min(motion.entry_time_s for motion in motions)
    end = max(motion.exit_time_s for motion in motions)
    times = np.arange(start, end + LANE_CHECK_STEP_S, LANE_CHECK_STEP_S)
    axles = [motion.tyre_x_m(times) for motion in motions]
    low = [x.min(axis=1) for x in axles]
    high = [x.max(axis=1) for x in axles]
    on_deck = [(h >= 0.0) & (lo <= motion.deck_length_m) for lo, h, motion in zip(low, high, motions)]
    found = []
    for first in range(len(motions)):
        for second in range(first + 1, len(motions)):
            a, b = motions[first], motions[second]
            if min(a.tyre_y_m.max(), b.tyre_y_m.max()) < max(a.tyre_y_m.min(), b.tyre_y_m.min()):
                continue  # lanes apart
            touching = on_deck[first] & on_deck[second] & \
                (np.minimum(high[first], high[second]) >= np.maximum(low[first], low[second]))
            if touching.any():
                how = "meet head-on" if a.direction != b.direction else "overlap"
                found.append(f"traffic: {a.name!r} and {b.name!r} share a lane and {how} at t = "
                             f"{times[np.argmax(touching)]:.2f} s (their axles occupy the same stretch of deck; the "
                             "model superposes their loads)")
    return found


def build_crossing_model(
    scenario: Scenario,
    bridge_model: str = BRIDGE_MODEL.default,
    damping_scale: float = 1.0,
    integration_method: str = INTEGRATION_METHOD.default,
    extra_points: list[SensorPoint] | None = None,
) -> CrossingModel:
    """Modal model, vehicles, sensor point shapes and the bridge system on the tyres' lines for a scenario.

    Parameters
    ----------
    scenario : vbi_common.scenario.Scenario
        The scenario.
    bridge_model : str
        The deck's model (:data:`vbi_common.choices.BRIDGE_MODEL`).
    damping_scale : float
        Every vehicle's damping times this.
    integration_method : str
        The vehicles' integrator, ``exact`` or ``rk4``.
    extra_points : list of vbi_common.scenario.SensorPoint, optional
        Points to observe beside the scenario's sensors.

    Returns
    -------
    CrossingModel

    Raises
    ------
    InputError
        For a vehicle that cannot be built, or a bridge or vehicle mode ``solver.time_step_s`` cannot resolve.
    """
    modal_model = bridge_modal_model(scenario.bridge, bridge_model)
    dt = scenario.solver.time_step_s
    check_time_step(dt, modal_model.modal_frequencies_hz, "the bridge")
    traffic = build_traffic_model(scenario, damping_scale, integration_method)
    points = scenario.sensor_points + list(extra_points or [])
    point_shapes = modal_model.shapes([p.x_m for p in points], [p.y_m for p in points])
    tyre_y = np.concatenate([motion.tyre_y_m for motion in traffic.motions(1.0)])
    return CrossingModel(scenario=scenario, vehicles=traffic.vehicles, integrators=traffic.integrators,
                         damping_scale=damping_scale, bridge_model_name=bridge_model, modal_model=modal_model,
                         points=points, point_shapes=point_shapes, tyre_y_m=tyre_y,
                         bridge_system=BridgeSystem(modal_model, dt, tyre_y))


@dataclass
class CrossingResult:
    """One crossing or traffic event: time histories at the samples of its own window (first entry to the tail's
    end); tyre arrays over every vehicle's tyres (:meth:`vbi.traffic_model.TrafficModel.tyre_names`), vehicle
    arrays by name."""

    model: CrossingModel
    plan: TrafficPlan
    seed: int | None
    times_s: np.ndarray
    tyre_x_m: np.ndarray
    tyre_loads_n: np.ndarray
    deflection_under_tyres_m: np.ndarray
    vehicle_states: dict[str, np.ndarray]
    vehicle_accelerations: dict[str, np.ndarray]
    modal_states: np.ndarray
    modal_forces: np.ndarray
    iterations: int
    max_window_iterations: int
    residual: float
    windows: int

    def point_response(self, point_shapes: np.ndarray | None = None) -> PointResponse:
        """Displacement, velocity and acceleration at the sensor points (eq 2).

        Parameters
        ----------
        point_shapes : numpy.ndarray, optional
            Other points' mode shapes (points, M) instead of the sensors'.

        Returns
        -------
        bridge_sim.response.PointResponse
            (samples, points) each.
        """
        shapes = self.model.point_shapes if point_shapes is None else point_shapes
        return point_response(self.model.modal_model, self.modal_states, self.modal_forces, shapes)

    def mode_contributions(self, point_index: int) -> np.ndarray:
        """Phi_k(p) T_k(t) of every mode at one sensor point (Figures 11, 12).

        Parameters
        ----------
        point_index : int
            The sensor point's place among the model's points.

        Returns
        -------
        numpy.ndarray
            (samples, modes), m.
        """
        count = self.model.modal_model.mode_count
        return self.modal_states[:, :count] * self.model.point_shapes[point_index]

    @property
    def max_dynamic_deflection_m(self) -> np.ndarray:
        """Maximum downward deflection at each sensor point during the crossing window."""
        count = self.model.modal_model.mode_count
        return np.max(-apply_matrix(self.modal_states[:, :count], self.model.point_shapes), axis=0)

    @cached_property
    def static_max_deflection_m(self) -> np.ndarray:
        """Maximum downward static deflection at each point for the same traffic (§3.2)."""
        if len(self.plan.vehicles) == 1:
            return self.model.static_max_deflection_m
        return static_envelope(self.model, list(self.plan.vehicles))

    @property
    def amplification_factors(self) -> np.ndarray:
        """AF per point = max downward dynamic / max downward static deflection (§3.2)."""
        return self.max_dynamic_deflection_m / self.static_max_deflection_m

    @property
    def contact_loss(self) -> tuple[str, float] | None:
        """The first tyre (name; ``vehicle/tyre`` in a traffic) and time t (s) whose load turns upward
        (:func:`vbi.traffic_model.first_contact_loss`); None while every tyre presses on the road."""
        lost = first_contact_loss(self.tyre_loads_n)
        if lost is None:
            return None
        sample, tyre = lost
        name = self.model.tyre_names()[tyre]
        return name if self.model.has_traffic else name.split("/", 1)[1], float(self.times_s[sample])


def solve_crossings(
    model: CrossingModel,
    speeds_m_s,
    seeds: list[int | None] | None = None,
    road_surface: str | None = None,
    window_steps: int | None = None,
) -> list[CrossingResult]:
    """Solve single-vehicle crossings of the scenario, each alone.

    Parameters
    ----------
    model : CrossingModel
        A scenario with one ``vehicle:``.
    speeds_m_s : float or array_like
        One crossing per speed.
    seeds : list of int or None, optional
        The road seed of each crossing (default: the scenario's).
    road_surface : str, optional
        Another surface than the scenario's (``smooth``, ``rough``, ``profile``).
    window_steps : int, optional
        W instead of ``solver.window_steps``.

    Returns
    -------
    list of CrossingResult
        One per speed.

    Raises
    ------
    InputError
        For a traffic scenario, no speeds or one not positive and finite, or as many seeds as speeds not given.
    vbi_common.convergence.CouplingError
        If the iteration of a window diverges.
    """
    if model.has_traffic:
        raise InputError("solve_crossings: the scenario's traffic: gives every vehicle's speed; solve it with "
                         "vbi.coupling.solve_traffic (vbi simulate)")
    speeds = np.atleast_1d(np.asarray(speeds_m_s, dtype=float))
    if speeds.size == 0:
        raise InputError("no speeds to simulate")
    for speed in speeds:
        if not (np.isfinite(speed) and speed > 0):
            raise InputError(f"speed must be positive and finite (m/s), got {speed:g}")
    return solve_events(model, [model.motions(speed) for speed in speeds], seeds, road_surface, window_steps)


def solve_traffic(model: CrossingModel, seeds: list[int | None] | None = None, road_surface: str | None = None,
                  window_steps: int | None = None) -> list[CrossingResult]:
    """Solve the scenario's traffic event once per road seed.

    Parameters
    ----------
    model : CrossingModel
        The scenario's model.
    seeds : list of int or None, optional
        One event per seed (default: one, the scenario's).
    road_surface, window_steps : optional
        As for :func:`solve_events`.

    Returns
    -------
    list of CrossingResult
        One per seed.

    Raises
    ------
    vbi_common.convergence.CouplingError
        If the iteration of a window diverges.
    """
    count = 1 if seeds is None else len(seeds)
    return solve_events(model, [model.motions()] * count, seeds, road_surface, window_steps)


def solve_events(model: CrossingModel, events: list[list[VehicleMotion]], seeds: list[int | None] | None = None,
                 road_surface: str | None = None, window_steps: int | None = None) -> list[CrossingResult]:
    """Solve traffic events of the same vehicles, each alone through one bridge session and one client per vehicle,
    in one process, with BLAS on one thread.

    Parameters
    ----------
    model : CrossingModel
        The scenario's model.
    events : list of list of vbi_common.crossing.VehicleMotion
        Each event's motions (:meth:`vbi.traffic_model.TrafficModel.motions`).
    seeds : list of int or None, optional
        Each event's road seed (default: the scenario's).
    road_surface : str, optional
        Another surface than the scenario's.
    window_steps : int, optional
        W instead of ``solver.window_steps``.

    Returns
    -------
    list of CrossingResult
        One per event.

    Raises
    ------
    InputError
        If the seeds are not one per event.
    vbi_common.convergence.CouplingError
        If the iteration of a window diverges.
    """
    scenario = model.scenario
    seeds = list(seeds) if seeds is not None else [scenario.road.seed] * len(events)
    if len(seeds) != len(events):
        raise InputError(f"{len(seeds)} road seeds for {len(events)} events")
    road = scenario.road if road_surface is None else scenario.road.model_copy(update={"surface": road_surface})
    window_steps = scenario.solver.window_steps if window_steps is None else window_steps
    with one_blas_thread():
        return [_solve_event(model, motions, seed, road, window_steps) for motions, seed in zip(events, seeds)]


def _solve_event(model: CrossingModel, motions: list[VehicleMotion], seed: int | None, road,
                 window_steps: int) -> CrossingResult:
    """One event through one bridge session and one client per vehicle."""
    scenario = model.scenario
    plan = plan_traffic(scenario, motions)
    surface = traffic_surface(road, plan, seed)
    halves = [model.vehicle_half(index, plan, surface) for index in range(len(model.vehicles))]
    tyre_x, speeds = plan.tyre_x_m(), plan.tyre_speed_m_s()
    modal_states = np.zeros((plan.sample_count, 2 * model.modal_model.mode_count))
    modal_forces = np.zeros((plan.sample_count, model.modal_model.mode_count))

    def keep(commit: BridgeCommit) -> None:
        modal_states[commit.samples] = commit.modal_states
        modal_forces[commit.samples] = commit.modal_forces

    names = [motion.name for motion in motions]
    session = BridgeSession("in-process", "", model.bridge_system, tyre_x, speeds, names, plan.tyre_slices,
                            crossing_windows(tyre_x, window_steps, scenario.bridge.length_m),
                            scenario.solver.tolerance, scenario.solver.max_iterations, on_commit=keep,
                            deck_length_m=scenario.bridge.length_m)
    clients = [VehicleClient("in-process", name, "", half, [t.name for t in vehicle.tyres], tyre_x[:, columns],
                             speeds[columns])
               for name, half, vehicle, columns in zip(names, halves, model.vehicles, plan.tyre_slices)]
    run_in_process(session, clients)
    statistics = session.statistics
    return CrossingResult(
        model=model, plan=plan, seed=seed if road.surface == "rough" else None, times_s=plan.times_s,
        tyre_x_m=tyre_x, tyre_loads_n=np.concatenate([c.history.tyre_loads_n for c in clients], axis=1),
        deflection_under_tyres_m=np.concatenate([c.history.deflection_m for c in clients], axis=1),
        vehicle_states={c.name: c.history.vehicle_states for c in clients},
        vehicle_accelerations={c.name: c.accelerations() for c in clients},
        modal_states=modal_states, modal_forces=modal_forces,
        iterations=statistics.iterations, max_window_iterations=statistics.max_window_iterations,
        residual=statistics.max_residual, windows=statistics.windows,
    )


@dataclass
class InProcessTransport:
    """Delivers messages between a session and its clients at once, in order (``vbi simulate``).

    Parameters
    ----------
    session : vbi.bridge_session.BridgeSession
        The bridge's side.
    clients : dict
        Vehicle name -> its :class:`vbi.vehicle_client.VehicleClient`.
    """

    session: BridgeSession
    clients: dict[str, VehicleClient]
    delivered: int = 0
    queue: deque = field(default_factory=deque)

    def run(self) -> None:
        """Join every client, start, and deliver until the session has finished.

        Raises
        ------
        ProtocolError
            If the session stops before it finished (naming the vehicles it waits for).
        """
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
    """The whole coupled solution in one process (:class:`InProcessTransport`).

    Parameters
    ----------
    session : vbi.bridge_session.BridgeSession
        The bridge's side, not started.
    clients : list of vbi.vehicle_client.VehicleClient
        One per vehicle of the session.

    Raises
    ------
    ProtocolError
        If the session stops before it finished.
    """
    InProcessTransport(session, {client.name: client for client in clients}).run()
