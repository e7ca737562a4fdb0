"""The vehicle half of Figure 4: given the deck deflection and its rate under each tyre, integrate the vehicle
and return the tyre loads.

The contact input of tyre l is u_l = w(x_l, t) + r_l(x_l) (eq 15) and its rate
u_l' = d/dt w(x_l(t), t) + V dr_l/dx (the convective road term). The road terms are fixed by the profile and
the kinematics, so they are computed once per crossing; only the deflection changes between iterations.
"""

from __future__ import annotations

import numpy as np

from vbi_common.crossing import CrossingPlan, crossing_step_count, plan_crossing
from vbi_common.errors import ScenarioError
from vbi_common.scenario import Road, Scenario
from vehicle_sim.integrators import VehicleIntegrator, VehicleResponse
from vehicle_sim.road import RoadProfile, road_profile

ROAD_MARGIN_M = 5.0


def tyre_range_m(plan: CrossingPlan, step_count: int) -> tuple[float, float]:
    """The stretch of road the tyres run over from the start of the approach to sample ``step_count``."""
    approach_s = approach_steps(plan) * plan.time_step_s
    start = plan.reference_x_m(-approach_s) + plan.tyre_x_offsets_m.min()
    end = plan.reference_x_m(step_count * plan.time_step_s) + plan.tyre_x_offsets_m.max()
    return float(start), float(end)


def road_extent_m(plan: CrossingPlan) -> tuple[float, float]:
    """The stretch of road a crossing touches, approach and tail included (plus a margin)."""
    start = plan.reference_start_m - plan.approach_length_m + plan.tyre_x_offsets_m.min() - ROAD_MARGIN_M
    end = plan.reference_x_m(plan.times_s[-1]) + plan.tyre_x_offsets_m.max() + ROAD_MARGIN_M
    return float(start), float(end)


def check_profile_covers(profile: RoadProfile, plan: CrossingPlan, step_count: int, road: Road) -> None:
    """A measured profile must cover every station the tyres run over (beyond it the road would be taken as
    flat), else ScenarioError naming road.profile_csv, the covered and the needed range."""
    start, end = tyre_range_m(plan, step_count)
    if profile.x_m[0] <= start and profile.x_m[-1] >= end:
        return
    raise ScenarioError(
        f"{road.profile_csv}: road.profile_csv: covers x = {profile.x_m[0]:g} to {profile.x_m[-1]:g} m, the crossing "
        f"at {plan.speed_m_s:g} m/s runs its tyres over x = {start:.4g} to {end:.4g} m (approach, deck and "
        "free-vibration tail); the profile must cover that range"
    )


def road_input(profile: RoadProfile, plan: CrossingPlan, times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """r_l(t) and V dr_l/dx under each tyre at the given times: (samples, tyres) each."""
    x = plan.reference_x_m(times_s)[:, None] + plan.tyre_x_offsets_m[None, :]
    elevation = np.empty_like(x)
    rate = np.empty_like(x)
    for tyre, track in enumerate(plan.tyre_tracks()):
        elevation[:, tyre] = profile.elevation(x[:, tyre], track)
        rate[:, tyre] = plan.speed_m_s * profile.slope(x[:, tyre], track)
    return elevation, rate


class VehicleHalf:
    """Owns the vehicle, the road under its tyres and its committed state; solves windows of the iteration."""

    def __init__(self, integrator: VehicleIntegrator, road_elevation_m: np.ndarray, road_rate_m_s: np.ndarray,
                 initial_state: np.ndarray):
        self.integrator = integrator
        self.road_elevation_m = road_elevation_m
        self.road_rate_m_s = road_rate_m_s
        self.state = np.array(initial_state, dtype=float)

    @classmethod
    def for_crossings(cls, integrator: VehicleIntegrator, plans: list[CrossingPlan], profiles: list[RoadProfile]):
        """A batch of crossings (one plan and road each, equal sample counts), each starting in the dynamic state
        reached over its approach length from static equilibrium."""
        elevations, rates, states = [], [], []
        for plan, profile in zip(plans, profiles):
            elevation, rate = road_input(profile, plan, plan.times_s)
            elevations.append(elevation)
            rates.append(rate)
            states.append(approach_state(integrator, profile, plan))
        return cls(integrator, np.stack(elevations), np.stack(rates), np.concatenate(states))

    @property
    def batch(self) -> int:
        return self.road_elevation_m.shape[0]

    def solve(self, start: int, deflection_m: np.ndarray, deflection_rate_m_s: np.ndarray,
              initial_state: np.ndarray | None = None) -> VehicleResponse:
        """Vehicle response over samples start..start+S-1 from the committed state at ``start``, or from
        ``initial_state`` (batch, 2n) there (a window's later parts start from the previous part's end)."""
        stop = start + deflection_m.shape[1]
        displacement = deflection_m + self.road_elevation_m[:, start:stop]
        velocity = deflection_rate_m_s + self.road_rate_m_s[:, start:stop]
        state = self.state if initial_state is None else initial_state
        return self.integrator.simulate(displacement, velocity, initial_state=state)

    def accelerations(self, states: np.ndarray, deflection_m: np.ndarray, deflection_rate_m_s: np.ndarray) -> np.ndarray:
        """q'' at the crossing's samples from states and the deflection (and rate) under the tyres there."""
        samples = states.shape[1]
        inputs = np.concatenate([deflection_m + self.road_elevation_m[:, :samples],
                                 deflection_rate_m_s + self.road_rate_m_s[:, :samples]], axis=2)
        return self.integrator.accelerations(states, inputs)

    def commit(self, response: VehicleResponse) -> None:
        self.state = response.final_state.copy()


def approach_steps(plan: CrossingPlan) -> int:
    """Steps driven over the approach length before t = 0."""
    return int(np.ceil(plan.approach_length_m / (plan.speed_m_s * plan.time_step_s)))


def approach_state(integrator: VehicleIntegrator, profile: RoadProfile, plan: CrossingPlan) -> np.ndarray:
    """State at t = 0 after driving the approach length on the road from static equilibrium (1, 2n)."""
    start = integrator.initial_state(1)
    if plan.approach_length_m <= 0 or integrator.vehicle.state_size == 0:
        return start
    steps = approach_steps(plan)
    times = plan.time_step_s * np.arange(-steps, 1)
    elevation, rate = road_input(profile, plan, times)
    return integrator.simulate(elevation, rate, initial_state=start).final_state


def prepare_crossings(
    scenario: Scenario, integrator: VehicleIntegrator, speeds_m_s: np.ndarray, seeds: list[int | None], road: Road
) -> tuple[list[CrossingPlan], VehicleHalf, np.ndarray]:
    """Plans (padded to the longest crossing), roads and the vehicle half of a batch of crossings; also the
    tyre positions (batch, samples, tyres)."""
    vehicle = integrator.vehicle
    steps = max(crossing_step_count(scenario, speed, vehicle.tyre_x_offsets_m) for speed in speeds_m_s)
    plans = [
        plan_crossing(scenario, speed, vehicle.tyre_x_offsets_m, vehicle.tyre_y_offsets_m, steps) for speed in speeds_m_s
    ]
    profiles = []
    for plan, seed in zip(plans, seeds):
        start, end = road_extent_m(plan)
        profiles.append(road_profile(road, end - start, vehicle.track_width_m, start_m=start, seed=seed))
        if road.surface == "csv":
            own_steps = crossing_step_count(scenario, plan.speed_m_s, vehicle.tyre_x_offsets_m)
            check_profile_covers(profiles[-1], plan, own_steps, road)
    tyre_x = np.stack([plan.tyre_x_m() for plan in plans])
    return plans, VehicleHalf.for_crossings(integrator, plans, profiles), tyre_x
