"""The deck temperature of a monitoring timeline: the daily sinusoid's extremes and mean, the profile CSV's checks
(one line naming the file and the row), its interpolation and coverage, and the held value per interval."""

import re
from functools import partial

import numpy as np
import pytest

from vbi.monitor import temperature
from vbi.monitor.temperature import (
    TemperatureProfile,
    check_profile_covers,
    daily_temperature_c,
    interval_bounds_s,
    interval_temperatures_c,
    load_temperature_profile,
    profile_temperature_c,
)
from vbi_common.errors import ScenarioError

HOUR_S = 3600.0


def test_the_daily_minimum_is_at_five_and_the_maximum_twelve_hours_later():
    time_s = np.arange(0.0, 24 * HOUR_S, 1.0)
    deck_c = daily_temperature_c(time_s, mean_c=12.0, daily_amplitude_c=6.5, start_time_of_day_h=0.0)
    assert time_s[np.argmin(deck_c)] == 5 * HOUR_S and deck_c.min() == pytest.approx(12.0 - 6.5, abs=1e-12)
    assert time_s[np.argmax(deck_c)] == 17 * HOUR_S and deck_c.max() == pytest.approx(12.0 + 6.5, abs=1e-12)
    # Uniform samples over a whole period average a sinusoid exactly.
    assert deck_c.mean() == pytest.approx(12.0, abs=1e-12)
    assert daily_temperature_c(11 * HOUR_S, 12.0, 6.5, 0.0) == pytest.approx(12.0, abs=1e-12)


def test_the_time_of_day_starts_at_the_start_and_wraps_at_midnight():
    # Starting at 22:00, 05:00 is 7 h later; the next day's 05:00 31 h later.
    for hours in (7.0, 31.0):
        assert daily_temperature_c(hours * HOUR_S, 3.0, 4.0, start_time_of_day_h=22.0) == pytest.approx(-1.0)
    warmest = daily_temperature_c(np.array([0.0, HOUR_S]), 3.0, 4.0, start_time_of_day_h=16.0, coldest_hour_h=4.0)
    np.testing.assert_allclose(warmest, [7.0, 3.0 + 4.0 * np.cos(np.pi / 12)])


def write(tmp_path, text, name="deck.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_a_profile_is_read_and_interpolated_linearly(tmp_path):
    profile = load_temperature_profile(write(tmp_path, "time_s,deck_c\n0,10\n100,20\n\n400,5.5\n"))
    np.testing.assert_array_equal(profile.time_s, [0.0, 100.0, 400.0])
    np.testing.assert_array_equal(profile.deck_c, [10.0, 20.0, 5.5])
    np.testing.assert_allclose(profile_temperature_c([25.0, 100.0, 250.0], profile), [12.5, 20.0, 12.75])


@pytest.mark.parametrize(("text", "message"), [
    ("time_s,deck_c\n0,10\n100,20\n50,12\n",
     r"row at line 4: time_s must be strictly ascending, got 50 s after 100 s$"),
    ("time_s,deck_c\n0,10\n100,20\n100,12\n",
     r"row at line 4: time_s must be strictly ascending, got 100 s after 100 s$"),
    ("time_s,deck_c\n0,10\n60,warm\n", r"row at line 3: deck_c 'warm' is not a number$"),
    ("time_s,deck_c\n0,10\nnan,12\n", r"row at line 3: time_s must be finite, got nan$"),
    ("time_s,deck_c\n0,10\n60,140\n", r"row at line 3: deck_c must lie in \[-100, 100\], got 140$"),
    ("time_s,deck_c\n0,10,3\n60,12\n", r"row at line 2 has 3 fields, expected 2 \(time_s,deck_c\)$"),
    ("time_s,deck_c\n0,10\n", r"a temperature profile needs at least two rows of time_s,deck_c after the header, "
                              r"got 1$"),
    ("time_s,deck_c\n", r"a temperature profile needs at least two rows .* got 0$"),
    ("t,deck_c\n0,10\n60,12\n", r"header must be time_s,deck_c, got t,deck_c$"),
    ("", r"header must be time_s,deck_c, got $"),
])
def test_a_bad_profile_is_one_line_naming_the_file_and_the_row(text, message, tmp_path):
    path = write(tmp_path, text)
    with pytest.raises(ScenarioError, match=rf"^{re.escape(str(path))}: {message}") as error:
        load_temperature_profile(path)
    assert "\n" not in str(error.value)


def test_a_profile_that_is_not_utf8_or_too_large_is_refused(tmp_path, monkeypatch):
    path = tmp_path / "deck.csv"
    path.write_bytes(b"time_s,deck_c\n0,\xff\n")
    with pytest.raises(ScenarioError, match=rf"^{re.escape(str(path))}: temperature profile CSV is not UTF-8 text"):
        load_temperature_profile(path)
    monkeypatch.setattr(temperature, "MAX_TEMPERATURE_CSV_BYTES", 20)
    path.write_text("time_s,deck_c\n0,10\n60,12\n")
    with pytest.raises(ScenarioError, match=r"temperature profile CSV \(temperature.profile_csv\) is 25 bytes, "
                                            r"at most 20 bytes"):
        load_temperature_profile(path)
    with pytest.raises(ScenarioError, match=r"temperature profile CSV \(temperature.profile_csv\) does not exist"):
        load_temperature_profile(tmp_path / "missing.csv")


def test_the_profile_must_cover_the_timeline(tmp_path):
    profile = TemperatureProfile(np.array([0.0, 3000.0]), np.array([5.0, 6.0]), tmp_path / "deck.csv")
    check_profile_covers(profile, 3000.0)
    where = re.escape(str(tmp_path / "deck.csv"))
    with pytest.raises(ScenarioError, match=rf"^temperature.profile_csv: {where} covers time_s 0 .. 3000 s, the "
                                            r"timeline 0 .. 3600 s; "):
        check_profile_covers(profile, 3600.0)
    late = TemperatureProfile(np.array([10.0, 4000.0]), np.array([5.0, 6.0]), tmp_path / "deck.csv")
    with pytest.raises(ScenarioError, match=r"covers time_s 10 .. 4000 s, the timeline 0 .. 3600 s"):
        check_profile_covers(late, 3600.0)


def test_intervals_of_a_minute_are_cut_at_the_events():
    np.testing.assert_array_equal(interval_bounds_s(150.0), [0.0, 60.0, 120.0, 150.0])
    np.testing.assert_array_equal(interval_bounds_s(120.0), [0.0, 60.0, 120.0])
    np.testing.assert_array_equal(interval_bounds_s(150.0, 40.0, [75.0, 0.0, 150.0]),
                                  [0.0, 40.0, 75.0, 80.0, 120.0, 150.0])
    # An event a round-off away from a cut adds no sliver of an interval.
    np.testing.assert_array_equal(interval_bounds_s(120.0 + 1e-12, 60.0, [60.0 - 1e-12, 90.0, 90.0 + 1e-12]),
                                  [0.0, 60.0, 90.0, 120.0 + 1e-12])


def test_each_interval_holds_the_temperature_at_its_midpoint(tmp_path):
    profile = TemperatureProfile(np.array([0.0, 100.0, 200.0]), np.array([10.0, 20.0, 0.0]), tmp_path / "d.csv")
    bounds, deck_c = interval_temperatures_c(partial(profile_temperature_c, profile=profile), 150.0,
                                             event_times_s=[75.0])
    np.testing.assert_array_equal(bounds, [0.0, 60.0, 75.0, 120.0, 150.0])
    # Midpoints 30, 67.5, 97.5, 135 s on 10 + t / 10 up to 100 s, then 20 - (t - 100) / 5.
    np.testing.assert_allclose(deck_c, [13.0, 16.75, 19.75, 13.0], rtol=1e-14)
    daily = partial(daily_temperature_c, mean_c=12.0, daily_amplitude_c=6.0, start_time_of_day_h=5.0)
    _, held = interval_temperatures_c(daily, 120.0)
    np.testing.assert_allclose(held, 12.0 - 6.0 * np.cos(2 * np.pi * np.array([30.0, 90.0]) / 86400.0), rtol=1e-14)


@pytest.mark.parametrize(("arguments", "message"), [
    ((0.0,), r"^duration_s must be a positive finite number, got 0.0$"),
    ((100.0, 61.0), r"^interval_s must lie in \(0, 60\] s, got 61.0$"),
    ((100.0, 0.0), r"^interval_s must lie in \(0, 60\] s, got 0.0$"),
    ((100.0, 60.0, [50.0, 101.0]), r"^event times must lie in \[0, 100\] s \(the timeline\), got 50 .. 101 s$"),
])
def test_intervals_out_of_range_are_refused(arguments, message):
    with pytest.raises(ValueError, match=message):
        interval_bounds_s(*arguments)
