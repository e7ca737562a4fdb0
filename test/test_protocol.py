"""The lockstep protocol in one process: the bridge session and the vehicle clients exchanging their messages as
the nodes' CDR bytes through an in-memory transport that repeats, reorders, forges and corrupts them; the
solution must be vbi simulate's."""

from collections import deque

import numpy as np
import pytest

from test.conftest import PAPER_SCENARIO
from vbi.bridge_session import BridgeSession
from vbi.coupling import build_crossing_model, solve_traffic
from vbi.protocol import Deflection, Finish, Hello, Loads, ProtocolError, crossing_windows
from vbi.ros.lockstep import MessageClock, decode_message, encode_message
from vbi.vehicle_client import VehicleClient
from vbi_common.conventions import LockstepKey
from vbi_common.crossing import plan_traffic
from vbi_common.scenario import load_scenario, with_overrides
from vbi_common.threads import one_blas_thread
from vehicle_sim.crossing import traffic_surface

TRAFFIC = PAPER_SCENARIO.parent / "three_vehicle_traffic.yaml"


def session_and_clients(scenario, run_id="run1", window_parts=1):
    model = build_crossing_model(scenario)
    motions = model.motions()
    plan = plan_traffic(scenario, motions)
    surface = traffic_surface(scenario.road, plan, scenario.road.seed)
    halves = [model.vehicle_half(index, plan, surface) for index in range(len(motions))]
    tyre_x, speeds = plan.tyre_x_m(), plan.tyre_speed_m_s()
    windows = crossing_windows(tyre_x, scenario.solver.window_steps, scenario.bridge.length_m)
    modal_states = np.zeros((plan.sample_count, 2 * model.modal_model.mode_count))
    written = np.zeros(plan.sample_count, dtype=bool)

    def keep(commit):
        assert not np.any(written[commit.samples])  # every sample once
        written[commit.samples] = True
        modal_states[commit.samples] = commit.modal_states

    names = [motion.name for motion in motions]
    session = BridgeSession(run_id, "hash", model.bridge_system, tyre_x, speeds, names,
                            plan.tyre_slices, windows, scenario.solver.tolerance, scenario.solver.max_iterations,
                            on_commit=keep, window_parts=window_parts, deck_length_m=scenario.bridge.length_m,
                            tyre_names={name: [t.name for t in vehicle.tyres] for name, vehicle in zip(names,
                                                                                                   model.vehicles)})
    clients = {name: VehicleClient(run_id, name, "hash", half, [t.name for t in vehicle.tyres], tyre_x[:, columns],
                                   speeds[columns])
               for name, half, vehicle, columns in zip(names, halves, model.vehicles, plan.tyre_slices)}
    return model, plan, session, clients, (modal_states, written)


class ByteTransport:
    """Every message as its CDR bytes; ``chaos`` repeats each one, sends a stale copy of the previous one to the
    same peer after it, a message of another run and a corrupted one."""

    def __init__(self, session, clients, plan, chaos: bool):
        self.session, self.clients, self.chaos = session, clients, chaos
        self.clock = MessageClock(plan.start_time_s, plan.time_step_s)
        self.queue: deque = deque()
        self.last: dict = {}

    def names(self, vehicle):
        return self.clients[vehicle].tyre_names

    def post(self, message):
        raw = encode_message(message, self.names(message.vehicle) if not isinstance(message, Finish) else [],
                             self.clock)
        to_bridge = isinstance(message, Loads)
        copies = [raw]
        if self.chaos:
            copies.append(raw)  # repeated
            stale = self.last.get((to_bridge, message.vehicle))
            if stale is not None:
                copies.append(stale)  # out of order: an older message after the new one
            foreign = raw.replace(b"run1/", b"run2/", 1)
            copies += [foreign, raw[: len(raw) // 2], b"\x00\x01\x00\x00garbage"]
            self.last[(to_bridge, message.vehicle)] = raw
        for copy in copies:
            self.queue.append((to_bridge, message.vehicle, copy))

    def run(self):
        for client in self.clients.values():
            self.session.join(client.hello())
        for message in self.session.start():
            self.post(message)
        dropped_bytes = 0
        while self.queue:
            to_bridge, vehicle, raw = self.queue.popleft()
            tyres = len(self.names(vehicle))
            kinds = ("loads",) if to_bridge else ("deflection", "commit", "finish")
            message, reason = decode_message(raw, vehicle, tyres, kinds)
            if message is None:
                dropped_bytes += 1
                continue
            answers = self.session.on_loads(message) if to_bridge else self.clients[vehicle].handle(message)
            for answer in answers:
                self.post(answer)
        return dropped_bytes


@pytest.mark.parametrize("window_steps, window_parts", [(0, 1), (100, 1), (0, 3), (100, 4)])
@pytest.mark.parametrize("chaos", [False, True])
def test_protocol_over_bytes_equals_simulate(window_steps, window_parts, chaos):
    """Whole windows give simulate's numbers bit for bit; windows exchanged in parts (each half continuing from the
    end of the part before) the same iterates to rounding."""
    scenario = with_overrides(load_scenario(TRAFFIC), solver={"window_steps": window_steps},
                              road={"surface": "rough", "seed": 5})
    model, plan, session, clients, (modal_states, written) = session_and_clients(scenario, window_parts=window_parts)
    with one_blas_thread():  # as solve_traffic: bit for bit needs the same BLAS threading
        dropped_bytes = ByteTransport(session, clients, plan, chaos).run()
    assert session.state == "finished" and all(client.state == "finished" for client in clients.values())
    assert written.all()  # each commit handed over its new samples: together, every sample once
    (reference,) = solve_traffic(build_crossing_model(scenario))
    count = plan.own_step_count + 1
    loads = np.concatenate([client.history.tyre_loads_n[:count] for client in clients.values()], axis=1)
    # the free-vibration tail's windows are committed at iteration 0, without waiting for the vehicles' answers
    tail = sum(start >= session.free_from_sample for start, _ in session.windows) * len(clients)
    assert tail > 0
    if window_parts == 1:
        assert np.array_equal(modal_states[:count], reference.modal_states)
        assert np.array_equal(loads, reference.tyre_loads_n)
        assert session.statistics.superseded == tail or (chaos and session.statistics.superseded > tail)
    else:
        assert session.statistics.superseded > tail  # answers to parts sent before their window converged
        scale = np.abs(reference.modal_states).max(axis=0)
        assert (np.abs(modal_states[:count] - reference.modal_states).max(axis=0) <= 1e-10 * scale).all()
        assert np.abs(loads - reference.tyre_loads_n).max() <= 1e-10 * np.abs(reference.tyre_loads_n).max()
    assert (session.statistics.iterations, session.statistics.windows) == (reference.iterations, reference.windows)
    if not chaos:
        assert dropped_bytes == 0 and not session.dropped and not any(c.dropped for c in clients.values())
        return
    # every repeat and stale copy was dropped by a state machine; the forged and corrupted ones by the codec or it
    assert dropped_bytes > 0
    # a repeat or a stale copy is a duplicate, never taken for a message out of turn (issue 22, item 24)
    assert session.dropped["duplicate"] > 0 and session.dropped["other_run"] > 0
    assert set(session.dropped) <= {"duplicate", "other_run", "superseded"}, session.dropped
    for client in clients.values():
        assert client.dropped["duplicate"] > 0 and client.dropped["other_run"] > 0
        assert set(client.dropped) <= {"duplicate", "other_run"}, client.dropped


def test_session_refuses_what_would_change_the_solution():
    scenario = with_overrides(load_scenario(TRAFFIC), solver={"window_steps": 0})
    _, _, session, clients, _ = session_and_clients(scenario)
    hello = clients["truck"].hello()
    with pytest.raises(ProtocolError, match="truck.*different scenario"):
        session.join(Hello(hello.run_id, "truck", "other", hello.tyre_names, hello.initial_loads_n))
    with pytest.raises(ProtocolError, match="truck.*tyres"):
        session.join(Hello(hello.run_id, "truck", "hash", hello.tyre_names[:-1], hello.initial_loads_n[:-1]))
    session.join(Hello("run9", "truck", "hash", hello.tyre_names, hello.initial_loads_n))
    session.join(Hello("run1", "bus", "hash", hello.tyre_names, hello.initial_loads_n))
    assert session.dropped == {"other_run": 1, "unknown_vehicle": 1} and not session.ready
    with pytest.raises(ProtocolError, match="waiting for paper_car, truck, oncoming"):
        session.start()
    for client in clients.values():
        session.join(client.hello())
    (first, *_) = session.start()
    assert isinstance(first, Deflection) and first.iteration == 0
    answer = clients[first.vehicle].handle(first)[0]
    shifted = Loads(answer.run_id, answer.vehicle, answer.window, answer.iteration, answer.start,
                    answer.tyre_x_m + 0.01, answer.tyre_speed_m_s, answer.loads_n)
    assert session.on_loads(shifted) == [] and session.dropped["wrong_positions"] == 1
    nan = Loads(answer.run_id, answer.vehicle, answer.window, answer.iteration, answer.start, answer.tyre_x_m,
                answer.tyre_speed_m_s, np.full_like(answer.loads_n, np.nan))
    assert session.on_loads(nan) == [] and session.dropped["not_finite"] == 1
    assert session.on_loads(answer) == [] and session.missing == ["truck", "oncoming"]
    assert LockstepKey.decode(f"run1/0/0/{first.start}/deflection") is not None


def test_a_hello_is_refused_in_one_line_naming_what_differs():
    """Issue 22, item 22: other tyre names are refused naming both lists; the count of the initial loads is not
    mistaken for the count of the tyres; a refused hello leaves the session waiting for a valid one."""
    scenario = with_overrides(load_scenario(TRAFFIC), solver={"window_steps": 0})
    _, _, session, clients, _ = session_and_clients(scenario)
    hello = clients["truck"].hello()
    names, loads = hello.tyre_names, hello.initial_loads_n
    renamed = tuple(f"tyre_{index}" for index in range(len(names)))
    refusals = {
        "names": Hello(hello.run_id, "truck", "hash", renamed, loads),
        "count": Hello(hello.run_id, "truck", "hash", names[:-1], loads[:-1]),
        "loads": Hello(hello.run_id, "truck", "hash", names, loads[:1]),
        "hash": Hello(hello.run_id, "truck", "other", names, loads),
        "finite": Hello(hello.run_id, "truck", "hash", names, np.full_like(loads, np.nan)),
    }
    messages = {}
    for what, refused in refusals.items():
        with pytest.raises(ProtocolError) as error:
            session.join(refused)
        messages[what] = str(error.value)
        assert "\n" not in messages[what] and "'truck'" in messages[what]
    assert f"names its tyres {', '.join(renamed)}; the scenario's are {', '.join(names)}" in messages["names"]
    assert f"has {len(names) - 1} tyres" in messages["count"] and f"gives it {len(names)}" in messages["count"]
    assert messages["loads"].startswith(f"vehicle 'truck' sent 1 initial_loads_n for its {len(names)} tyres")
    assert "scenario_hash 'other'" in messages["hash"] and "non-finite" in messages["finite"]
    assert session.joined == {} and session.state == "joining"
    for client in clients.values():
        session.join(client.hello())
    assert session.ready
