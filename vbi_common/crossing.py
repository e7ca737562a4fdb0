"""Kinematics of a crossing at constant speed (§3.2), shared by both halves of the coupled solution.

The vehicle drives in +x at speed V; its reference point (centre of gravity) runs along y_ref chosen so that
the rightmost tyres are ``crossing.right_tyre_offset_m`` from the right border (y = 0). Time t = 0 is the
front axle's entry (x = 0); the solution window runs until the rear axle has left (x = L) plus the
free-vibration tail. Tyre l sits at x_l(t) = x_ref(t) + x_offset_l, y_l = y_ref + y_offset_l. With an
approach length the vehicle starts that far before the deck, at static equilibrium, on the same road.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vbi_common.errors import InputError
from vbi_common.scenario import Scenario


@dataclass(frozen=True)
class CrossingPlan:
    """Sample times and tyre positions of one crossing (one run of a batch)."""

    speed_m_s: float
    time_step_s: float
    step_count: int  # samples 0..step_count
    reference_start_m: float  # x_ref at t = 0
    tyre_x_offsets_m: np.ndarray
    tyre_y_m: np.ndarray
    exit_time_s: float
    approach_length_m: float

    @property
    def sample_count(self) -> int:
        return self.step_count + 1

    @property
    def times_s(self) -> np.ndarray:
        return self.time_step_s * np.arange(self.sample_count)

    def reference_x_m(self, times_s: np.ndarray) -> np.ndarray:
        return self.reference_start_m + self.speed_m_s * np.asarray(times_s)

    def tyre_x_m(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """x_l at samples start..stop-1: (samples, tyres)."""
        stop = self.sample_count if stop is None else stop
        times = self.time_step_s * np.arange(start, stop)
        return self.reference_x_m(times)[:, None] + self.tyre_x_offsets_m[None, :]

    def tyre_tracks(self) -> np.ndarray:
        """'right' for the rightmost tyres (smallest y), 'left' for the others."""
        rightmost = np.isclose(self.tyre_y_m, self.tyre_y_m.min())
        return np.where(rightmost, "right", "left")


def plan_crossing(
    scenario: Scenario,
    speed_m_s: float,
    tyre_x_offsets_m: np.ndarray,
    tyre_y_offsets_m: np.ndarray,
    step_count: int | None = None,
) -> CrossingPlan:
    """The crossing of the scenario's deck at constant speed; ``step_count`` pads a batch to a common length."""
    if not (np.isfinite(speed_m_s) and speed_m_s > 0):
        raise InputError(f"speed must be positive and finite (m/s), got {speed_m_s}")
    dt = scenario.solver.time_step_s
    x_offsets = np.asarray(tyre_x_offsets_m, dtype=float)
    y_offsets = np.asarray(tyre_y_offsets_m, dtype=float)
    front, rear = x_offsets.max(), x_offsets.min()
    exit_time = (scenario.bridge.length_m + front - rear) / speed_m_s
    own_steps = crossing_step_count(scenario, speed_m_s, x_offsets)
    if step_count is not None and step_count < own_steps:
        raise InputError(f"step_count {step_count} is shorter than the crossing ({own_steps} steps)")
    y_reference = scenario.crossing.right_tyre_offset_m - y_offsets.min()
    return CrossingPlan(
        speed_m_s=float(speed_m_s),
        time_step_s=dt,
        step_count=own_steps if step_count is None else step_count,
        reference_start_m=-front,
        tyre_x_offsets_m=x_offsets,
        tyre_y_m=y_reference + y_offsets,
        exit_time_s=exit_time,
        approach_length_m=scenario.crossing.approach_length_m,
    )


def crossing_step_count(scenario: Scenario, speed_m_s: float, tyre_x_offsets_m: np.ndarray) -> int:
    """Number of steps of the crossing at this speed (front axle entry to rear axle exit, plus the tail)."""
    offsets = np.asarray(tyre_x_offsets_m, dtype=float)
    exit_time = (scenario.bridge.length_m + offsets.max() - offsets.min()) / speed_m_s
    return int(np.ceil((exit_time + scenario.crossing.free_vibration_tail_s) / scenario.solver.time_step_s - 1e-9))


def contact_step_count(tyre_x_m: np.ndarray, deck_length_m: float) -> int:
    """The first sample from which no tyre of any crossing in the batch (batch, samples, tyres) touches the deck
    (0 <= x <= L) again: the end of the interaction, the start of the free-vibration tail."""
    on_deck = np.any((tyre_x_m >= 0.0) & (tyre_x_m <= deck_length_m), axis=(0, 2))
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


def join_samples(arrays: list[np.ndarray], axis: int = 1) -> np.ndarray:
    """Arrays of consecutive parts of a window along the samples ``axis``, each part's first sample the previous
    one's last (kept once)."""
    if len(arrays) == 1:
        return arrays[0]
    after_first = (slice(None),) * axis + (slice(1, None),)
    return np.concatenate([arrays[0], *(array[after_first] for array in arrays[1:])], axis=axis)
