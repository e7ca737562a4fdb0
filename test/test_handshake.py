"""The bridge's handshake without DDS (issue 22, items 22-23): the road messages give, read as docs/protocol.md
says (linear between stations, zero outside), the road input every vehicle node integrates on; a hello's road
and speed are checked in one line."""

import numpy as np
import pytest

from test.conftest import PAPER_SCENARIO
from vbi.bridge_run import hello_road, hello_speed_m_s, traffic_records
from vbi.coupling import build_crossing_model
from vbi.protocol import ProtocolError
from vbi.ros.handshake import run_road
from vbi.ros.lockstep import RawJointState
from vbi_common.crossing import plan_traffic
from vbi_common.scenario import load_scenario, with_overrides
from vehicle_sim.crossing import traffic_surface

TRAFFIC = PAPER_SCENARIO.parent / "three_vehicle_traffic.yaml"


@pytest.mark.parametrize("road", [{"surface": "rough", "seed": 7}, {"surface": "smooth"}])
def test_the_road_messages_are_the_road_input_of_every_vehicle(road):
    """Three vehicles on several wheel lines, one driving -x, with approaches: r under each tyre and its rate
    from the message alone equal the vehicle halves' road input (the vehicle nodes') to round-off."""
    scenario = with_overrides(load_scenario(TRAFFIC), road=road, crossing={"approach_length_m": 8.0})
    model = build_crossing_model(scenario)
    plan = plan_traffic(scenario, model.motions())
    names = {motion.name: [tyre.name for tyre in vehicle.tyres]
             for motion, vehicle in zip(plan.vehicles, model.vehicles)}
    messages, record = run_road("run1", scenario.road, plan, names, "/vbi/lockstep/{vehicle}/road")
    surface = traffic_surface(scenario.road, plan, scenario.road.seed)
    halves = [model.vehicle_half(index, plan, surface) for index in range(len(plan.vehicles))]
    assert set(messages) == set(names) and record["road"] == scenario.road.model_dump(mode="json")
    assert {motion.direction for motion in plan.vehicles} == {1.0, -1.0}
    records = {entry["name"]: entry for entry in traffic_records(plan)}
    for motion, half in zip(plan.vehicles, halves):
        message = RawJointState.parse(messages[motion.name])
        assert message.frame_id == "run1" and message.names == names[motion.name]
        tyres = len(names[motion.name])
        x, r, slope = (values.reshape(-1, tyres) for values in (message.effort, message.position, message.velocity))
        assert x.shape[0] == record["station_count"] and np.allclose(np.diff(x[:, 0]), scenario.road.sample_spacing_m)
        assert records[motion.name]["tyre_y_m"] == motion.tyre_y_m.tolist()
        tyre_x = motion.tyre_x_m(plan.times_s)
        elevation = np.column_stack([np.interp(tyre_x[:, i], x[:, i], r[:, i], 0, 0) for i in range(tyres)])
        rate = motion.tyre_speed_m_s * np.column_stack([np.interp(tyre_x[:, i], x[:, i], slope[:, i], 0, 0)
                                                        for i in range(tyres)])
        scale = max(np.abs(half.road_elevation_m).max(), 1e-3)
        assert np.abs(elevation - half.road_elevation_m[0]).max() <= 1e-12 * scale
        assert np.abs(rate - half.road_rate_m_s[0]).max() <= 1e-12 * max(np.abs(half.road_rate_m_s).max(), 1e-3)
        if road["surface"] == "rough":
            assert np.abs(half.road_elevation_m).max() > 1e-3  # a road under the tyres, not zeros
    # the first vehicle drives its approach before sample 0; the later ones drive theirs within the window
    assert max(entry["approach_steps"] for entry in records.values()) > 0


def test_a_hello_road_or_speed_that_does_not_fit_is_one_line():
    scenario = load_scenario(PAPER_SCENARIO)
    road = scenario.road
    record = {"road": road.model_dump(mode="json")}
    assert hello_road("vehicle", None, road, record) == road
    other = {**road.model_dump(mode="json"), "surface": "rough", "seed": 4}
    with pytest.raises(ProtocolError, match=r"^vehicle 'vehicle' runs another road than the run's \(surface rough, "
                                            r"seed 4; the run's: smooth, seed 0\)"):
        hello_road("vehicle", other, road, {"road": road.model_copy(update={"seed": 0}).model_dump(mode="json")})
    with pytest.raises(ProtocolError, match="^vehicle 'vehicle' sent a road that is not one"):
        hello_road("vehicle", {"surface": "gravel"}, road, None)
    assert hello_speed_m_s("vehicle", 20) == 20.0
    for speed in (None, 0.0, "20", 1e6):
        with pytest.raises(ProtocolError, match=r"^vehicle 'vehicle': the hello's speed_m_s must be .* got"):
            hello_speed_m_s("vehicle", speed)


class FakeSession:
    def __init__(self):
        self.joined: set[str] = set()

    def join(self, hello) -> None:
        self.joined.add(hello.vehicle)


def test_the_bridge_handshake_plans_at_the_first_valid_hello_and_joins_each_vehicle_once():
    """A single-vehicle scenario: a hello of an unknown vehicle is dropped; the plan request plans the run at its
    speed and fixes the road once; a hello at another speed or on another road is refused in one line (its reason
    new once); the hello with loads joins, a repeated one is ignored."""
    from types import SimpleNamespace

    from vbi.bridge_run import BridgeHandshake
    from vbi.protocol import Hello

    scenario = load_scenario(PAPER_SCENARIO)
    planned, roads = [], []

    def plan(speed):
        planned.append(speed)
        return SimpleNamespace(speed_m_s=speed, session=FakeSession())

    def fix_road(road):
        roads.append(road)
        return {"road": road.model_dump(mode="json")}

    handshake = BridgeHandshake(scenario, "h", ["vehicle"], {"vehicle": ["front", "rear"]}, plan, fix_road)
    tyres = ("front", "rear")
    loads = np.full(2, -1.0e4)

    def hello(vehicle="vehicle", initial=None):
        return Hello("run", vehicle, "h", tyres, initial)

    assert handshake.admit(hello("ghost"), {"speed_m_s": 20.0}) == "unknown_vehicle" and handshake.run is None
    assert handshake.admit(hello(), {"speed_m_s": 20}) == "plan_request"
    assert planned == [20.0] and roads == [scenario.road] and handshake.run.session.joined == set()
    with pytest.raises(ProtocolError, match=r"gives speed_m_s 25.0, the run was planned at 20 m/s"):
        handshake.admit(hello(initial=loads), {"speed_m_s": 25.0})
    assert handshake.reject("vehicle", "slow") and not handshake.reject("vehicle", "slow")
    other = scenario.road.model_copy(update={"surface": "rough", "seed": 9}).model_dump(mode="json")
    with pytest.raises(ProtocolError, match="runs another road than the run's"):
        handshake.admit(hello(initial=loads), {"speed_m_s": 20.0, "road": other})
    assert handshake.admit(hello(initial=loads), {"speed_m_s": 20.0}) == "joined"
    assert handshake.run.session.joined == {"vehicle"} and handshake.rejected == {}
    assert handshake.admit(hello(initial=loads), {"speed_m_s": 20.0}) == "joined_before"
    assert planned == [20.0] and len(roads) == 1
