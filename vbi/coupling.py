"""The coupled vehicle–bridge solution: the iterative procedure of Figure 4 over windows of W steps.

The coupler drives the vehicle half and talks to the bridge half through an endpoint with three calls:
``send`` (one part of a window's tyre loads and positions), ``receive`` (the deflection and rate under each tyre
over one part) and ``commit``. In-process the endpoint is :class:`LocalBridge`; the ROS vehicle node passes an
endpoint that does the same over topics, so the iteration logic exists once. For each window [s, e] (sample s
already committed):

0. bridge half with the tyre loads held at their committed value P_l(s) (the static loads when the crossing
   starts from rest) -> a first deflection and rate under the tyres;
1. vehicle half: integrate the vehicle from its committed state on deck + road -> tyre loads P_l;
2. bridge half: modal response to P_l -> new deflection and rate under the tyres;
3. repeat 1–2 until max|w_new - w_old| / max|w_new| <= tol (:mod:`vbi_common.convergence`), then commit.

Steps 1–2 may go part by part: a window split into parts of at most ``part_steps`` steps (:func:`part_bounds`),
each integrated from the end of the previous one. Both halves are causal: part k of iteration i's answer needs
parts 0..k of its loads, and part k of iteration i + 1's loads needs part k of iteration i's answer. So with a
bridge that solves concurrently (the ROS bridge node, ``endpoint.concurrent``) the vehicle integrates part k of
iteration i + 1 as soon as part k of iteration i is answered, before knowing whether iteration i converged (if it
did, those parts are dropped): the bridge then solves back to back while the vehicle's work and the transport
hide behind it (a pipeline over parts and iterations). In one process parts only add calls (0: one part per
window, the default). Every number is the same as with one part per window, to rounding (~1e-12 relative).

W = the whole crossing is the paper's procedure; W = 1 is step-by-step coupling.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Callable, Protocol

import numpy as np

from bridge_sim.modal import bridge_modal_model
from bridge_sim.response import (
    BridgeHalf,
    BridgeSystem,
    BridgeWindow,
    PointResponse,
    point_response,
    static_deflection_envelope,
)
from vbi_common.convergence import IterationMonitor, deflection_residual
from vbi_common.crossing import (
    CrossingPlan,
    check_time_step,
    contact_step_count,
    crossing_step_count,
    join_samples,
    plan_crossing,
)
from vbi_common.errors import InputError
from vbi_common.lti import apply_matrix
from vbi_common.scenario import Scenario, SensorPoint
from vehicle_sim.crossing import VehicleHalf, prepare_crossings
from vehicle_sim.integrators import VehicleIntegrator, joined_response
from vehicle_sim.models import vehicle_from_config


class BridgeEndpoint(Protocol):
    concurrent: bool
    """Whether the bridge solves while the vehicle computes (then the vehicle integrates ahead)."""

    def send(self, window: int, iteration: int, part: int, start: int, tyre_x_m: np.ndarray,
             tyre_loads_n: np.ndarray) -> None:
        """One part of a window's iteration: tyre positions and loads (batch, samples, tyres) from sample
        ``start`` of the crossing on; each iteration's parts come in order."""

    def receive(self, window: int, iteration: int, part: int) -> tuple[np.ndarray, np.ndarray]:
        """Deflection and rate under each tyre over the part's samples, (batch, samples, tyres) each."""

    def commit(self, window: int, iteration: int, start: int, stop: int) -> None:
        """Accept the window's solution of ``iteration`` (samples start..stop inclusive); any later iteration
        of the window was integrated ahead and is dropped."""


class LocalBridge:
    """In-process bridge endpoint: a :class:`BridgeHalf` plus the committed modal history of the crossing."""

    concurrent = False

    def __init__(self, half: BridgeHalf, speeds_m_s: np.ndarray, sample_count: int):
        self.half = half
        self.speeds_m_s = np.asarray(speeds_m_s, dtype=float)
        batch, count = half.batch, half.mode_count
        self.modal_states = np.zeros((batch, sample_count, 2 * count))
        self.modal_forces = np.zeros((batch, sample_count, count))
        self._parts: dict[int, list[BridgeWindow]] = {}

    def send(self, window, iteration, part, start, tyre_x_m, tyre_loads_n):
        """Solve the part from the end of the previous one (the committed state for part 0)."""
        if part == 0:
            self._parts.pop(iteration - 2, None)  # iteration - 1 may still converge; earlier ones did not
            self._parts[iteration] = []
        parts = self._parts[iteration]
        state = parts[-1].final_state if part else None
        parts.append(self.half.solve(tyre_x_m, self.speeds_m_s, tyre_loads_n, start, initial_state=state))

    def receive(self, window, iteration, part):
        solution = self._parts[iteration][part]
        return solution.deflection_m, solution.deflection_rate_m_s

    def commit(self, window, iteration, start, stop):
        """Keep the window's new samples; its first sample stays as the previous window committed it."""
        solution = BridgeWindow.joined(self._parts[iteration])
        self.half.commit(solution)
        first = 0 if window == 0 else 1
        self.modal_states[:, start + first : stop + 1] = solution.modal_states[:, first:]
        self.modal_forces[:, start + first : stop + 1] = solution.modal_forces[:, first:]
        self._parts = {}


@dataclass
class CoupledHistory:
    """What the vehicle side holds after the crossing (batch, samples, ...)."""

    vehicle: VehicleHalf
    tyre_loads_n: np.ndarray
    deflection_m: np.ndarray
    deflection_rate_m_s: np.ndarray
    vehicle_states: np.ndarray
    iterations: int = 0
    max_window_iterations: int = 0
    max_residual: float = 0.0
    windows: int = 0

    @cached_property
    def vehicle_accelerations(self) -> np.ndarray:
        """q'' at every sample, from the committed states and contact inputs (once, not window by window)."""
        return self.vehicle.accelerations(self.vehicle_states, self.deflection_m, self.deflection_rate_m_s)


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
    """The windows of a crossing with tyre positions (batch, samples, tyres): :func:`window_bounds` with the
    free-vibration tail split off where no tyre touches the deck any more."""
    return window_bounds(tyre_x_m.shape[1] - 1, window_steps, contact_step_count(tyre_x_m, deck_length_m))


def part_bounds(samples: int, part_steps: int) -> list[tuple[int, int]]:
    """A window of ``samples`` samples as parts [a, b] (window-relative, inclusive) of at most ``part_steps``
    steps and near-equal length, each part's first sample the previous one's last; 0: one part."""
    steps = max(samples - 1, 0)
    if part_steps <= 0 or steps <= part_steps:
        return [(0, steps)]
    count = -(-steps // part_steps)
    edges = [round(steps * index / count) for index in range(count + 1)]
    return list(zip(edges[:-1], edges[1:]))


def pipeline_part_steps(windows: list[tuple[int, int]], parts: int, min_part_steps: int) -> int:
    """The ``part_steps`` that splits the longest window into ``parts`` parts of at least ``min_part_steps`` steps
    (fewer parts when it is too short; 0: one part per window). Each part has a fixed cost in the nodes, so few
    parts suit them (bench/README.md)."""
    if parts < 1 or min_part_steps < 1:
        raise InputError(f"parts and min_part_steps must be >= 1, got {parts} and {min_part_steps}")
    longest = max((stop - start for start, stop in windows), default=0)
    count = min(parts, longest // min_part_steps)
    return 0 if count <= 1 else -(-longest // count)


class WindowedCoupler:
    """Runs Figure 4's iteration window by window, from the vehicle side."""

    def __init__(self, vehicle: VehicleHalf, bridge: BridgeEndpoint, tyre_x_m: np.ndarray, window_steps: int,
                 tolerance: float, max_iterations: int, deck_length_m: float, part_steps: int = 0):
        if not (tolerance > 0 and np.isfinite(tolerance)):
            raise InputError(f"tolerance must be positive, got {tolerance}")
        if max_iterations < 1:
            raise InputError(f"max_iterations must be at least 1, got {max_iterations}")
        if part_steps < 0:
            raise InputError(f"part_steps must be >= 0 (0: one part per window), got {part_steps}")
        self.vehicle = vehicle
        self.bridge = bridge
        self.tyre_x_m = tyre_x_m
        self.windows = crossing_windows(tyre_x_m, window_steps, deck_length_m)
        self._parts = [part_bounds(stop - start + 1, part_steps) for start, stop in self.windows]
        self.tolerance = tolerance
        self.max_iterations = max_iterations

    def parts(self, window: int) -> list[tuple[int, int]]:
        """The parts of a window (:func:`part_bounds`)."""
        return self._parts[window]

    def _integrate_part(self, window: int, iteration: int, ahead: list, deflection_m: np.ndarray,
                        rate_m_s: np.ndarray) -> None:
        """Step 1 for the next part of ``iteration`` (from the end of the parts in ``ahead``) under the given
        deflection and rate over the part; send its loads to the bridge and keep its response in ``ahead``."""
        start = self.windows[window][0]
        first, last = self.parts(window)[len(ahead)]
        state = ahead[-1].final_state if ahead else None
        response = self.vehicle.solve(start + first, deflection_m, rate_m_s, state)
        self.bridge.send(window, iteration, len(ahead), start + first, self.tyre_x_m[:, start + first : start + last + 1],
                         response.tyre_loads_n)
        ahead.append(response)

    def _solve_window(self, window: int, held_loads_n: np.ndarray):
        """Figure 4's iteration over one window, part by part (module docstring). Returns the converged
        iteration, the vehicle's response, the deflection and rate under the tyres, and the residual."""
        start, stop = self.windows[window]
        parts = self.parts(window)
        for part, (first, last) in enumerate(parts):
            self.bridge.send(window, 0, part, start + first, self.tyre_x_m[:, start + first : start + last + 1],
                             np.repeat(held_loads_n, last - first + 1, axis=1))
        monitor = IterationMonitor(self.tolerance, self.max_iterations, window=window)
        previous, response, ahead, iteration = None, None, [], 0
        while True:
            answers = []
            for part in range(len(parts)):
                answers.append(self.bridge.receive(window, iteration, part))
                if part + 1 < len(parts) and (iteration == 0 or self.bridge.concurrent):
                    self._integrate_part(window, iteration + 1, ahead, *answers[-1])
            deflection = join_samples([deflection for deflection, _ in answers])
            if iteration:
                residual, magnitude = deflection_residual(deflection[:, 1:], previous[:, 1:])
                if monitor.converged(residual, magnitude):
                    rate = join_samples([rate for _, rate in answers])
                    return iteration, response, deflection, rate, residual
            previous = deflection
            for part in range(len(ahead), len(parts)):
                self._integrate_part(window, iteration + 1, ahead, *answers[part])
            response, ahead, iteration = joined_response(ahead), [], iteration + 1

    def run(self, on_commit: Callable[..., None] | None = None) -> CoupledHistory:
        """Solve every window; ``on_commit(window, start, stop, response, deflection, rate)`` after each commit."""
        batch, samples, tyres = self.tyre_x_m.shape
        integrator = self.vehicle.integrator
        history = CoupledHistory(
            vehicle=self.vehicle,
            tyre_loads_n=np.zeros((batch, samples, tyres)),
            deflection_m=np.zeros((batch, samples, tyres)),
            deflection_rate_m_s=np.zeros((batch, samples, tyres)),
            vehicle_states=np.zeros((batch, samples, integrator.vehicle.state_size)),
        )
        first = self.vehicle.solve(0, history.deflection_m[:, :1], history.deflection_rate_m_s[:, :1])
        history.tyre_loads_n[:, 0] = first.tyre_loads_n[:, 0]
        for index, (start, stop) in enumerate(self.windows):
            iterations, response, deflection, rate, residual = self._solve_window(
                index, history.tyre_loads_n[:, start : start + 1]
            )
            self.vehicle.commit(response)
            self.bridge.commit(index, iterations, start, stop)
            first = 0 if index == 0 else 1  # the window's first sample was committed by the previous window
            window = slice(start + first, stop + 1)
            history.tyre_loads_n[:, window] = response.tyre_loads_n[:, first:]
            history.deflection_m[:, window] = deflection[:, first:]
            history.deflection_rate_m_s[:, window] = rate[:, first:]
            history.vehicle_states[:, window] = response.states[:, first:]
            history.iterations += iterations
            history.max_window_iterations = max(history.max_window_iterations, iterations)
            history.max_residual = max(history.max_residual, residual)
            history.windows += 1
            if on_commit is not None:
                on_commit(index, start, stop, response, deflection, rate)
        return history


@dataclass
class CrossingModel:
    """Everything shared by the crossings of one scenario: the deck's modes, the vehicle, sensor points, and
    the static deflection envelope (the AF's denominator)."""

    scenario: Scenario
    bridge_model_name: str
    modal_model: object
    vehicle: object
    points: list[SensorPoint]
    point_shapes: np.ndarray
    static_max_deflection_m: np.ndarray
    tyre_y_m: np.ndarray
    bridge_system: BridgeSystem
    integrator: VehicleIntegrator
    damping_scale: float = 1.0


def build_crossing_model(
    scenario: Scenario,
    bridge_model: str = "plate",
    damping_scale: float = 1.0,
    integration_method: str = "exact",
    extra_points: list[SensorPoint] | None = None,
) -> CrossingModel:
    """Modal model, vehicle, sensor point shapes and the static envelope for a scenario."""
    modal_model = bridge_modal_model(scenario.bridge, bridge_model)
    try:
        vehicle = vehicle_from_config(scenario.vehicle, damping_scale)
    except ValueError as error:
        raise InputError(str(error)) from None
    dt = scenario.solver.time_step_s
    check_time_step(dt, modal_model.modal_frequencies_hz, "the bridge")
    check_time_step(dt, [mode.frequency_hz for mode in vehicle.modal_analysis()], "the vehicle")
    points = scenario.sensor_points + list(extra_points or [])
    point_shapes = modal_model.shapes([p.x_m for p in points], [p.y_m for p in points])
    plan = plan_crossing(scenario, 1.0, vehicle.tyre_x_offsets_m, vehicle.tyre_y_offsets_m)
    static = static_deflection_envelope(
        modal_model, point_shapes, vehicle.tyre_x_offsets_m, plan.tyre_y_m, vehicle.static_tyre_loads_n
    )
    return CrossingModel(
        scenario, bridge_model, modal_model, vehicle, points, point_shapes, static, plan.tyre_y_m,
        BridgeSystem(modal_model, dt, plan.tyre_y_m), VehicleIntegrator(vehicle, dt, integration_method), damping_scale,
    )


@dataclass
class CrossingResult:
    """One crossing: time histories at the samples of its own window (front axle entry to tail end)."""

    model: CrossingModel
    plan: CrossingPlan
    seed: int | None
    times_s: np.ndarray
    tyre_x_m: np.ndarray
    tyre_loads_n: np.ndarray
    deflection_under_tyres_m: np.ndarray
    vehicle_states: np.ndarray
    vehicle_accelerations: np.ndarray
    modal_states: np.ndarray
    modal_forces: np.ndarray
    iterations: int
    max_window_iterations: int
    residual: float
    windows: int

    def point_response(self, point_shapes: np.ndarray | None = None) -> PointResponse:
        """Displacement, velocity and acceleration at the sensor points (or at given shapes (points, M))."""
        shapes = self.model.point_shapes if point_shapes is None else point_shapes
        return point_response(self.model.modal_model, self.modal_states, self.modal_forces, shapes)

    def mode_contributions(self, point_index: int) -> np.ndarray:
        """Phi_k(p) T_k(t) of every mode at one sensor point: (samples, modes) (Figures 11, 12)."""
        count = self.model.modal_model.mode_count
        return self.modal_states[:, :count] * self.model.point_shapes[point_index]

    @property
    def max_dynamic_deflection_m(self) -> np.ndarray:
        """Maximum downward deflection at each sensor point during the crossing window."""
        count = self.model.modal_model.mode_count
        return np.max(-apply_matrix(self.modal_states[:, :count], self.model.point_shapes), axis=0)

    @property
    def amplification_factors(self) -> np.ndarray:
        """AF per point = max downward dynamic / max downward static deflection (§3.2)."""
        return self.max_dynamic_deflection_m / self.model.static_max_deflection_m

    @property
    def contact_loss(self) -> tuple[str, float] | None:
        """The first tyre (name) and time t (s) whose load P_l = -N_l (positive upwards, eq 8) turns upward: the
        tyre would pull the deck up, i.e. it has left the surface, which the linear model cannot represent; None
        while every tyre presses on the road."""
        upward = self.tyre_loads_n > 0.0
        samples = np.flatnonzero(upward.any(axis=1))
        if samples.size == 0:
            return None
        tyre = int(np.argmax(upward[samples[0]]))
        return self.model.vehicle.tyres[tyre].name, float(self.times_s[samples[0]])


def solve_crossings(
    model: CrossingModel,
    speeds_m_s,
    seeds: list[int | None] | None = None,
    road_surface: str | None = None,
    window_steps: int | None = None,
) -> list[CrossingResult]:
    """Solve a batch of crossings in lockstep (same scenario; one speed and road seed each)."""
    scenario = model.scenario
    speeds = np.atleast_1d(np.asarray(speeds_m_s, dtype=float))
    if speeds.size == 0:
        raise InputError("no speeds to simulate")
    for speed in speeds:
        if not (np.isfinite(speed) and speed > 0):
            raise InputError(f"speed must be positive and finite (m/s), got {speed:g}")
    seeds = list(seeds) if seeds is not None else [scenario.road.seed] * speeds.size
    road = scenario.road if road_surface is None else scenario.road.model_copy(update={"surface": road_surface})
    window_steps = scenario.solver.window_steps if window_steps is None else window_steps
    vehicle = model.vehicle
    plans, vehicle_half, tyre_x = prepare_crossings(scenario, model.integrator, speeds, seeds, road)
    steps = plans[0].step_count
    bridge = LocalBridge(BridgeHalf(model.bridge_system, speeds.size, tyre_x), speeds, steps + 1)
    coupler = WindowedCoupler(vehicle_half, bridge, tyre_x, window_steps, scenario.solver.tolerance,
                              scenario.solver.max_iterations, scenario.bridge.length_m)
    history = coupler.run()
    results = []
    for index, (plan, seed) in enumerate(zip(plans, seeds)):
        own = crossing_step_count(scenario, plan.speed_m_s, vehicle.tyre_x_offsets_m) + 1
        results.append(
            CrossingResult(
                model=model,
                plan=plan,
                seed=seed if road.surface == "rough" else None,
                times_s=plan.times_s[:own],
                tyre_x_m=tyre_x[index, :own],
                tyre_loads_n=history.tyre_loads_n[index, :own],
                deflection_under_tyres_m=history.deflection_m[index, :own],
                vehicle_states=history.vehicle_states[index, :own],
                vehicle_accelerations=history.vehicle_accelerations[index, :own],
                modal_states=bridge.modal_states[index, :own],
                modal_forces=bridge.modal_forces[index, :own],
                iterations=history.iterations,
                max_window_iterations=history.max_window_iterations,
                residual=history.max_residual,
                windows=history.windows,
            )
        )
    return results
