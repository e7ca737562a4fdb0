"""The run a bridge node drives, transport-free: the handshake that admits the vehicles (docs/protocol.md, "Status
messages"), the run's plan (the traffic's kinematics, the windows), the protocol's session over it, the virtual
sensors and the static envelope of the AF, and the statistics it reports.

The ROS bridge node (:mod:`vbi.ros.bridge_node`) plans one :class:`BridgeRun` per run and only moves its messages
and samples over topics. No ROS import.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from vbi.bridge_session import BridgeSession, SessionStatistics
from vbi.coupling import CrossingModel, static_envelope
from vbi.measurement import PointSensors, point_maxima
from vbi.protocol import Hello, ProtocolError, check_hello, crossing_windows
from vbi_common.crossing import TrafficPlan, plan_traffic
from vbi_common.scenario import Road, Scenario, SensorPoint
from vbi_common.scenario_limits import MAX_SPEED_M_S, MIN_SPEED_M_S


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

    def planned_record(self, deck_length_m: float) -> dict:
        """The run as planned, for the bridge's status (docs/protocol.md): its timing, the deck's length and the
        traffic (:func:`traffic_records`)."""
        plan = self.plan
        return {"time_step_s": plan.time_step_s, "start_time_s": plan.start_time_s, "step_count": plan.step_count,
                "deck_length_m": deck_length_m, "traffic": traffic_records(plan)}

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
        The session's consumer of each commit's new samples (a :class:`vbi.bridge_session.BridgeCommit`).

    Returns
    -------
    BridgeRun
    """
    scenario = model.scenario
    motions = model.motions(speed_m_s)
    plan = plan_traffic(scenario, motions)
    tyre_x = plan.tyre_x_m()
    windows = crossing_windows(tyre_x, scenario.solver.window_steps, scenario.bridge.length_m)
    session = BridgeSession(
        run_id, scenario_hash, model.bridge_system, tyre_x, plan.tyre_speed_m_s(),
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


def hello_speed_m_s(vehicle: str, speed) -> float:
    """A single vehicle's speed from its hello; ProtocolError naming the vehicle and the range otherwise."""
    if not (isinstance(speed, (int, float)) and MIN_SPEED_M_S <= speed <= MAX_SPEED_M_S):
        raise ProtocolError(f"vehicle {vehicle!r}: the hello's speed_m_s must be {MIN_SPEED_M_S:g} to "
                            f"{MAX_SPEED_M_S:g} m/s (a scenario with one vehicle), got {speed!r}")
    return float(speed)


def hello_road(vehicle: str, record, scenario_road: Road, run_road: dict | None) -> Road:
    """The road a hello runs on: its ``road`` record (a project vehicle node's) or the scenario's; ProtocolError
    if the record is no road, or not the run's road (``run_road``, the record of
    :func:`vbi.ros.handshake.run_road`, once fixed)."""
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


def traffic_records(plan: TrafficPlan) -> list[dict]:
    """Each vehicle's kinematics as planned: speed, direction, entry time, deck y of its tyres, and the steps it
    drives before sample 0 (its approach)."""
    return [{"name": m.name, "speed_m_s": m.speed_m_s, "direction": "+x" if m.direction > 0 else "-x",
             "entry_time_s": m.entry_time_s, "tyre_y_m": m.tyre_y_m.tolist(),
             "approach_steps": m.approach_steps(plan.start_time_s, plan.time_step_s)} for m in plan.vehicles]


class BridgeHandshake:
    """The bridge's side of the handshake: each vehicle's hello checked against the run; the first valid one plans
    the run (``plan(speed_m_s)``; a single vehicle at the speed of its hello) and fixes its road
    (``fix_road(road)``, which returns the road's record); a hello with initial loads joins its vehicle.

    Attributes
    ----------
    run : BridgeRun or None
        The run, once planned.
    road : dict or None
        The run's road record, once fixed.
    rejected : dict
        Per vehicle, the reason its last hello was rejected.
    """

    def __init__(self, scenario: Scenario, scenario_hash: str, vehicle_names: list[str],
                 tyre_names: dict[str, list[str]], plan: Callable[[float | None], BridgeRun],
                 fix_road: Callable[[Road], dict]):
        self.scenario, self.scenario_hash = scenario, scenario_hash
        self.vehicle_names, self.tyre_names = vehicle_names, tyre_names
        self._plan, self._fix_road = plan, fix_road
        self.run: BridgeRun | None = None
        self.road: dict | None = None
        self.rejected: dict[str, str] = {}

    def plan_traffic(self) -> None:
        """Plan the run of a scenario's traffic (its vehicles' speeds are the scenario's)."""
        self.run = self._plan(None)

    def admit(self, hello: Hello, status: dict) -> str:
        """What a hello of this run does.

        Parameters
        ----------
        hello : Hello
            The decoded hello.
        status : dict
            Its status: ``speed_m_s`` and ``road`` (optional) as the vehicle sent them.

        Returns
        -------
        str
            ``"unknown_vehicle"`` (to be dropped), ``"joined_before"`` (ignored), ``"plan_request"`` (no initial
            loads: the run is planned and its road fixed) or ``"joined"``.

        Raises
        ------
        ProtocolError
            If the hello does not fit the run (the run goes on waiting).
        """
        if hello.vehicle not in self.vehicle_names:
            return "unknown_vehicle"
        if self.run is not None and hello.vehicle in self.run.session.joined:
            return "joined_before"
        check_hello(hello, self.scenario_hash, tuple(self.tyre_names[hello.vehicle]))
        road = hello_road(hello.vehicle, status.get("road"), self.scenario.road, self.road)
        if self.run is None:
            self.run = self._plan(None if self.scenario.traffic is not None else
                                  hello_speed_m_s(hello.vehicle, status.get("speed_m_s")))
        elif self.scenario.traffic is None and status.get("speed_m_s") != self.run.speed_m_s:
            raise ProtocolError(f"vehicle {hello.vehicle!r} gives speed_m_s {status.get('speed_m_s')!r}, the run "
                                f"was planned at {self.run.speed_m_s:g} m/s")
        if self.road is None:
            self.road = self._fix_road(road)
        if hello.initial_loads_n is not None:
            self.run.session.join(hello)
        self.rejected.pop(hello.vehicle, None)
        return "plan_request" if hello.initial_loads_n is None else "joined"

    def reject(self, vehicle: str, reason: str) -> bool:
        """Note that a hello of ``vehicle`` was rejected for ``reason``; whether that reason is new for it."""
        new = self.rejected.get(vehicle) != reason
        self.rejected[vehicle] = reason
        return new
