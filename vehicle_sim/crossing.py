"""The vehicle half of Figure 4: given the deck deflection and its rate under each tyre, integrate a vehicle
and return its tyre loads.

The contact input of tyre l is u_l = w(x_l, t) + r_l(x_l) (eq 15) and its rate
u_l' = d/dt w(x_l(t), t) + (dx_l/dt) dr_l/dx (the convective road term). The road terms are fixed by the surface
and the kinematics, so they are computed once per crossing; only the deflection changes between iterations.
Every wheel line of every vehicle reads one road surface (:func:`vehicle_sim.road.generate_surface`).
"""

from __future__ import annotations

import numpy as np

from vbi_common.crossing import TrafficPlan, VehicleMotion
from vbi_common.errors import InputError, ScenarioError
from vbi_common.scenario import Road
from vehicle_sim.integrators import VehicleIntegrator, VehicleResponse
from vehicle_sim.road import RoadSurface, generate_surface, smooth_surface, surface_from_profile
from vehicle_sim.road_profile import load_profile_csv

ROAD_MARGIN_M = 5.0


def _distance_range_m(motion: VehicleMotion, plan: TrafficPlan, end_time_s: float) -> tuple[float, float]:
    """The distances past the entry end a vehicle's tyres run over: from the start of its approach to
    ``end_time_s``."""
    offsets = motion.tyre_x_offsets_m
    first = min(-motion.front_m - motion.approach_length_m, float(motion.travelled_m(plan.start_time_s)))
    return first + offsets.min(), float(motion.travelled_m(end_time_s)) + offsets.max()


def _deck_range_m(motion: VehicleMotion, low: float, high: float) -> tuple[float, float]:
    return (low, high) if motion.direction > 0 else (motion.deck_length_m - high, motion.deck_length_m - low)


def road_extent_m(plan: TrafficPlan) -> tuple[float, float]:
    """The stretch of road (deck x) a traffic event touches, approaches and tail included (plus a margin)."""
    ranges = []
    for motion in plan.vehicles:
        low, high = _distance_range_m(motion, plan, plan.times_s[-1])
        ranges.append(_deck_range_m(motion, low - ROAD_MARGIN_M, high + ROAD_MARGIN_M))
    return min(low for low, _ in ranges), max(high for _, high in ranges)


def check_surface_covers(surface: RoadSurface, plan: TrafficPlan, road: Road) -> None:
    """A measured profile must cover every station the tyres run over (beyond it the road would be taken as
    flat), else ScenarioError naming road.profile_csv, the covered and the needed range."""
    own_end_s = plan.start_time_s + plan.own_step_count * plan.time_step_s
    for motion in plan.vehicles:
        low, high = _distance_range_m(motion, plan, own_end_s)
        start, end = _deck_range_m(motion, low, high)
        if surface.x_m[0] <= start and surface.x_m[-1] >= end:
            continue
        speed = f"at {motion.speed_m_s:g} m/s"
        raise ScenarioError(
            f"{road.profile_csv}: road.profile_csv: covers x = {surface.x_m[0]:g} to {surface.x_m[-1]:g} m, the "
            f"crossing {speed} runs its tyres over x = {start:.4g} to {end:.4g} m (approach, deck and "
            "free-vibration tail); the profile must cover that range"
        )


def traffic_surface(road: Road, plan: TrafficPlan, seed: int | None) -> RoadSurface:
    """The one road surface of a traffic event, over every wheel line of every vehicle: smooth, generated
    (rough, seeded) or a measured two-track profile (for at most two wheel lines)."""
    lines = np.unique(plan.tyre_y_m)[::-1]
    start, end = road_extent_m(plan)
    if road.surface == "smooth":
        return smooth_surface(start, end - start, road.sample_spacing_m, lines)
    if road.surface == "rough":
        return generate_surface(road, end - start, lines, seed=seed, start_m=start)
    if lines.size > 2:
        raise InputError(f"road.profile_csv gives two wheel tracks; the traffic runs on {lines.size} wheel lines "
                         "(use road.surface rough or smooth)")
    surface = surface_from_profile(load_profile_csv(road.profile_csv), lines[0], lines[-1])
    check_surface_covers(surface, plan, road)
    return surface


def road_input(surface: RoadSurface, motion: VehicleMotion, times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """r_l(t) and (dx_l/dt) dr_l/dx under each tyre of one vehicle at the given times: (samples, tyres) each."""
    x = motion.tyre_x_m(times_s)
    elevation = np.empty_like(x)
    rate = np.empty_like(x)
    for tyre, y in enumerate(motion.tyre_y_m):
        line = surface.line_index(y)
        elevation[:, tyre] = surface.elevation(x[:, tyre], line)
        rate[:, tyre] = motion.tyre_speed_m_s * surface.slope(x[:, tyre], line)
    return elevation, rate


class VehicleHalf:
    """Owns one vehicle, the road under its tyres and its committed state, for a batch of traffic events;
    solves windows of the iteration."""

    def __init__(self, integrator: VehicleIntegrator, road_elevation_m: np.ndarray, road_rate_m_s: np.ndarray,
                 initial_state: np.ndarray):
        self.integrator = integrator
        self.road_elevation_m = road_elevation_m
        self.road_rate_m_s = road_rate_m_s
        self.state = np.array(initial_state, dtype=float)

    @classmethod
    def on_surfaces(cls, integrator: VehicleIntegrator, plans: list[TrafficPlan], vehicle: int,
                    surfaces: list[RoadSurface]) -> VehicleHalf:
        """Vehicle ``vehicle`` of a batch of events (one plan and surface each, equal sample counts), each
        starting in the state of :func:`approach_state`."""
        elevations, rates, states = [], [], []
        for plan, surface in zip(plans, surfaces):
            motion = plan.vehicles[vehicle]
            elevation, rate = road_input(surface, motion, plan.times_s)
            elevations.append(elevation)
            rates.append(rate)
            states.append(approach_state(integrator, surface, motion, plan))
        return cls(integrator, np.stack(elevations), np.stack(rates), np.concatenate(states))

    @property
    def batch(self) -> int:
        return self.road_elevation_m.shape[0]

    def solve(self, start: int, deflection_m: np.ndarray, deflection_rate_m_s: np.ndarray,
              initial_state: np.ndarray | None = None) -> VehicleResponse:
        """Vehicle response over samples start..start+S-1 from the committed state at ``start``, or from
        ``initial_state`` (batch, 2n) there."""
        stop = start + deflection_m.shape[1]
        displacement = deflection_m + self.road_elevation_m[:, start:stop]
        velocity = deflection_rate_m_s + self.road_rate_m_s[:, start:stop]
        state = self.state if initial_state is None else initial_state
        return self.integrator.simulate(displacement, velocity, initial_state=state)

    def accelerations(self, states: np.ndarray, deflection_m: np.ndarray,
                      deflection_rate_m_s: np.ndarray) -> np.ndarray:
        """q'' at the crossing's samples from states and the deflection (and rate) under the tyres there."""
        samples = states.shape[1]
        inputs = np.concatenate([deflection_m + self.road_elevation_m[:, :samples],
                                 deflection_rate_m_s + self.road_rate_m_s[:, :samples]], axis=2)
        return self.integrator.accelerations(states, inputs)

    def commit(self, response: VehicleResponse) -> None:
        self.state = response.final_state.copy()


def approach_state(integrator: VehicleIntegrator, surface: RoadSurface, motion: VehicleMotion,
                   plan: TrafficPlan) -> np.ndarray:
    """State at the window's first sample (1, 2n): the vehicle starts at its approach's first sample in static
    equilibrium on the road under its tyres there (:meth:`VehicleIntegrator.equilibrium_state`, the deck at rest)
    and drives over the approach; with no approach it starts so at the window's first sample."""
    steps = motion.approach_steps(plan.start_time_s, plan.time_step_s)
    if integrator.vehicle.state_size == 0:
        return integrator.initial_state(1)
    times = plan.start_time_s + plan.time_step_s * np.arange(-steps, 1)
    elevation, rate = road_input(surface, motion, times)
    start = integrator.equilibrium_state(elevation[:1], rate[:1])
    if steps == 0:
        return start
    return integrator.simulate(elevation, rate, initial_state=start).final_state

