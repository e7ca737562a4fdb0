"""The vehicles of a monitoring timeline: Poisson arrivals per traffic flow (a constant rate or a daily profile of
24 hourly rates), a minimum headway per lane, truncated-normal speeds, variants drawn from a mix, and the scheduled
vehicles, merged into one time-ordered table of vehicle events.

Written against plain values (floats, lists, mappings as the timeline's YAML holds them), pure numpy/scipy. Every
random draw comes from its own stream, ``numpy.random.default_rng([seed, FLOW_STREAM_KEY, flow, purpose])``
(:class:`Purpose`), so that changing one flow's mix, speeds or rate moves no other flow's vehicles and none of the
flow's other draws, and the same seed gives the same table on any machine (numpy's generators are
platform-independent).
"""

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from scipy import stats

from vbi_common.errors import InputError

#: Hours of a daily profile of arrival rates (``vehicles_per_hour`` as a list: one rate per clock hour 0..23).
HOURS_PER_DAY = 24
SECONDS_PER_HOUR = 3600.0
#: The second word of a flow's seed sequence (the bytes of "flow"), so that the flows' streams differ from any other
#: stream a timeline seeds from the same seed.
FLOW_STREAM_KEY = int.from_bytes(b"flow", "big")
#: ``VehicleEvents.flow_index`` of a scheduled vehicle (a flow vehicle holds its flow's index, 0, 1, ...).
SCHEDULED = -1
#: The prefix and least number of digits of a vehicle event's name (``v000123``, a ROS topic token).
NAME_PREFIX, NAME_DIGITS = "v", 6


class Purpose(IntEnum):
    """The last word of a flow's seed sequence: what the stream draws."""

    ARRIVALS = 0
    SPEEDS = 1
    VARIANTS = 2


@dataclass(frozen=True)
class VehicleEvents:
    """Vehicles in time order, one row per vehicle, columns as numpy arrays of one length.

    ``entry_time_s`` is when the vehicle's front axle reaches its entry end of the deck (x = 0 for ``+x``, x = L
    for ``-x``), as ``entry_time_s`` of a scenario's ``traffic:``; ``flow_index`` is the index of its
    ``traffic_flow`` entry, or :data:`SCHEDULED`; ``name`` is unique (``v000000``, ``v000001``, ... in time order).
    """

    name: np.ndarray
    entry_time_s: np.ndarray
    flow_index: np.ndarray
    lane_offset_m: np.ndarray
    direction: np.ndarray
    speed_m_s: np.ndarray
    variant: np.ndarray

    def __len__(self) -> int:
        return int(self.entry_time_s.size)


def flow_rng(seed: int, flow: int, purpose: Purpose) -> np.random.Generator:
    """The independent stream of one flow and one purpose: ``default_rng([seed, FLOW_STREAM_KEY, flow, purpose])``."""
    return np.random.default_rng([seed, FLOW_STREAM_KEY, flow, int(purpose)])


def hourly_rates_per_s(vehicles_per_hour: float | Sequence[float]) -> np.ndarray:
    """A flow's rate per clock hour in vehicles per second: 24 values (a constant rate repeated).

    Parameters
    ----------
    vehicles_per_hour : float or sequence of 24 floats
        A constant rate, or the rates of clock hours 0..23 (zero allowed) [1/h].

    Returns
    -------
    numpy.ndarray
        Shape (24,), the rate of each clock hour [1/s].

    Raises
    ------
    InputError
        If a list does not hold 24 rates.
    """
    rates = np.asarray(vehicles_per_hour, dtype=float)
    if rates.ndim == 0:
        rates = np.full(HOURS_PER_DAY, float(rates))
    if rates.shape != (HOURS_PER_DAY,):
        raise InputError(f"vehicles_per_hour must be one rate or a list of {HOURS_PER_DAY} hourly rates, "
                         f"got {rates.size} values")
    return rates / SECONDS_PER_HOUR


def flow_arrival_times_s(rng: np.random.Generator, vehicles_per_hour: float | Sequence[float], duration_s: float,
                         start_time_of_day_h: float) -> np.ndarray:
    """Arrival times of a Poisson process on [0, duration_s), homogeneous or piecewise constant per clock hour.

    The rate at time t is that of clock hour ``floor(start_time_of_day_h + t / 3600) mod 24``. Exact: the count is
    Poisson with mean Λ(duration_s), Λ(t) = ∫₀ᵗ λ the integrated rate, and given the count the points are the order
    statistics of uniforms on [0, Λ(duration_s)) mapped through Λ⁻¹ (piecewise linear, taken over the hours of
    non-zero rate only, so that hours of zero rate receive no arrival).

    Parameters
    ----------
    rng : numpy.random.Generator
        The flow's arrivals stream (:func:`flow_rng` with :attr:`Purpose.ARRIVALS`).
    vehicles_per_hour : float or sequence of 24 floats
        A constant rate, or the rates of clock hours 0..23 [1/h] (:func:`hourly_rates_per_s`).
    duration_s : float
        The timeline's length [s].
    start_time_of_day_h : float
        The clock time at t = 0 [h].

    Returns
    -------
    numpy.ndarray
        The arrival times in ascending order [s].
    """
    rates = hourly_rates_per_s(vehicles_per_hour)
    hours = np.arange(int(np.floor(start_time_of_day_h)),
                      int(np.ceil(start_time_of_day_h + duration_s / SECONDS_PER_HOUR)) + 1)
    bounds_s = np.clip((hours - start_time_of_day_h) * SECONDS_PER_HOUR, 0.0, duration_s)
    segment_rates = rates[hours[:-1] % HOURS_PER_DAY]
    busy = segment_rates > 0.0
    starts_s, busy_rates = bounds_s[:-1][busy], segment_rates[busy]
    expected = busy_rates * np.diff(bounds_s)[busy]
    ends = np.cumsum(expected)
    total = float(ends[-1]) if ends.size else 0.0
    levels = np.sort(rng.uniform(0.0, total, rng.poisson(total)))
    segment = np.minimum(np.searchsorted(ends, levels, side="right"), ends.size - 1)
    times_s = starts_s[segment] + (levels - ends[segment] + expected[segment]) / busy_rates[segment]
    return np.minimum(times_s, np.nextafter(duration_s, 0.0))


def push_back(times_s: np.ndarray, min_headway_s: float, duration_s: float) -> np.ndarray:
    """Arrivals in one lane at least ``min_headway_s`` apart: each one closer than that to the one before is moved
    later, t'ᵢ = max(tᵢ, t'ᵢ₋₁ + h), in order; those pushed to ``duration_s`` or later are dropped.

    Without a Python loop: t'ᵢ = i h + maxⱼ≤ᵢ (tⱼ − j h) (``np.maximum.accumulate``), written as t'ᵢ = tⱼ + (i − j) h
    with j the last arrival not moved, so that arrivals not moved keep their times exactly.

    Parameters
    ----------
    times_s : numpy.ndarray
        Arrival times in ascending order [s].
    min_headway_s : float
        The least time between consecutive arrivals h [s] (0: none moved).
    duration_s : float
        The timeline's length [s]; arrivals pushed to it or past it are dropped.

    Returns
    -------
    numpy.ndarray
        The arrival times, each at least the one given, in the same order, without the dropped ones [s].
    """
    times_s = np.asarray(times_s, dtype=float)
    index = np.arange(times_s.size)
    shifted = times_s - index * min_headway_s
    unmoved = shifted >= np.maximum.accumulate(shifted)
    last_unmoved = np.maximum.accumulate(np.where(unmoved, index, 0))
    pushed = np.where(unmoved, times_s, times_s[last_unmoved] + (index - last_unmoved) * min_headway_s)
    return pushed[pushed < duration_s]


def flow_speeds_m_s(rng: np.random.Generator, count: int, speed_m_s: Mapping[str, float]) -> np.ndarray:
    """Speeds from a normal (mean, std) truncated to [min, max] (``scipy.stats.truncnorm``; std = 0: the mean).

    Parameters
    ----------
    rng : numpy.random.Generator
        The flow's speeds stream (:attr:`Purpose.SPEEDS`).
    count : int
        The number of vehicles.
    speed_m_s : mapping
        ``mean``, ``std``, ``min``, ``max`` [m/s].

    Returns
    -------
    numpy.ndarray
        Shape (count,) [m/s].
    """
    mean, std = float(speed_m_s["mean"]), float(speed_m_s["std"])
    if std == 0.0:
        return np.full(count, mean)
    lower, upper = (float(speed_m_s["min"]) - mean) / std, (float(speed_m_s["max"]) - mean) / std
    return np.atleast_1d(stats.truncnorm.rvs(lower, upper, loc=mean, scale=std, size=count, random_state=rng))


def flow_variants(rng: np.random.Generator, count: int, mix: Mapping[str, float]) -> np.ndarray:
    """Vehicle variants drawn from a mix, independently per vehicle.

    Parameters
    ----------
    rng : numpy.random.Generator
        The flow's variants stream (:attr:`Purpose.VARIANTS`).
    count : int
        How many variants to draw, one per vehicle of the flow.
    mix : mapping
        Variant name → probability (the timeline's schema checks they sum to 1; they are divided by their sum here
        only to absorb rounding), in the file's order.

    Returns
    -------
    numpy.ndarray
        Shape (count,), the variant names.
    """
    names = np.array(list(mix), dtype=str)
    probabilities = np.array([float(p) for p in mix.values()])
    return names[rng.choice(names.size, size=count, p=probabilities / probabilities.sum())]


def _one_flow(seed: int, index: int, flow: Mapping, duration_s: float, start_time_of_day_h: float) -> dict:
    """The columns (but the names) of one flow's vehicles."""
    arrivals = flow_arrival_times_s(flow_rng(seed, index, Purpose.ARRIVALS), flow["vehicles_per_hour"], duration_s,
                                    start_time_of_day_h)
    times_s = push_back(arrivals, float(flow["min_headway_s"]), duration_s)
    count = times_s.size
    return {"entry_time_s": times_s, "flow_index": np.full(count, index),
            "lane_offset_m": np.full(count, float(flow["lane_offset_m"])),
            "direction": np.full(count, str(flow["direction"])),
            "speed_m_s": flow_speeds_m_s(flow_rng(seed, index, Purpose.SPEEDS), count, flow["speed_m_s"]),
            "variant": flow_variants(flow_rng(seed, index, Purpose.VARIANTS), count, flow["mix"])}


def _scheduled_columns(scheduled: Sequence[Mapping]) -> dict:
    """The columns (but the names) of the scheduled vehicles."""
    return {"entry_time_s": np.array([float(entry["time_s"]) for entry in scheduled]),
            "flow_index": np.full(len(scheduled), SCHEDULED),
            "lane_offset_m": np.array([float(entry["lane_offset_m"]) for entry in scheduled]),
            "direction": np.array([str(entry["direction"]) for entry in scheduled], dtype=str),
            "speed_m_s": np.array([float(entry["speed_m_s"]) for entry in scheduled]),
            "variant": np.array([str(entry["variant"]) for entry in scheduled], dtype=str)}


def _table(parts: list[dict]) -> VehicleEvents:
    """Columns of several sources joined, sorted by entry time (stably: ties in the order of ``parts``), named."""
    columns = {key: np.concatenate([np.asarray(part[key]) for part in parts]) for key in parts[0]}
    order = np.argsort(columns["entry_time_s"], kind="stable")
    count = order.size
    digits = max(NAME_DIGITS, len(str(count - 1)))
    names = np.array([f"{NAME_PREFIX}{i:0{digits}d}" for i in range(count)], dtype=str)
    return VehicleEvents(name=names, **{key: values[order] for key, values in columns.items()})


def flow_vehicles(seed: int, flows: Sequence[Mapping], duration_s: float,
                  start_time_of_day_h: float) -> VehicleEvents:
    """Every vehicle of the timeline's traffic flows, in time order.

    Parameters
    ----------
    seed : int
        The timeline's seed (each flow and purpose draws from :func:`flow_rng`).
    flows : sequence of mappings
        The ``traffic_flow`` entries: ``lane_offset_m``, ``direction``, ``vehicles_per_hour`` (a rate or 24),
        ``mix`` (variant → probability), ``speed_m_s`` (``mean``, ``std``, ``min``, ``max``), ``min_headway_s``.
    duration_s : float
        The timeline's length [s]: entry times lie in [0, duration_s).
    start_time_of_day_h : float
        The clock time at t = 0 [h], which places a daily profile.

    Returns
    -------
    VehicleEvents
        One row per vehicle, ``flow_index`` its flow's index.
    """
    return vehicle_events(seed, flows, [], duration_s, start_time_of_day_h)


def vehicle_events(seed: int, flows: Sequence[Mapping], scheduled: Sequence[Mapping], duration_s: float,
                   start_time_of_day_h: float) -> VehicleEvents:
    """The timeline's vehicles: the flows' (:func:`flow_vehicles`) and the scheduled ones, in one time-ordered table.

    Scheduled vehicles are placed as given (no headway applies to them); at equal entry times flow vehicles come
    first, in flow order, then the scheduled ones in the file's order.

    Parameters
    ----------
    seed, flows, duration_s, start_time_of_day_h
        As :func:`flow_vehicles`.
    scheduled : sequence of mappings
        The ``scheduled`` entries: ``time_s``, ``variant``, ``lane_offset_m``, ``direction``, ``speed_m_s``.

    Returns
    -------
    VehicleEvents
        One row per vehicle, scheduled ones with ``flow_index`` :data:`SCHEDULED`.
    """
    parts = [_one_flow(seed, index, flow, duration_s, start_time_of_day_h) for index, flow in enumerate(flows)]
    return _table([*parts, _scheduled_columns(scheduled)])
