"""The deck temperature of a monitoring timeline: a daily sinusoid or a measured profile (a CSV of time_s,deck_c),
held constant per interval of at most :data:`MAX_TEMPERATURE_INTERVAL_S` (no other concern here; E(T) is
:class:`vbi_common.bridge_schema.Temperature`, the modes at E(T) :func:`bridge_sim.state_change.at_modulus_factor`).
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vbi_common.errors import ScenarioError
from vbi_common.input_files import read_input_file
from vbi_common.scenario_limits import MAX_DECK_TEMPERATURE_C, MAX_TEMPERATURE_INTERVAL_S, MIN_DECK_TEMPERATURE_C

SECONDS_PER_HOUR = 3600.0
HOURS_PER_DAY = 24.0
#: Hour of the day of the daily sinusoid's minimum (the deck coldest about sunrise).
COLDEST_HOUR_H = 5.0
#: The scenario field of a measured profile, named by its errors.
PROFILE_FIELD = "temperature.profile_csv"
#: The profile CSV's header.
PROFILE_COLUMNS = ("time_s", "deck_c")
#: Largest temperature profile CSV read (about 400,000 rows such as "86400.0,12.5": 280 days at one a minute).
MAX_TEMPERATURE_CSV_BYTES = 8 * 2**20
#: Cuts of the intervals (an event time) closer than this to another cut are merged with it [s].
CUT_TOLERANCE_S = 1e-9


def daily_temperature_c(time_s, mean_c: float, daily_amplitude_c: float, start_time_of_day_h: float,
                        coldest_hour_h: float = COLDEST_HOUR_H) -> np.ndarray:
    """T(t) = mean - amplitude cos(2 pi (h - coldest) / 24), h = start_time_of_day_h + t / 3600 (mod 24).

    Parameters
    ----------
    time_s : array_like
        Times from the start of the timeline [s].
    mean_c, daily_amplitude_c : float
        The daily mean and the amplitude [degC]: the minimum mean - amplitude at ``coldest_hour_h``, the maximum
        mean + amplitude twelve hours later.
    start_time_of_day_h : float
        The time of day at t = 0 [h].
    coldest_hour_h : float
        The time of day of the minimum [h].

    Returns
    -------
    numpy.ndarray
        The deck temperature [degC], shaped as ``time_s``.
    """
    hour = np.mod(start_time_of_day_h + np.asarray(time_s, dtype=float) / SECONDS_PER_HOUR, HOURS_PER_DAY)
    return mean_c - daily_amplitude_c * np.cos(2.0 * np.pi * (hour - coldest_hour_h) / HOURS_PER_DAY)


@dataclass(frozen=True)
class TemperatureProfile:
    """A measured deck temperature: deck_c [degC] at the times time_s [s] (strictly ascending), from ``path``."""

    time_s: np.ndarray
    deck_c: np.ndarray
    path: Path


def _row_value(path: Path, line: int, name: str, text: str, low: float = -np.inf, high: float = np.inf) -> float:
    """One field of a profile row as a finite number in [low, high]; else ScenarioError naming the row."""
    try:
        value = float(text)
    except ValueError:
        raise ScenarioError(f"{path}: row at line {line}: {name} {text.strip()!r} is not a number") from None
    if not np.isfinite(value):
        raise ScenarioError(f"{path}: row at line {line}: {name} must be finite, got {text.strip()}")
    if not low <= value <= high:
        raise ScenarioError(f"{path}: row at line {line}: {name} must lie in [{low:g}, {high:g}], got {value:g}")
    return value


def _profile_rows(path: Path, reader) -> tuple[list[float], list[float]]:
    """The times and temperatures of the rows after the header, checked row by row."""
    times: list[float] = []
    temperatures: list[float] = []
    for row in reader:
        if not row:
            continue
        line = reader.line_num
        if len(row) != len(PROFILE_COLUMNS):
            raise ScenarioError(f"{path}: row at line {line} has {len(row)} fields, expected "
                                f"{len(PROFILE_COLUMNS)} ({','.join(PROFILE_COLUMNS)})")
        time_s = _row_value(path, line, "time_s", row[0])
        if times and not time_s > times[-1]:
            raise ScenarioError(f"{path}: row at line {line}: time_s must be strictly ascending, got {time_s:g} s "
                                f"after {times[-1]:g} s")
        times.append(time_s)
        temperatures.append(_row_value(path, line, "deck_c", row[1], MIN_DECK_TEMPERATURE_C, MAX_DECK_TEMPERATURE_C))
    return times, temperatures


def load_temperature_profile(path: str | Path) -> TemperatureProfile:
    """A measured deck temperature from a CSV file with the header time_s,deck_c.

    At least two rows, times strictly ascending, every value a finite number, deck_c in the scenario's range of a
    deck temperature; the file a regular file of at most :data:`MAX_TEMPERATURE_CSV_BYTES`.

    Parameters
    ----------
    path : str or pathlib.Path
        The CSV file (the scenario's ``temperature.profile_csv``).

    Returns
    -------
    TemperatureProfile

    Raises
    ------
    ScenarioError
        One line naming the file, the row (its line) and what is wrong.
    """
    path = Path(path)
    content = read_input_file(path, MAX_TEMPERATURE_CSV_BYTES, f"temperature profile CSV ({PROFILE_FIELD})")
    try:
        reader = csv.reader(io.StringIO(content.decode("utf-8-sig"), newline=""))
        header = tuple(name.strip() for name in next(reader, []))
        if header != PROFILE_COLUMNS:
            raise ScenarioError(f"{path}: header must be {','.join(PROFILE_COLUMNS)}, got {','.join(header)}")
        times, temperatures = _profile_rows(path, reader)
    except (UnicodeDecodeError, csv.Error) as error:
        raise ScenarioError(f"{path}: temperature profile CSV is not UTF-8 text in CSV form ({error})") from None
    if len(times) < 2:
        raise ScenarioError(f"{path}: a temperature profile needs at least two rows of "
                            f"{','.join(PROFILE_COLUMNS)} after the header, got {len(times)}")
    return TemperatureProfile(np.array(times), np.array(temperatures), path)


def profile_temperature_c(time_s, profile: TemperatureProfile) -> np.ndarray:
    """The profile's deck temperature at ``time_s`` [s], linear between its rows [degC].

    Parameters
    ----------
    time_s : array_like
        Times within the profile (:func:`check_profile_covers`) [s].
    profile : TemperatureProfile
        The measured profile.

    Returns
    -------
    numpy.ndarray
        Shaped as ``time_s``.
    """
    return np.interp(np.asarray(time_s, dtype=float), profile.time_s, profile.deck_c)


def check_profile_covers(profile: TemperatureProfile, duration_s: float) -> None:
    """Check that the profile covers the timeline 0 .. ``duration_s`` [s].

    Parameters
    ----------
    profile : TemperatureProfile
        The measured profile.
    duration_s : float
        The timeline's duration [s].

    Raises
    ------
    ScenarioError
        Naming ``temperature.profile_csv``, the profile's range and the timeline's.
    """
    first, last = float(profile.time_s[0]), float(profile.time_s[-1])
    if first > 0.0 or last < duration_s:
        raise ScenarioError(f"{PROFILE_FIELD}: {profile.path} covers time_s {first:g} .. {last:g} s, the timeline "
                            f"0 .. {duration_s:g} s; give rows from 0 s (or before) to {duration_s:g} s (or after)")


def interval_bounds_s(duration_s: float, interval_s: float = MAX_TEMPERATURE_INTERVAL_S,
                      event_times_s=()) -> np.ndarray:
    """The bounds of the intervals of constant state: every ``interval_s`` from 0 to ``duration_s``, cut also at
    the event times (a cut within :data:`CUT_TOLERANCE_S` of another merged with it).

    Parameters
    ----------
    duration_s : float
        The timeline's duration [s], positive.
    interval_s : float
        The longest interval [s], in (0, :data:`MAX_TEMPERATURE_INTERVAL_S`].
    event_times_s : array_like
        Times of the state's changes (damage events) [s], in [0, ``duration_s``].

    Returns
    -------
    numpy.ndarray
        Ascending bounds [s], 0 first and ``duration_s`` last: interval i is [bounds[i], bounds[i + 1]).

    Raises
    ------
    ValueError
        For a duration that is not positive, an interval out of its range or an event off the timeline.
    """
    if not (np.isfinite(duration_s) and duration_s > 0.0):
        raise ValueError(f"duration_s must be a positive finite number, got {duration_s!r}")
    if not 0.0 < interval_s <= MAX_TEMPERATURE_INTERVAL_S:
        raise ValueError(f"interval_s must lie in (0, {MAX_TEMPERATURE_INTERVAL_S:g}] s, got {interval_s!r}")
    events = np.sort(np.asarray(event_times_s, dtype=float).ravel())
    if events.size and not (events[0] >= 0.0 and events[-1] <= duration_s):
        raise ValueError(f"event times must lie in [0, {duration_s:g}] s (the timeline), got {events[0]:g} .. "
                         f"{events[-1]:g} s")
    count = int(np.ceil(duration_s / interval_s - CUT_TOLERANCE_S / interval_s))
    grid = np.append(interval_s * np.arange(count), duration_s)
    apart = np.abs(events[:, None] - grid[None, :]).min(axis=1, initial=np.inf) > CUT_TOLERANCE_S
    events = events[apart]
    events = events[np.append(True, np.diff(events) > CUT_TOLERANCE_S)] if events.size else events
    return np.sort(np.concatenate((grid, events)))


def interval_temperatures_c(temperature_c: Callable[[np.ndarray], np.ndarray], duration_s: float,
                            interval_s: float = MAX_TEMPERATURE_INTERVAL_S,
                            event_times_s=()) -> tuple[np.ndarray, np.ndarray]:
    """The deck temperature held over each interval of :func:`interval_bounds_s`: its value at the midpoint.

    For a profile linear over the interval the midpoint value is the interval's mean; for the daily sinusoid the
    two differ by at most amplitude (pi 60 s / 24 h)^2 / 6, 8e-7 of the amplitude.

    Parameters
    ----------
    temperature_c : callable
        T(t): times [s] to deck temperatures [degC] (:func:`daily_temperature_c` or
        :func:`profile_temperature_c` with their other arguments bound).
    duration_s, interval_s, event_times_s
        As :func:`interval_bounds_s`.

    Returns
    -------
    tuple of numpy.ndarray
        The bounds [s] (intervals + 1) and the held temperature per interval [degC].

    Raises
    ------
    ValueError
        As :func:`interval_bounds_s`.
    """
    bounds = interval_bounds_s(duration_s, interval_s, event_times_s)
    return bounds, np.asarray(temperature_c(0.5 * (bounds[:-1] + bounds[1:])), dtype=float)
