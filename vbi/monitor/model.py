"""Everything a timeline's records share (:class:`TimelineModel`): its bridge states, its vehicles and their
motions, the coupled groups they form on the deck, the one road surface under every lane, the ambient load and
the sensor points. Built the same in every task from the timeline alone, so that records computed apart agree.

A *group* is a maximal set of vehicles whose times on the deck (front axle in to rear axle out, on the solver's
steps) overlap: the paper's iteration solves it as one traffic event, from the bridge's state at its first step;
between groups the deck vibrates freely under the ambient load (docs/monitoring.md, "How a record is solved").
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from bridge_sim.ambient import AmbientLoad
from bridge_sim.response import BridgeSystem
from vbi.monitor.schedule import VehicleEvents, vehicle_events
from vbi.monitor.states import BridgeStates
from vbi.monitor.timeline import Timeline
from vbi_common.choices import BRIDGE_MODEL, INTEGRATION_METHOD
from vbi_common.crossing import VehicleMotion, check_time_step, vehicle_motion
from vbi_common.errors import ScenarioError
from vbi_common.scenario import TrafficVehicle
from vehicle_sim.crossing import ROAD_MARGIN_M
from vehicle_sim.integrators import VehicleIntegrator
from vehicle_sim.models import vehicle_from_config
from vehicle_sim.road import RoadSurface, generate_surface, smooth_surface
from vehicle_sim.vehicle import LinearVehicle

#: Longest coupled group [s]: a deck never empty for longer is refused (its whole tyre history is one event).
MAX_GROUP_S = 600.0


@dataclass(frozen=True)
class Group:
    """Vehicles (rows of the vehicle table) coupled on the deck over the solver steps [first_step, last_step]."""

    first_step: int
    last_step: int
    vehicles: tuple[int, ...]


class TimelineModel:
    """A timeline's states, vehicles, groups, road, ambient load and sensor points.

    Parameters
    ----------
    timeline : vbi.monitor.timeline.Timeline
    bridge_model : str
        ``plate`` or ``beam``.
    integration_method : str
        The vehicles' integrator.

    Raises
    ------
    ScenarioError
        A variant the solver's time step cannot resolve, or a deck never empty for longer than
        :data:`MAX_GROUP_S`.
    """

    def __init__(self, timeline: Timeline, bridge_model: str = BRIDGE_MODEL.default,
                 integration_method: str = INTEGRATION_METHOD.default):
        self.timeline = timeline
        self.scenario = timeline.scenario
        self.states = BridgeStates(timeline, bridge_model)
        dt = timeline.time_step_s
        check_time_step(dt, self.states.structure_models[0].modal_frequencies_hz, "the bridge")
        self.vehicles: dict[str, LinearVehicle] = {}
        self.integrators: dict[str, VehicleIntegrator] = {}
        for name, config in timeline.variants.items():
            vehicle = vehicle_from_config(config)
            check_time_step(dt, [mode.frequency_hz for mode in vehicle.modal_analysis()], f"variant {name!r}")
            self.vehicles[name] = vehicle
            self.integrators[name] = VehicleIntegrator(vehicle, dt, integration_method)
        spec = timeline.spec
        start_h = spec.temperature.start_time_of_day_h if spec.temperature is not None else 0.0
        self.events: VehicleEvents = vehicle_events(
            spec.seed, [flow.model_dump() for flow in spec.traffic_flow],
            [vehicle.model_dump() for vehicle in spec.scheduled], spec.duration_s, start_h)
        self.motions = [self._motion(row) for row in range(len(self.events))]
        self.groups = self._groups()
        self.points = self.scenario.sensor_points
        self._bridge_systems: dict[tuple, BridgeSystem] = {}

    def _motion(self, row: int) -> VehicleMotion:
        events = self.events
        variant = str(events.variant[row])
        vehicle = self.vehicles[variant]
        entry = TrafficVehicle.model_construct(
            name=str(events.name[row]), vehicle=self.timeline.variants[variant],
            lane_offset_m=float(events.lane_offset_m[row]), direction=str(events.direction[row]),
            entry_time_s=float(events.entry_time_s[row]), speed_m_s=float(events.speed_m_s[row]))
        return vehicle_motion(self.scenario, entry, vehicle.tyre_x_offsets_m, vehicle.tyre_y_offsets_m)

    def variant(self, row: int) -> str:
        return str(self.events.variant[row])

    def _groups(self) -> list[Group]:
        """The vehicles' deck times on the solver's steps, merged where they overlap."""
        dt = self.timeline.time_step_s
        spans = sorted((int(np.floor(m.entry_time_s / dt + 1e-9)), int(np.ceil(m.exit_time_s / dt - 1e-9)), row)
                       for row, m in enumerate(self.motions))
        groups: list[list] = []
        for first, last, row in spans:
            if groups and first < groups[-1][1]:
                groups[-1][1] = max(groups[-1][1], last)
                groups[-1][2].append(row)
            else:
                groups.append([first, last, [row]])
        longest = int(MAX_GROUP_S / dt)
        for first, last, rows in groups:
            if last - first > longest:
                raise ScenarioError(
                    f"{self.timeline.path}: traffic_flow: the deck is never empty from t = {first * dt:.1f} to "
                    f"{last * dt:.1f} s ({len(rows)} vehicles coupled in one group); at most {MAX_GROUP_S:g} s "
                    "allowed: lower vehicles_per_hour or min_headway_s")
        return [Group(first, last, tuple(rows)) for first, last, rows in groups]

    @cached_property
    def surface(self) -> RoadSurface:
        """The one road under every wheel line of every lane, direction and variant, over the deck and its
        approaches (the scenario's road and seed: a vehicle at a given place sees the same road whenever it
        passes)."""
        road = self.scenario.road
        lines = np.unique(np.concatenate([m.tyre_y_m for m in self.motions])) if self.motions else np.array([0.0])
        lines = lines[::-1]
        reach = max((m.approach_length_m + float(np.ptp(m.tyre_x_offsets_m)) for m in self.motions), default=0.0)
        start = -(reach + ROAD_MARGIN_M)
        length = self.scenario.bridge.length_m + 2 * (reach + ROAD_MARGIN_M)
        if road.surface == "smooth":
            return smooth_surface(start, length, road.sample_spacing_m, lines)
        return generate_surface(road, length, lines, seed=road.seed, start_m=start)

    @cached_property
    def ambient(self) -> AmbientLoad | None:
        """The ambient load's modal forces (:mod:`bridge_sim.ambient`), or None."""
        spec = self.timeline.spec
        if spec.ambient is None:
            return None
        return AmbientLoad(pressure_psd_pa2_per_hz=spec.ambient.pressure_psd_pa2_per_hz,
                           band_hz=tuple(spec.ambient.band_hz), correlation_area_m2=spec.ambient.correlation_area_m2,
                           mass_per_area_kg_m2=self.scenario.bridge.mass_per_area_kg_m2,
                           time_step_s=self.timeline.time_step_s, seed=spec.seed)

    def ambient_forces(self, first_step: int, last_step: int) -> np.ndarray:
        """F_k of the ambient load at steps first..last, (samples, M) (zero without ambient)."""
        count = self.states.mode_count
        if self.ambient is None:
            return np.zeros((last_step - first_step + 1, count))
        return self.ambient.modal_forces(count, first_step, last_step - first_step + 1).T

    def bridge_system(self, interval: int, tyre_y_m: np.ndarray) -> BridgeSystem:
        """The bridge on these tyre lines in the structure of state interval ``interval`` (one per structure and
        lines: groups of the same lanes and variants share its path shapes)."""
        structure = self.states.intervals[interval].structure
        key = (structure, tuple(np.asarray(tyre_y_m, dtype=float)))
        if key not in self._bridge_systems:
            self._bridge_systems[key] = BridgeSystem(self.states.model(interval), self.timeline.time_step_s, tyre_y_m)
        return self._bridge_systems[key]

    def static_axle_loads_n(self, variant: str) -> np.ndarray:
        """The variant's static load per axle (tyres sharing an x offset), front first, N down."""
        vehicle = self.vehicles[variant]
        offsets = vehicle.tyre_x_offsets_m
        axles = np.unique(offsets)[::-1]
        return np.array([vehicle.static_tyre_loads_n[offsets == x].sum() for x in axles])
