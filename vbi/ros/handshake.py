"""The bridge node's side of the handshake (docs/protocol.md, "Status messages", "The road"): what a hello must
fit beyond :func:`vbi.protocol.check_hello` (a single vehicle's speed, the run's road), the run's road as each
vehicle's road message, and the traffic as planned. Plain functions: the node only publishes what they return.
"""

from __future__ import annotations

import numpy as np

from vbi.protocol import ProtocolError
from vbi.ros.lockstep import encode_road
from vbi_common.crossing import TrafficPlan
from vbi_common.scenario import Road
from vbi_common.scenario_limits import MAX_SPEED_M_S, MIN_SPEED_M_S
from vehicle_sim.crossing import traffic_surface


def hello_speed_m_s(vehicle: str, speed) -> float:
    """A single vehicle's speed from its hello; ProtocolError naming the vehicle and the range otherwise."""
    if not (isinstance(speed, (int, float)) and MIN_SPEED_M_S <= speed <= MAX_SPEED_M_S):
        raise ProtocolError(f"vehicle {vehicle!r}: the hello's speed_m_s must be {MIN_SPEED_M_S:g} to "
                            f"{MAX_SPEED_M_S:g} m/s (a scenario with one vehicle), got {speed!r}")
    return float(speed)


def hello_road(vehicle: str, record, scenario_road: Road, run_road: dict | None) -> Road:
    """The road a hello runs on: its ``road`` record (a project vehicle node's) or the scenario's; ProtocolError
    if the record is no road, or not the run's road (``run_road``, the record of :func:`run_road`, once fixed)."""
    if record is None:
        return scenario_road
    try:
        road = Road.model_validate(record)
    except ValueError as error:
        raise ProtocolError(f"vehicle {vehicle!r} sent a road that is not one: {str(error).splitlines()[0]}") from None
    if run_road is not None and road.model_dump(mode="json") != run_road["road"]:
        fixed = run_road["road"]
        raise ProtocolError(f"vehicle {vehicle!r} runs another road than the run's (surface {road.surface}, seed "
                            f"{road.seed}; the run's: {fixed['surface']}, seed {fixed['seed']}): give every vehicle "
                            "the same road and seed")
    return road


def run_road(run_id: str, road: Road, plan: TrafficPlan, tyre_names: dict[str, list[str]], topic: str
             ) -> tuple[dict[str, bytes], dict]:
    """The run's road surface (:func:`vehicle_sim.crossing.traffic_surface`, what every vehicle node builds) as
    each vehicle's road message (:func:`vbi.ros.lockstep.encode_road`: r and dr/dx at the stations, under each of
    its tyres), and the status's ``road`` record."""
    surface = traffic_surface(road, plan, road.seed)
    messages = {}
    for motion in plan.vehicles:
        lines = [surface.line_index(y) for y in motion.tyre_y_m]
        slopes = np.stack([surface.slope(surface.x_m, line) for line in lines], axis=1)
        messages[motion.name] = encode_road(run_id, tyre_names[motion.name], surface.x_m, surface.elevation_m[lines].T,
                                            slopes)
    record = {"road": road.model_dump(mode="json"), "topic": topic, "station_count": int(surface.x_m.size),
              "x_m": [float(surface.x_m[0]), float(surface.x_m[-1])]}
    return messages, record


def traffic_records(plan: TrafficPlan) -> list[dict]:
    """Each vehicle's kinematics as planned: speed, direction, entry time, deck y of its tyres, and the steps it
    drives before sample 0 (its approach)."""
    return [{"name": m.name, "speed_m_s": m.speed_m_s, "direction": "+x" if m.direction > 0 else "-x",
             "entry_time_s": m.entry_time_s, "tyre_y_m": m.tyre_y_m.tolist(),
             "approach_steps": m.approach_steps(plan.start_time_s, plan.time_step_s)} for m in plan.vehicles]
