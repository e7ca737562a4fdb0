"""The vehicles of a scenario (its traffic, or the single vehicle) with their integrators, and the vehicle half
of each in a traffic event: the vehicle side of the crossing model (:class:`vbi.coupling.CrossingModel`), a
vehicle node's whole model. No bridge here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vbi_common.choices import INTEGRATION_METHOD
from vbi_common.crossing import TrafficPlan, VehicleMotion, check_time_step, vehicle_motion
from vbi_common.errors import InputError
from vbi_common.scenario import Scenario, TrafficVehicle
from vehicle_sim.crossing import VehicleHalf
from vehicle_sim.integrators import VehicleIntegrator
from vehicle_sim.models import vehicle_from_config
from vehicle_sim.road import RoadSurface
from vehicle_sim.vehicle import LinearVehicle


@dataclass
class TrafficModel:
    """The vehicles of a scenario (its traffic, or the single vehicle) with their integrators: what the vehicle
    halves need, a vehicle node's whole model (:func:`build_traffic_model`)."""

    scenario: Scenario
    vehicles: list[LinearVehicle]
    integrators: list[VehicleIntegrator]
    damping_scale: float

    @property
    def vehicle(self) -> LinearVehicle:
        """The only vehicle (a scenario with ``vehicle:`` or a traffic of one); InputError for several."""
        if len(self.vehicles) != 1:
            raise InputError(f"the scenario's traffic has {len(self.vehicles)} vehicles, not one")
        return self.vehicles[0]

    @property
    def has_traffic(self) -> bool:
        """Whether the scenario gives a ``traffic:`` (else one ``vehicle:``)."""
        return self.scenario.traffic is not None

    def traffic(self, speed_m_s: float | None = None) -> list[TrafficVehicle]:
        """The scenario's vehicles with their kinematics (the single vehicle at ``speed_m_s``)."""
        return self.scenario.vehicles(speed_m_s)

    def motions(self, speed_m_s: float | None = None) -> list[VehicleMotion]:
        """Every vehicle's motion over the deck (the single vehicle at ``speed_m_s``), in traffic order."""
        return [vehicle_motion(self.scenario, entry, vehicle.tyre_x_offsets_m, vehicle.tyre_y_offsets_m)
                for entry, vehicle in zip(self.traffic(speed_m_s), self.vehicles)]

    def tyre_names(self) -> list[str]:
        """``vehicle/tyre`` of every tyre, in the order of the arrays."""
        return [f"{entry.name}/{tyre.name}" for entry, vehicle in zip(self.traffic(1.0), self.vehicles)
                for tyre in vehicle.tyres]

    def vehicle_half(self, index: int, plan: TrafficPlan, surface: RoadSurface) -> VehicleHalf:
        """The vehicle half of one vehicle in a traffic event.

        Parameters
        ----------
        index : int
            The vehicle's place in the traffic.
        plan : vbi_common.crossing.TrafficPlan
            The event's samples and every vehicle's motion.
        surface : vehicle_sim.road.RoadSurface
            The event's road (:func:`vehicle_sim.crossing.traffic_surface`), one for all vehicles.

        Returns
        -------
        vehicle_sim.crossing.VehicleHalf
            The vehicle on the road under its tyres, in the state it reaches over its approach.
        """
        return VehicleHalf.on_surfaces(self.integrators[index], [plan], index, [surface])


def build_traffic_model(scenario: Scenario, damping_scale: float = 1.0,
                        integration_method: str = INTEGRATION_METHOD.default) -> TrafficModel:
    """The scenario's vehicles and their integrators.

    Parameters
    ----------
    scenario : vbi_common.scenario.Scenario
        The scenario (its ``vehicle:`` or ``traffic:``).
    damping_scale : float
        Every vehicle's damping times this.
    integration_method : str
        ``exact`` or ``rk4`` (:data:`vehicle_sim.integrators.METHODS`).

    Returns
    -------
    TrafficModel

    Raises
    ------
    InputError
        For a vehicle its configuration cannot build, or whose fastest mode ``solver.time_step_s`` cannot
        resolve.
    """
    try:
        vehicles = [vehicle_from_config(entry.vehicle, damping_scale) for entry in scenario.vehicles(1.0)]
    except ValueError as error:
        raise InputError(str(error)) from None
    dt = scenario.solver.time_step_s
    for entry, vehicle in zip(scenario.vehicles(1.0), vehicles):
        what = "the vehicle" if scenario.traffic is None else f"vehicle {entry.name!r}"
        check_time_step(dt, [mode.frequency_hz for mode in vehicle.modal_analysis()], what)
    integrators = [VehicleIntegrator(vehicle, dt, integration_method) for vehicle in vehicles]
    return TrafficModel(scenario, vehicles, integrators, damping_scale)


def first_contact_loss(tyre_loads_n: np.ndarray) -> tuple[int, int] | None:
    """Where a tyre load P_l = -N_l (positive upwards, eq 8) first turns upward: the tyre would pull the deck up,
    i.e. it has left the surface, which the linear model cannot represent.

    Parameters
    ----------
    tyre_loads_n : numpy.ndarray
        P, (samples, tyres).

    Returns
    -------
    (int, int) or None
        The row and tyre (column) of the first upward load; None while every tyre presses on the road.
    """
    upward = tyre_loads_n > 0.0
    samples = np.flatnonzero(upward.any(axis=1))
    if samples.size == 0:
        return None
    return int(samples[0]), int(np.argmax(upward[samples[0]]))
