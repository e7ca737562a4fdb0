"""The bridge's states over a timeline (docs/monitoring.md, "State changes"): its structures (the scenario's
damage, then each event's) and the state intervals — the deck temperature held constant for ``interval_s``
(its value at the interval's midpoint), cut also at every event. Interval i owns the solver steps
(start_i, stop_i]: the state at a switch step is the old one's, and from it the modal state is carried into the
new one (unchanged for a temperature change, whose shapes are the same; projected on the new modes for a damage
event, :func:`bridge_sim.state_change.modal_projection`)."""

from __future__ import annotations

import bisect
from dataclasses import dataclass
from functools import cache, partial

import numpy as np

from bridge_sim.modal import bridge_modal_model
from bridge_sim.response import ModalOscillators
from bridge_sim.state_change import at_modulus_factor, modal_projection
from vbi.monitor.temperature import (
    daily_temperature_c,
    interval_temperatures_c,
    load_temperature_profile,
    profile_temperature_c,
)
from vbi.monitor.timeline import Timeline
from vbi_common.bridge_schema import Bridge, Temperature
from vbi_common.choices import BRIDGE_MODEL

#: The free vibration a record's warm-up lets decay: its start's state (the bridge at rest instead of moving)
#: shrinks to this fraction of itself by the record's first sample (docs/monitoring.md, "Records in parallel").
SEAM_DECAY = 1e-10


@dataclass(frozen=True)
class StateInterval:
    """Steps (start, stop] of one bridge state: its structure (0: the scenario's damage, j: event j's) and
    temperature."""

    start_step: int
    stop_step: int
    structure: int
    deck_c: float
    modulus_factor: float


class BridgeStates:
    """Every state interval of a timeline with its modal model, and the carrying of the modal state between them.

    Parameters
    ----------
    timeline : vbi.monitor.timeline.Timeline
    bridge_model : str
        ``plate`` or ``beam`` (:data:`vbi_common.choices.BRIDGE_MODEL`).
    """

    def __init__(self, timeline: Timeline, bridge_model: str = BRIDGE_MODEL.default):
        spec, bridge = timeline.spec, timeline.scenario.bridge
        self.timeline = timeline
        self.mass_per_area_kg_m2 = bridge.mass_per_area_kg_m2
        temperature = spec.temperature
        if temperature is not None:  # the timeline's E(T) replaces the scenario's: the structures at its reference
            bridge = bridge.model_copy(update={"temperature": Temperature(
                reference_c=temperature.reference_c, deck_c=temperature.reference_c,
                modulus_coefficient_per_c=temperature.modulus_coefficient_per_c)})
        self.structures: list[Bridge] = [bridge] + [bridge.model_copy(update={"damage": list(event.damage)})
                                                    for event in spec.events]
        self.structure_models = [bridge_modal_model(structure, bridge_model) for structure in self.structures]
        self.intervals = _intervals(timeline)
        self._starts = [interval.start_step for interval in self.intervals]

    @property
    def mode_count(self) -> int:
        return self.structure_models[0].mode_count

    def interval_at(self, step: int) -> int:
        """The interval owning ``step``: start < step <= stop (step 0: the first)."""
        return max(bisect.bisect_left(self._starts, step) - 1, 0)

    def model(self, interval: int):
        """The modal model of interval ``interval``."""
        state = self.intervals[interval]
        return self._model(state.structure, state.modulus_factor)

    @cache  # noqa: B019 (one BridgeStates per timeline task; the models are what it is for)
    def _model(self, structure: int, modulus_factor: float):
        return at_modulus_factor(self.structure_models[structure], modulus_factor)

    def oscillators(self, interval: int) -> ModalOscillators:
        """The exact modal recurrences of interval ``interval`` at the solver's step."""
        state = self.intervals[interval]
        return self._oscillators(state.structure, state.modulus_factor)

    @cache  # noqa: B019
    def _oscillators(self, structure: int, modulus_factor: float) -> ModalOscillators:
        return ModalOscillators(self._model(structure, modulus_factor), self.timeline.time_step_s)

    def carry(self, state: np.ndarray, source: int, target: int) -> np.ndarray:
        """[T, T'] (..., 2M) of interval ``source`` in the coordinates of interval ``target``."""
        first, second = self.intervals[source].structure, self.intervals[target].structure
        if first == second:
            return state
        projection = self._projection(first, second)
        count = self.mode_count
        return np.concatenate([state[..., :count] @ projection.T, state[..., count:] @ projection.T], axis=-1)

    @cache  # noqa: B019
    def _projection(self, source: int, target: int) -> np.ndarray:
        return modal_projection(self.structure_models[source], self.structure_models[target],
                                self.mass_per_area_kg_m2)

    @cache  # noqa: B019
    def point_shapes(self, structure: int) -> np.ndarray:
        """Phi_k at the sensor points of a structure, (points, M)."""
        points = self.timeline.scenario.sensor_points
        return self.structure_models[structure].shapes([p.x_m for p in points], [p.y_m for p in points])

    def slowest_decay_rate_s(self) -> float:
        """min zeta_k omega_k over every interval's modes [1/s]: the slowest free vibration."""
        lowest = min(interval.modulus_factor for interval in self.intervals)
        return min(float(np.min(model.damping_ratios * model.angular_frequencies_rad_s)) * np.sqrt(lowest)
                   for model in self.structure_models)

    def warmup_steps(self) -> int:
        """Steps before a record's first sample from which its computation starts with the bridge at rest: the
        slowest free vibration decays by :data:`SEAM_DECAY` over them."""
        seconds = np.log(1.0 / SEAM_DECAY) / self.slowest_decay_rate_s()
        return int(np.ceil(seconds / self.timeline.time_step_s))


def _deck_temperature_c(timeline: Timeline):
    """T(t) of the timeline's temperature: its daily sinusoid or its profile."""
    temperature = timeline.spec.temperature
    if temperature.profile_csv is None:
        return partial(daily_temperature_c, mean_c=temperature.mean_c, daily_amplitude_c=temperature.daily_amplitude_c,
                       start_time_of_day_h=temperature.start_time_of_day_h)
    return partial(profile_temperature_c, profile=load_temperature_profile(timeline.profile_path))


def _intervals(timeline: Timeline) -> list[StateInterval]:
    """The state intervals (:func:`vbi.monitor.temperature.interval_temperatures_c`, or cut at the events only
    without a temperature) on the solver's steps; the last runs on past the timeline's end (for the vehicles still
    on the deck)."""
    spec = timeline.spec
    events = [timeline.step(event.time_s) for event in spec.events]
    temperature = spec.temperature
    if temperature is None:
        cuts = sorted({0, timeline.step(spec.duration_s), *events})
        degrees = [timeline.scenario.bridge.temperature.deck_c] * (len(cuts) - 1)
        factors = [1.0] * len(degrees)
    else:
        bounds_s, degrees = interval_temperatures_c(_deck_temperature_c(timeline), spec.duration_s,
                                                    temperature.interval_s, [event.time_s for event in spec.events])
        cuts = [timeline.step(bound) for bound in bounds_s]
        factors = [temperature.modulus_factor(value) for value in degrees]
    intervals = [StateInterval(a, b, bisect.bisect_right(events, a), float(c), float(f))
                 for a, b, c, f in zip(cuts[:-1], cuts[1:], degrees, factors)]
    last = intervals[-1]
    intervals[-1] = StateInterval(last.start_step, np.iinfo(np.int64).max, last.structure, last.deck_c,
                                  last.modulus_factor)
    return intervals
