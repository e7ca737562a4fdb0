"""The timeline file of ``vbi monitor`` as typed, validated models (docs/monitoring.md): what runs on the bridge,
when, and how the bridge's state changes. The checks that need the scenario (lanes on the deck, the sensor rate,
the band below Nyquist) are in :mod:`vbi.monitor.timeline`."""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import Field, field_validator, model_validator

from vbi_common.bridge_schema import DamageRegion
from vbi_common.scenario_limits import (
    MAX_DAMAGE_REGIONS,
    MAX_DECK_TEMPERATURE_C,
    MAX_SEED,
    MAX_SPEED_M_S,
    MAX_TEMPERATURE_INTERVAL_S,
    MIN_DECK_TEMPERATURE_C,
    MIN_SPEED_M_S,
)
from vbi_common.schema_types import NonNegativeFloat, PositiveFloat, Strict

#: Longest timeline: a year and a day [s].
MAX_DURATION_S = 366 * 86400.0
#: Highest rate of one flow [vehicles/h] (a lane carries about 2,000 at capacity).
MAX_VEHICLES_PER_HOUR = 10000.0
#: Most variants, flows, scheduled vehicles and events of a timeline.
MAX_VARIANTS = 100
MAX_FLOWS = 20
MAX_SCHEDULED = 10000
MAX_EVENTS = 1000
#: A variant's name (the store's ``variant`` labels).
VARIANT_NAME = r"^[A-Za-z0-9_.-]{1,64}$"
#: How far from 1 a mix's probabilities may sum.
MIX_SUM_TOLERANCE = 1e-9

Direction = Literal["+x", "-x"]
Speed = Annotated[float, Field(ge=MIN_SPEED_M_S, le=MAX_SPEED_M_S, allow_inf_nan=False)]
Celsius = Annotated[float, Field(ge=MIN_DECK_TEMPERATURE_C, le=MAX_DECK_TEMPERATURE_C, allow_inf_nan=False)]


class SpeedDistribution(Strict):
    """A normal distribution of speeds truncated to [min, max]."""

    mean: Speed
    std: NonNegativeFloat = 0.0
    min: Speed = MIN_SPEED_M_S
    max: Speed = MAX_SPEED_M_S

    @model_validator(mode="after")
    def _ordered(self) -> SpeedDistribution:
        if not self.min <= self.mean <= self.max:
            raise ValueError(f"must have min <= mean <= max, got min {self.min:g}, mean {self.mean:g}, max "
                             f"{self.max:g} m/s")
        return self


class TrafficFlow(Strict):
    """One lane and direction's traffic: Poisson arrivals at a rate (or 24 hourly rates), a mix of variants, a
    speed distribution and a minimum headway."""

    lane_offset_m: NonNegativeFloat
    direction: Direction = "+x"
    vehicles_per_hour: float | list[float]
    mix: dict[Annotated[str, Field(pattern=VARIANT_NAME)], Annotated[float, Field(ge=0.0, le=1.0)]] = Field(
        min_length=1, max_length=MAX_VARIANTS)
    speed_m_s: SpeedDistribution
    min_headway_s: float = Field(1.5, ge=0.0, le=3600.0, allow_inf_nan=False)

    @field_validator("vehicles_per_hour", mode="before")
    @classmethod
    def _rates(cls, value):
        """One rate or 24, each 0 to MAX_VEHICLES_PER_HOUR (one message whichever form is wrong)."""
        if isinstance(value, list) and len(value) != 24:
            raise ValueError(f"must be one rate or a list of 24 hourly rates (a daily profile), got {len(value)}")
        for hour, rate in enumerate(value if isinstance(value, list) else [value]):
            number = isinstance(rate, (int, float)) and not isinstance(rate, bool)
            if not (number and 0.0 <= rate <= MAX_VEHICLES_PER_HOUR):
                which = f"the rate of hour {hour}" if isinstance(value, list) else "the rate"
                raise ValueError(f"{which} must be 0 to {MAX_VEHICLES_PER_HOUR:g} vehicles/h (or give a list of 24 "
                                 f"hourly rates), got {rate!r}")
        return [float(rate) for rate in value] if isinstance(value, list) else float(value)

    @field_validator("mix", mode="before")
    @classmethod
    def _mix_numbers(cls, value):
        if isinstance(value, dict):
            return {k: float(v) if isinstance(v, int) and not isinstance(v, bool) else v for k, v in value.items()}
        return value

    @field_validator("mix")
    @classmethod
    def _sums_to_one(cls, value: dict[str, float]) -> dict[str, float]:
        total = math.fsum(value.values())
        if abs(total - 1.0) > MIX_SUM_TOLERANCE:
            raise ValueError(f"the probabilities must sum to 1, got {total:.12g}")
        return value

    @property
    def hourly_rates(self) -> list[float]:
        """The rate of every clock hour (vehicles/h)."""
        rate = self.vehicles_per_hour
        return list(rate) if isinstance(rate, list) else [rate] * 24


class ScheduledVehicle(Strict):
    """A vehicle at a given time: its front axle reaches its entry end of the deck at ``time_s``."""

    time_s: NonNegativeFloat
    variant: str = Field(pattern=VARIANT_NAME)
    lane_offset_m: NonNegativeFloat = 1.0
    direction: Direction = "+x"
    speed_m_s: Speed


class Ambient(Strict):
    """A stochastic pressure on the deck, white in time within a band and uncorrelated in space beyond a
    correlation area (:mod:`bridge_sim.ambient`)."""

    pressure_psd_pa2_per_hz: float = Field(gt=0.0, le=1e12, allow_inf_nan=False)
    band_hz: list[PositiveFloat] = Field(min_length=2, max_length=2)
    correlation_area_m2: float = Field(1.0, gt=0.0, le=1e6, allow_inf_nan=False)

    @field_validator("band_hz")
    @classmethod
    def _ordered(cls, value: list[float]) -> list[float]:
        if not value[0] < value[1]:
            raise ValueError(f"must be [low, high] with low < high, got [{value[0]:g}, {value[1]:g}]")
        return value


class TimelineTemperature(Strict):
    """A uniform deck temperature over time, E(T) = E (1 + modulus_coefficient_per_c (T - reference_c)): a daily
    sinusoid (its minimum at 05:00) or a measured ``profile_csv`` (time_s, deck_c), held constant per
    ``interval_s``."""

    reference_c: Celsius = 20.0
    modulus_coefficient_per_c: float = Field(0.0, ge=-0.05, le=0.05, allow_inf_nan=False)
    mean_c: Celsius = 20.0
    daily_amplitude_c: float = Field(0.0, ge=0.0, le=100.0, allow_inf_nan=False)
    start_time_of_day_h: float = Field(0.0, ge=0.0, lt=24.0, allow_inf_nan=False)
    profile_csv: str | None = Field(None, min_length=1)
    interval_s: float = Field(MAX_TEMPERATURE_INTERVAL_S, gt=0.0, le=MAX_TEMPERATURE_INTERVAL_S, allow_inf_nan=False)

    @model_validator(mode="after")
    def _one_source(self) -> TimelineTemperature:
        given = self.model_fields_set & {"mean_c", "daily_amplitude_c"}
        if self.profile_csv is not None and given:
            raise ValueError(f"give either profile_csv or {' and '.join(sorted(given))}, not both")
        if self.profile_csv is None:
            for deck_c in (self.mean_c - self.daily_amplitude_c, self.mean_c + self.daily_amplitude_c):
                check_modulus_factor(self, deck_c)
        return self

    def modulus_factor(self, deck_c: float) -> float:
        """E(T) / E at ``deck_c``."""
        return 1.0 + self.modulus_coefficient_per_c * (deck_c - self.reference_c)


def check_modulus_factor(temperature: TimelineTemperature, deck_c: float) -> None:
    """ValueError if E(T) <= 0 at ``deck_c``."""
    factor = temperature.modulus_factor(deck_c)
    if not factor > 0.0:
        raise ValueError(
            f"the modulus factor 1 + modulus_coefficient_per_c (T - reference_c) is {factor:.4g} at deck "
            f"{deck_c:g} C; it must stay positive over the timeline's temperatures")


class DamageEvent(Strict):
    """From ``time_s`` on, the deck's damage is ``damage`` (an empty list: repaired)."""

    time_s: NonNegativeFloat
    damage: list[DamageRegion] = Field(max_length=MAX_DAMAGE_REGIONS)


class TimelineFile(Strict):
    """The timeline file as written (docs/monitoring.md)."""

    scenario: str = Field(min_length=1)
    description: str = ""
    seed: int = Field(0, ge=0, le=MAX_SEED)
    duration_s: float = Field(gt=0.0, le=MAX_DURATION_S, allow_inf_nan=False)
    record_s: PositiveFloat
    vehicles: dict[Annotated[str, Field(pattern=VARIANT_NAME)], dict | Annotated[str, Field(min_length=1)]] = \
        Field(default_factory=dict, max_length=MAX_VARIANTS)
    traffic_flow: list[TrafficFlow] = Field(default_factory=list, max_length=MAX_FLOWS)
    scheduled: list[ScheduledVehicle] = Field(default_factory=list, max_length=MAX_SCHEDULED)
    ambient: Ambient | None = None
    temperature: TimelineTemperature | None = None
    events: list[DamageEvent] = Field(default_factory=list, max_length=MAX_EVENTS)

    @field_validator("duration_s", "record_s", mode="before")
    @classmethod
    def _seconds(cls, value):
        return float(value) if isinstance(value, int) and not isinstance(value, bool) else value

    @model_validator(mode="after")
    def _consistent(self) -> TimelineFile:
        if self.record_s > self.duration_s:
            raise ValueError(f"record_s must be at most duration_s = {self.duration_s:g} s, got {self.record_s:g}")
        for index, event in enumerate(self.events):
            if event.time_s >= self.duration_s:
                raise ValueError(f"events[{index}].time_s must be before duration_s = {self.duration_s:g} s, got "
                                 f"{event.time_s:g}")
            if index and event.time_s <= self.events[index - 1].time_s:
                raise ValueError(f"events[{index}].time_s must be after events[{index - 1}].time_s = "
                                 f"{self.events[index - 1].time_s:g} s (events in time order), got {event.time_s:g}")
        for index, vehicle in enumerate(self.scheduled):
            if vehicle.time_s >= self.duration_s:
                raise ValueError(f"scheduled[{index}].time_s must be before duration_s = {self.duration_s:g} s, "
                                 f"got {vehicle.time_s:g}")
        known = set(self.vehicles)
        used = [(f"traffic_flow[{i}].mix", name) for i, flow in enumerate(self.traffic_flow) for name in flow.mix] + \
               [(f"scheduled[{i}].variant", vehicle.variant) for i, vehicle in enumerate(self.scheduled)]
        for where, name in used:
            if name not in known:
                allowed = ", ".join(sorted(known)) or "none: give vehicles:"
                raise ValueError(f"{where}: unknown variant {name!r}; the timeline's vehicles are {allowed}")
        return self
