"""The bridge node's side of the handshake on ROS topics (docs/protocol.md, "The road"): the run's road as each
vehicle's road message. The handshake's decisions are transport-free (:class:`vbi.bridge_run.BridgeHandshake`);
the node only publishes what :func:`run_road` returns.
"""

from __future__ import annotations

import numpy as np

from vbi.ros.lockstep import encode_road
from vbi_common.crossing import TrafficPlan
from vbi_common.scenario import Road
from vehicle_sim.crossing import traffic_surface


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
