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

from bridge_sim.response import point_response
from vbi.bridge_session import BridgeCommit, BridgeSession, SessionStatistics
from vbi.coupling import CrossingModel, build_crossing_model, static_envelope
from vbi.ground_truth import modal_ground_truth
from vbi.measurement import PointSensors, SensorSamples, point_maxima, points_table
from vbi.protocol import Hello, ProtocolError, check_hello, crossing_windows
from vbi_common.constants import GRAVITY_M_S2
from vbi_common.crossing import TrafficPlan, plan_traffic
from vbi_common.node_parameters import check_suite_points
from vbi_common.scenario import Road, Scenario, SensorPoint, load_scenario, with_overrides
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
    model : CrossingModel
        The crossing model the run is planned on.
    answered : bool
        Whether a vehicle has answered yet (its first answer may take its start-up time).
    """

    plan: TrafficPlan
    windows: list[tuple[int, int]]
    speed_m_s: float | None
    session: BridgeSession
    sensors: PointSensors
    static_deflection_m: np.ndarray
    model: CrossingModel
    answered: bool = False

    def accepted_record(self, includes_gravity: bool) -> dict:
        """What the bridge's accepted status says of the run (docs/protocol.md): its window, the single vehicle's
        speed, g and whether the accelerometers measure a + g, the modal ground truth
        (:func:`vbi.ground_truth.modal_ground_truth`)."""
        model = self.model
        return {"window_steps": model.scenario.solver.window_steps, "speed_m_s": self.speed_m_s,
                "gravity_m_s2": GRAVITY_M_S2, "bridge_acceleration_includes_gravity": includes_gravity,
                "ground_truth": modal_ground_truth(model.modal_model, model.scenario.sensor_points,
                                                   model.bridge_model_name)}

    def on_loads(self, message) -> list | None:
        """The session's answer to a vehicle's loads (:meth:`vbi.bridge_session.BridgeSession.on_loads`), or None if it
        did not use them (dropped, or nothing to say before the run); a used answer marks the run ``answered``."""
        session = self.session
        dropped = sum(session.dropped.values())
        outgoing = session.on_loads(message)
        if sum(session.dropped.values()) > dropped or not (outgoing or session.state == "running"):
            return None
        self.answered = True
        return outgoing

    def planned_record(self, deck_length_m: float) -> dict:
        """The run as planned, for the bridge's status (docs/protocol.md): its timing, the deck's length and the
        traffic (:func:`traffic_records`)."""
        plan = self.plan
        return {"time_step_s": plan.time_step_s, "start_time_s": plan.start_time_s, "step_count": plan.step_count,
                "deck_length_m": deck_length_m, "traffic": traffic_records(plan)}

    @staticmethod
    def commit_rows(commits: list[BridgeCommit]) -> list[dict]:
        """The new samples of committed windows, as rows to measure (:meth:`measure`) in slices."""
        return [{"samples": commit.samples, "states": commit.modal_states, "forces": commit.modal_forces}
                for commit in commits]

    def measure(self, rows: dict) -> SensorSamples:
        """What the sensors measure of committed rows (:meth:`commit_rows`): the points' response (eq 2) at their
        samples, through :meth:`vbi.measurement.PointSensors.observe`."""
        response = point_response(self.model.modal_model, rows["states"], rows["forces"], self.model.point_shapes)
        return self.sensors.observe(rows["samples"], response)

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
    return BridgeRun(plan, windows, speed_m_s, session, sensors, static_envelope(model, motions), model)


def run_statistics(session: BridgeSession | None, lockstep_wall_s: float | None) -> dict:
    """The iteration's statistics as the bridge reports them (zeros before a session).

    Parameters
    ----------
    session : BridgeSession or None
        The run's session, once planned.
    lockstep_wall_s : float or None
        The wall time of the lockstep, once finished.

    Returns
    -------
    dict
        ``windows``, ``iterations``, ``max_window_iterations``, ``residual``, ``superseded``, ``lockstep_wall_s``.
    """
    statistics = session.statistics if session is not None else SessionStatistics()
    return {"windows": statistics.windows, "iterations": statistics.iterations,
            "max_window_iterations": statistics.max_window_iterations, "residual": statistics.max_residual,
            "superseded": statistics.superseded, "lockstep_wall_s": lockstep_wall_s}


def startup_texts(state: str, missing: list[str]) -> tuple[str, str]:
    """What a bridge in ``state`` (``waiting`` for the vehicles of ``missing``, or ``preparing``: waiting for the
    subscribers) waits for, as its log line says it and as its startup timeout's error does."""
    if state == "waiting":
        vehicles = ", ".join(missing)
        return f"the vehicle node of {vehicles}", f"vehicle node of {vehicles} joined"
    return "the awaited subscriptions", "subscriber on every awaited stream"


def finish_report(summary: dict, wall_s: float) -> str:
    """The bridge's log of a finished run: its statistics, what it published, its wall time, the points' table
    (:func:`vbi.measurement.points_table`) of its ``summary``."""
    statistics, published = summary["statistics"], summary["published"]
    return "\n".join([
        f"run {summary['run_id']} finished: {statistics['windows']} window(s), {statistics['iterations']} iterations, "
        f"residual {statistics['residual']:.2e}, published {sum(published.values())} messages on "
        f"{len(published)} topics, wall time {wall_s:.1f} s", *points_table(summary["points"])])


def lost_vehicles_reason(session: BridgeSession, run_id: str, silent_s: float) -> str:
    """Why the bridge gives up on the vehicles it waits for after ``silent_s`` without an answer."""
    return (f"lost the vehicle node of {', '.join(session.missing)}: no answer for {silent_s:g} s (run {run_id}, "
            f"window {session.window}, iteration {session.iteration})")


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


def bridge_crossing_model(path, name: str, bridge_model: str, window_steps: int) -> tuple[CrossingModel, str]:
    """The bridge node's crossing model (:func:`vbi.coupling.build_crossing_model`) of the scenario at ``path``
    (given as ``name``), its sensor points within the suite's limit and ``window_steps`` (unless -1) overriding the
    scenario's, and the scenario's hash as loaded."""
    scenario = load_scenario(path)
    check_suite_points(len(scenario.sensor_points), name)
    if window_steps >= 0:
        return build_crossing_model(with_overrides(scenario, solver={"window_steps": window_steps}),
                                    bridge_model), scenario.content_hash()
    return build_crossing_model(scenario, bridge_model), scenario.content_hash()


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

    @classmethod
    def of_model(cls, model: CrossingModel, scenario_hash: str, plan: Callable[[float | None], BridgeRun],
                 fix_road: Callable[[Road], dict]) -> BridgeHandshake:
        """The handshake of ``model``'s scenario: its vehicles by name, with their tyres' names."""
        names = [entry.name for entry in model.scenario.vehicles(1.0)]
        tyre_names = {name: [tyre.name for tyre in vehicle.tyres] for name, vehicle in zip(names, model.vehicles)}
        return cls(model.scenario, scenario_hash, names, tyre_names, plan, fix_road)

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

    @property
    def session(self) -> BridgeSession | None:
        """The protocol's session of the run, once planned."""
        return self.run.session if self.run is not None else None

    def missing(self) -> list[str]:
        """The vehicles that have not joined yet."""
        return self.run.session.missing if self.run is not None else self.vehicle_names

    def status_record(self, deck_length_m: float) -> dict:
        """What the bridge's status says of the handshake: the vehicles joined, the run as planned
        (:meth:`BridgeRun.planned_record`) and its road, once fixed."""
        record = {"joined": sorted(self.run.session.joined) if self.run is not None else []}
        if self.run is not None:
            record.update(self.run.planned_record(deck_length_m))
        if self.road is not None:
            record["road"] = self.road
        return record

    def stopped_vehicle(self, status: dict) -> tuple[str, bool] | None:
        """A vehicle's ``failed`` or ``interrupted`` status of this run: why, and whether it had joined (the run
        fails) or not (the bridge waits on for a valid hello of it); None for any other status."""
        vehicle = status.get("vehicle")
        if status.get("state") not in ("failed", "interrupted") or vehicle not in self.vehicle_names:
            return None
        reason = f"vehicle {vehicle!r} {status['state']}: {status.get('reason', 'no reason given')}"
        return reason, self.session is not None and vehicle in self.session.joined

    def summary_record(self, points: Sequence[SensorPoint]) -> dict:
        """What the bridge's summary says of the run: the single vehicle's speed, the vehicles, the per-point
        maxima and AF (:meth:`BridgeRun.points`)."""
        run = self.run
        return {"speed_m_s": run.speed_m_s if run is not None else None, "vehicles": self.vehicle_names,
                "points": run.points(points) if run is not None else []}

    def reject(self, vehicle: str, reason: str) -> bool:
        """Note that a hello of ``vehicle`` was rejected for ``reason``; whether that reason is new for it."""
        new = self.rejected.get(vehicle) != reason
        self.rejected[vehicle] = reason
        return new
