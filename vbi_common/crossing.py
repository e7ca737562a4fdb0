"""Kinematics of the traffic on the deck (§3.2), shared by both halves of the coupled solution.

Each vehicle drives at constant speed V in +x or -x. Its tyres sit at x offsets (ahead of its reference point)
and at deck y from its lane (:meth:`vbi_common.scenario.Scenario.vehicles`); its front axle reaches its entry
end of the deck (x = 0 driving +x, x = L driving -x) at its entry time t_e. The distance past the entry end of
tyre l is s_l(t) = V (t - t_e) - x_front + x_offset_l, so x_l = s_l driving +x and x_l = L - s_l driving -x. The
solution window runs from the first entry to the last exit (the rear axle leaving) plus the free-vibration tail,
in steps of the solver's dt. With an approach length a vehicle starts that far before its entry end (or earlier,
at the start of the window), on the same road; it starts, there or at the window's start, in static equilibrium on
the road under its tyres (:func:`vehicle_sim.crossing.approach_state`). One vehicle entering at t = 0 in +x is the
paper's crossing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vbi_common.errors import InputError
from vbi_common.scenario import Scenario, TrafficVehicle


@dataclass(frozen=True)
class VehicleMotion:
    """Where one vehicle's tyres are: speed, direction, entry time, tyre x offsets and deck y."""

    name: str
    speed_m_s: float
    direction: float  # +1.0 driving +x, -1.0 driving -x
    entry_time_s: float
    deck_length_m: float
    tyre_x_offsets_m: np.ndarray
    tyre_y_m: np.ndarray
    approach_length_m: float

    @property
    def front_m(self) -> float:
        return float(self.tyre_x_offsets_m.max())

    @property
    def exit_time_s(self) -> float:
        """When the rear axle leaves the deck."""
        offsets = self.tyre_x_offsets_m
        return self.entry_time_s + (self.deck_length_m + offsets.max() - offsets.min()) / self.speed_m_s

    @property
    def tyre_speed_m_s(self) -> float:
        """dx/dt of every tyre."""
        return self.direction * self.speed_m_s

    def travelled_m(self, times_s) -> np.ndarray:
        """The reference point's distance past the entry end: V (t - t_e) - x_front."""
        return self.speed_m_s * (np.asarray(times_s) - self.entry_time_s) - self.front_m

    def tyre_x_m(self, times_s) -> np.ndarray:
        """x_l on the deck at the given times: (samples, tyres)."""
        distance = self.travelled_m(times_s)[:, None] + self.tyre_x_offsets_m[None, :]
        return distance if self.direction > 0 else self.deck_length_m - distance

    def approach_steps(self, start_time_s: float, time_step_s: float) -> int:
        """Steps driven on the road before the window's first sample, from static equilibrium on the road there:
        the approach length before the entry end, counted from the window's start (at least 0)."""
        steps = np.ceil(self.approach_length_m / (self.speed_m_s * time_step_s)
                        - (self.entry_time_s - start_time_s) / time_step_s)
        return max(int(steps), 0)


def vehicle_motion(scenario: Scenario, entry: TrafficVehicle, tyre_x_offsets_m, tyre_y_offsets_m) -> VehicleMotion:
    """A vehicle of the traffic on the scenario's deck: its tyres' deck y from the lane (the y = 0 side of the
    vehicle is its right driving +x, its left driving -x)."""
    if not (np.isfinite(entry.speed_m_s) and entry.speed_m_s > 0):
        raise InputError(f"speed must be positive and finite (m/s), got {entry.speed_m_s}")
    x_offsets = np.asarray(tyre_x_offsets_m, dtype=float)
    y_offsets = np.asarray(tyre_y_offsets_m, dtype=float)
    if entry.direction == "+x":
        tyre_y = (entry.lane_offset_m - y_offsets.min()) + y_offsets
    else:
        tyre_y = (entry.lane_offset_m + y_offsets.max()) - y_offsets
    return VehicleMotion(
        name=entry.name, speed_m_s=float(entry.speed_m_s), direction=1.0 if entry.direction == "+x" else -1.0,
        entry_time_s=float(entry.entry_time_s), deck_length_m=scenario.bridge.length_m, tyre_x_offsets_m=x_offsets,
        tyre_y_m=tyre_y, approach_length_m=scenario.crossing.approach_length_m,
    )


@dataclass(frozen=True)
class TrafficPlan:
    """Sample times and tyre positions of one traffic event (one run of a batch); tyres of all vehicles in
    traffic order, each vehicle's in its model's order."""

    vehicles: tuple[VehicleMotion, ...]
    time_step_s: float
    start_time_s: float  # t of sample 0: the first entry
    step_count: int  # samples 0..step_count
    own_step_count: int  # this event's own steps (step_count pads a batch)

    @property
    def sample_count(self) -> int:
        return self.step_count + 1

    @property
    def times_s(self) -> np.ndarray:
        return self.start_time_s + self.time_step_s * np.arange(self.sample_count)

    @property
    def speed_m_s(self) -> float:
        """The speed of the only vehicle (a single crossing)."""
        if len(self.vehicles) != 1:
            raise InputError(f"a traffic of {len(self.vehicles)} vehicles has no single speed")
        return self.vehicles[0].speed_m_s

    @property
    def tyre_slices(self) -> list[slice]:
        """Each vehicle's columns among all tyres."""
        edges = np.cumsum([0] + [vehicle.tyre_x_offsets_m.size for vehicle in self.vehicles])
        return [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]

    @property
    def tyre_y_m(self) -> np.ndarray:
        return np.concatenate([vehicle.tyre_y_m for vehicle in self.vehicles])

    def tyre_x_m(self) -> np.ndarray:
        """x of every tyre at every sample: (samples, tyres)."""
        times = self.times_s
        return np.concatenate([vehicle.tyre_x_m(times) for vehicle in self.vehicles], axis=1)

    def tyre_speed_m_s(self) -> np.ndarray:
        """dx/dt of every tyre: (tyres,)."""
        return np.concatenate([np.full(v.tyre_x_offsets_m.size, v.tyre_speed_m_s) for v in self.vehicles])


def plan_traffic(scenario: Scenario, motions: list[VehicleMotion], step_count: int | None = None) -> TrafficPlan:
    """The traffic event's window (first entry to last exit plus the tail); ``step_count`` pads a batch."""
    if not motions:
        raise InputError("no vehicles to simulate")
    dt = scenario.solver.time_step_s
    start = min(motion.entry_time_s for motion in motions)
    own_steps = traffic_step_count(scenario, motions)
    if step_count is not None and step_count < own_steps:
        raise InputError(f"step_count {step_count} is shorter than the crossing ({own_steps} steps)")
    return TrafficPlan(tuple(motions), dt, start, own_steps if step_count is None else step_count, own_steps)


def traffic_step_count(scenario: Scenario, motions: list[VehicleMotion]) -> int:
    """Steps from the first entry to the last exit plus the tail."""
    start = min(motion.entry_time_s for motion in motions)
    end = max(motion.exit_time_s for motion in motions)
    return int(np.ceil((end + scenario.crossing.free_vibration_tail_s - start) / scenario.solver.time_step_s - 1e-9))


def crossing_step_count(scenario: Scenario, speed_m_s: float, tyre_x_offsets_m: np.ndarray) -> int:
    """Number of steps of a single vehicle's crossing at this speed (front axle entry to rear axle exit, plus
    the tail)."""
    offsets = np.asarray(tyre_x_offsets_m, dtype=float)
    entry = scenario.vehicles(speed_m_s)[0] if scenario.traffic is None else None
    if entry is None:
        raise InputError("crossing_step_count is for a scenario with one vehicle")
    return traffic_step_count(scenario, [vehicle_motion(scenario, entry, offsets, np.zeros_like(offsets))])


def contact_step_count(tyre_x_m: np.ndarray, deck_length_m: float) -> int:
    """The first sample from which no tyre (tyre positions (samples, tyres)) touches the deck (0 <= x <= L) again:
    the end of the interaction, the start of the free-vibration tail."""
    on_deck = np.any((tyre_x_m >= 0.0) & (tyre_x_m <= deck_length_m), axis=1)
    touching = np.flatnonzero(on_deck)
    return int(touching[-1]) + 1 if touching.size else 0


def check_time_step(time_step_s: float, frequencies_hz, what: str) -> None:
    """The solver step must not exceed the period of the fastest mode kept (dt <= 1 / f_max), else InputError
    naming the mode. The exact integrators stay stable beyond it, but the piecewise-linear sampling of the loads
    and of the sensors could not represent that mode any more."""
    frequencies = np.asarray(frequencies_hz, dtype=float)
    if frequencies.size == 0:
        return
    index = int(np.argmax(frequencies))
    limit = 1.0 / frequencies[index]
    if time_step_s > limit:
        raise InputError(
            f"solver.time_step_s = {time_step_s:g} s is above the period of {what} mode {index + 1} "
            f"({frequencies[index]:.4g} Hz), which it cannot resolve; must be at most {limit:.3g} s"
        )
