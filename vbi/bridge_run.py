"""The run a bridge node drives, transport-free: its plan (the traffic's kinematics, the windows), the protocol's
session over it, the virtual sensors and the static envelope of the AF, and the statistics it reports.

The ROS bridge node (:mod:`vbi.ros.bridge_node`) plans one :class:`BridgeRun` per run and only moves its messages
and samples over topics. No ROS import.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from bridge_sim.response import BridgeHalf
from vbi.coupling import CrossingModel, static_envelope
from vbi.measurement import PointSensors, point_maxima
from vbi.protocol import BridgeSession, SessionStatistics, crossing_windows
from vbi_common.crossing import TrafficPlan, plan_traffic
from vbi_common.scenario import SensorPoint


@dataclass
class BridgeRun:
    """One run of the bridge half (Figure 4).

    Attributes
    ----------
    plan : TrafficPlan
        The traffic's kinematics and the run's timing.
    windows : list of (int, int)
        The windows [start, stop] of the iteration.
    speed_m_s : float or None
        A single vehicle's speed (from its hello); None for a scenario's traffic.
    session : BridgeSession
        The protocol's bridge side over the plan.
    sensors : PointSensors
        The virtual sensors and the running deflection maxima.
    static_deflection_m : numpy.ndarray
        Per sensor point, the maximum static deflection (m, down), the AF's denominator.
    answered : bool
        Whether a vehicle has answered yet (its first answer may take its start-up time).
    """

    plan: TrafficPlan
    windows: list[tuple[int, int]]
    speed_m_s: float | None
    session: BridgeSession
    sensors: PointSensors
    static_deflection_m: np.ndarray
    answered: bool = False

    def points(self, points: Sequence[SensorPoint]) -> list[dict]:
        """The per-point maxima and AF of the samples committed so far (:func:`vbi.measurement.point_maxima`)."""
        return point_maxima(points, self.static_deflection_m, self.sensors.max_deflection_m)


def plan_bridge_run(model: CrossingModel, speed_m_s: float | None, run_id: str, scenario_hash: str,
                    tyre_names: dict[str, list[str]], window_parts: int, includes_gravity: bool,
                    on_commit: Callable) -> BridgeRun:
    """Plan a run of ``model``'s scenario: the traffic's kinematics (a single vehicle at ``speed_m_s``), the
    windows, the session, the sensors and the static envelope.

    Parameters
    ----------
    model : CrossingModel
        The crossing model of the scenario the bridge loaded.
    speed_m_s : float or None
        A single vehicle's speed; None for a scenario's traffic.
    run_id, scenario_hash : str
        The run's identity, as in every message.
    tyre_names : dict
        Each vehicle's tyre names.
    window_parts : int
        Parts each window's deflection is sent in.
    includes_gravity : bool
        Whether the accelerometers measure a + g.
    on_commit : callable
        The session's consumer of committed windows.

    Returns
    -------
    BridgeRun
    """
    scenario = model.scenario
    motions = model.motions(speed_m_s)
    plan = plan_traffic(scenario, motions)
    tyre_x = plan.tyre_x_m()[None]
    windows = crossing_windows(tyre_x, scenario.solver.window_steps, scenario.bridge.length_m)
    session = BridgeSession(
        run_id, scenario_hash, BridgeHalf(model.bridge_system, 1, tyre_x), tyre_x, plan.tyre_speed_m_s(),
        [motion.name for motion in motions], plan.tyre_slices, windows, scenario.solver.tolerance,
        scenario.solver.max_iterations, on_commit=on_commit, window_parts=window_parts,
        deck_length_m=scenario.bridge.length_m, tyre_names=tyre_names)
    sensors = PointSensors.for_run(scenario, plan.own_step_count, plan.step_count, includes_gravity)
    return BridgeRun(plan, windows, speed_m_s, session, sensors, static_envelope(model, motions))


def run_statistics(statistics: SessionStatistics | None, lockstep_wall_s: float | None) -> dict:
    """The iteration's statistics as the bridge reports them (zeros before a session).

    Parameters
    ----------
    statistics : SessionStatistics or None
        The session's.
    lockstep_wall_s : float or None
        The wall time of the lockstep, once finished.

    Returns
    -------
    dict
        ``windows``, ``iterations``, ``max_window_iterations``, ``residual``, ``superseded``, ``lockstep_wall_s``.
    """
    statistics = statistics or SessionStatistics()
    return {"windows": statistics.windows, "iterations": statistics.iterations,
            "max_window_iterations": statistics.max_window_iterations, "residual": statistics.max_residual,
            "superseded": statistics.superseded, "lockstep_wall_s": lockstep_wall_s}
