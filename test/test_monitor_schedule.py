"""vbi.monitor.schedule: the traffic flows' Poisson arrivals against the rate (counts within √N, exponential gaps by
a KS test), a daily profile against its 24 rates (chi-square, zero-rate hours empty, the clock offset), the headway
against its sequential definition, speeds against scipy.stats.truncnorm's moments, the mix against binomial bounds,
and the table's order, names, determinism and independent streams."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from vbi.monitor.schedule import (
    FLOW_STREAM_KEY,
    SCHEDULED,
    flow_arrival_times_s,
    flow_speeds_m_s,
    flow_variants,
    flow_vehicles,
    hourly_rates_per_s,
    push_back,
    vehicle_events,
)
from vbi_common.errors import InputError
from vbi_common.scenario import ROS_NAME_TOKEN

#: Smallest p-value a fixed-seed statistical test accepts, and the standard deviations a count may be off.
P_MIN, SIGMAS = 1.0e-3, 5.0
HOUR_S = 3600.0
SPEED = {"mean": 22.0, "std": 4.0, "min": 18.0, "max": 25.0}


def flow(**changes) -> dict:
    base = {"lane_offset_m": 1.0, "direction": "+x", "vehicles_per_hour": 300.0, "mix": {"car": 0.8, "truck": 0.2},
            "speed_m_s": SPEED, "min_headway_s": 1.5}
    return {**base, **changes}


def profile(hours: dict[int, float]) -> list[float]:
    """24 hourly rates, zero but in the hours given."""
    return [hours.get(hour, 0.0) for hour in range(24)]


def test_constant_rate_counts_and_exponential_gaps():
    rate_per_h, duration_s = 300.0, 100 * HOUR_S
    times = flow_arrival_times_s(np.random.default_rng(5), rate_per_h, duration_s, 7.25)
    expected = rate_per_h * duration_s / HOUR_S
    assert abs(times.size - expected) < SIGMAS * np.sqrt(expected)
    assert times.min() >= 0.0 and times.max() < duration_s and np.all(np.diff(times) >= 0.0)
    gaps = np.diff(np.concatenate(([0.0], times))) * rate_per_h / HOUR_S
    assert stats.kstest(gaps, "expon").pvalue > P_MIN


def test_counts_are_poisson():
    """Counts of many short windows: mean and dispersion of a Poisson law (a fixed count would fail)."""
    rng, rate_per_h, windows, window_s = np.random.default_rng(10), 300.0, 4000, 60.0
    counts = np.array([flow_arrival_times_s(rng, rate_per_h, window_s, 0.0).size for _ in range(windows)])
    mean = rate_per_h * window_s / HOUR_S
    assert abs(counts.mean() - mean) < SIGMAS * np.sqrt(mean / windows)
    dispersion = np.sum((counts - mean) ** 2) / mean
    assert P_MIN < stats.chi2.cdf(dispersion, windows) < 1.0 - P_MIN


def test_daily_profile_counts_per_clock_hour():
    rates = profile({0: 50.0, 3: 400.0, 7: 900.0, 8: 1200.0, 12: 600.0, 17: 1500.0, 18: 800.0, 23: 100.0})
    start_h, duration_s = 7.5, 3.5 * 24 * HOUR_S
    times = flow_arrival_times_s(np.random.default_rng(9), rates, duration_s, start_h)
    observed = np.bincount(np.floor(start_h + times / HOUR_S).astype(int) % 24, minlength=24)
    end_h = start_h + duration_s / HOUR_S
    exposure_h = np.zeros(24)
    for hour in range(int(start_h), int(np.ceil(end_h))):
        exposure_h[hour % 24] += min(hour + 1, end_h) - max(hour, start_h)
    expected = np.asarray(rates) * exposure_h
    busy = expected > 0.0
    assert np.all(observed[~busy] == 0)
    statistic = np.sum((observed[busy] - expected[busy]) ** 2 / expected[busy])
    assert stats.chi2.sf(statistic, busy.sum()) > P_MIN


@pytest.mark.parametrize(("start_h", "window_s"), [(2.0, (HOUR_S, 2 * HOUR_S)), (2.75, (900.0, 900.0 + HOUR_S)),
                                                   (26.0, (HOUR_S, 2 * HOUR_S))])
def test_profile_hour_placed_by_the_clock(start_h, window_s):
    times = flow_arrival_times_s(np.random.default_rng(2), profile({3: 2000.0}), 3 * HOUR_S, start_h)
    assert times.size > 0 and np.all((times >= window_s[0]) & (times < window_s[1]))


def test_profile_wraps_past_midnight():
    times = flow_arrival_times_s(np.random.default_rng(4), profile({0: 2000.0}), 3 * HOUR_S, 23.5)
    assert times.size > 0 and np.all((times >= 1800.0) & (times < 1800.0 + HOUR_S))


def test_zero_rates_give_no_arrivals():
    assert flow_arrival_times_s(np.random.default_rng(1), profile({}), 10 * HOUR_S, 0.0).size == 0
    assert flow_arrival_times_s(np.random.default_rng(1), 0.0, 10 * HOUR_S, 0.0).size == 0


def test_a_profile_needs_24_rates():
    with pytest.raises(InputError, match="vehicles_per_hour"):
        hourly_rates_per_s([100.0] * 23)


def sequential_push_back(times, headway, duration_s):
    """The headway rule as written, one arrival after the other."""
    pushed = []
    for time in times:
        pushed.append(max(time, pushed[-1] + headway) if pushed else time)
    return np.array([time for time in pushed if time < duration_s])


def test_push_back_by_hand():
    np.testing.assert_array_equal(push_back(np.array([0.0, 0.5, 1.0, 5.0]), 1.0, 10.0), [0.0, 1.0, 2.0, 5.0])
    np.testing.assert_array_equal(push_back(np.array([0.0, 0.5, 4.0, 4.2]), 1.0, 4.5), [0.0, 1.0, 4.0])
    assert push_back(np.array([]), 1.0, 4.5).size == 0


def test_push_back_headway_order_and_unaffected_arrivals():
    headway, duration_s = 3.2, 2 * HOUR_S  # more than the mean gap (3 s): the queue grows, the last ones drop
    times = flow_arrival_times_s(np.random.default_rng(3), 1200.0, duration_s, 0.0)
    pushed = push_back(times, headway, duration_s)
    reference = sequential_push_back(times, headway, duration_s)
    assert pushed.size == reference.size < times.size
    np.testing.assert_allclose(pushed, reference, rtol=0.0, atol=1.0e-9)
    assert np.all(np.diff(pushed) >= headway - 1.0e-9)
    assert np.all(pushed >= times[:pushed.size])
    previous = np.concatenate(([-np.inf], reference[:-1]))
    unaffected = times[:reference.size] >= previous + headway
    assert unaffected.sum() > 0 and np.array_equal(pushed[unaffected], times[:pushed.size][unaffected])


def test_speeds_follow_the_truncated_normal():
    count = 40_000
    speeds = flow_speeds_m_s(np.random.default_rng(6), count, SPEED)
    lower, upper = (SPEED["min"] - SPEED["mean"]) / SPEED["std"], (SPEED["max"] - SPEED["mean"]) / SPEED["std"]
    mean, variance, kurtosis = stats.truncnorm.stats(lower, upper, loc=SPEED["mean"], scale=SPEED["std"],
                                                     moments="mvk")
    assert speeds.min() >= SPEED["min"] and speeds.max() <= SPEED["max"]
    assert abs(speeds.mean() - mean) < SIGMAS * np.sqrt(variance / count)
    variance_sd = np.sqrt((kurtosis + 2.0) * variance**2 / count)
    assert abs(speeds.var(ddof=1) - variance) < SIGMAS * variance_sd


def test_speeds_without_spread_are_the_mean():
    speeds = flow_speeds_m_s(np.random.default_rng(6), 5, {**SPEED, "std": 0.0})
    np.testing.assert_array_equal(speeds, np.full(5, SPEED["mean"]))


def test_variants_follow_the_mix():
    mix, count = {"car": 0.7, "van": 0.1, "truck": 0.2}, 20_000
    variants = flow_variants(np.random.default_rng(8), count, mix)
    for name, probability in mix.items():
        drawn = np.count_nonzero(variants == name)
        assert abs(drawn - count * probability) < SIGMAS * np.sqrt(count * probability * (1.0 - probability))


def test_flow_vehicles_columns():
    flows = [flow(), flow(lane_offset_m=4.5, direction="-x", vehicles_per_hour=profile({9: 600.0, 10: 60.0}),
                          min_headway_s=3.0)]
    table = flow_vehicles(12, flows, 6 * HOUR_S, 8.0)
    assert set(table.flow_index) == {0, 1} and np.all(np.diff(table.entry_time_s) >= 0.0)
    for index, entry in enumerate(flows):
        rows = table.flow_index == index
        assert np.all(table.lane_offset_m[rows] == entry["lane_offset_m"])
        assert np.all(table.direction[rows] == entry["direction"])
        assert np.all(np.diff(table.entry_time_s[rows]) >= entry["min_headway_s"] - 1.0e-9)
        assert set(table.variant[rows]) <= set(entry["mix"])
    assert np.all((table.speed_m_s >= SPEED["min"]) & (table.speed_m_s <= SPEED["max"]))
    clock_h = np.floor(8.0 + table.entry_time_s[table.flow_index == 1] / HOUR_S)
    assert set(clock_h) <= {9.0, 10.0}


def test_scheduled_vehicles_merged_in_time_order():
    scheduled = [{"time_s": 120.0, "variant": "truck", "lane_offset_m": 1.0, "direction": "+x", "speed_m_s": 20.0},
                 {"time_s": 5.0, "variant": "crane", "lane_offset_m": 2.0, "direction": "-x", "speed_m_s": 8.0}]
    table = vehicle_events(1, [flow()], scheduled, 600.0, 12.0)
    flows_only = flow_vehicles(1, [flow()], 600.0, 12.0)
    assert len(table) == len(flows_only) + 2 and np.all(np.diff(table.entry_time_s) >= 0.0)
    np.testing.assert_array_equal(table.entry_time_s[table.flow_index == 0], flows_only.entry_time_s)
    for entry in scheduled:
        row = np.flatnonzero((table.flow_index == SCHEDULED) & (table.entry_time_s == entry["time_s"]))
        assert row.size == 1
        assert (table.variant[row[0]], table.lane_offset_m[row[0]], table.direction[row[0]],
                table.speed_m_s[row[0]]) == (entry["variant"], entry["lane_offset_m"], entry["direction"],
                                             entry["speed_m_s"])
    assert len(set(table.name)) == len(table) and all(ROS_NAME_TOKEN.match(name) for name in table.name)
    assert list(table.name) == [f"v{i:06d}" for i in range(len(table))]


def columns(table, rows=slice(None)):
    return [table.entry_time_s[rows], table.lane_offset_m[rows], table.direction[rows], table.speed_m_s[rows],
            table.variant[rows]]


def same(first, second) -> bool:
    return all(np.array_equal(a, b) for a, b in zip(columns(first), columns(second)))


def test_same_seed_same_table_and_another_seed_another():
    flows = [flow(), flow(lane_offset_m=4.5, direction="-x")]
    assert same(flow_vehicles(7, flows, HOUR_S, 6.0), flow_vehicles(7, flows, HOUR_S, 6.0))
    assert not same(flow_vehicles(7, flows, HOUR_S, 6.0), flow_vehicles(8, flows, HOUR_S, 6.0))


def test_streams_are_independent():
    flows = [flow(), flow(lane_offset_m=4.5, direction="-x")]
    table = flow_vehicles(7, flows, 2 * HOUR_S, 6.0)
    new_mix = flow_vehicles(7, [flows[0], {**flows[1], "mix": {"car": 0.1, "truck": 0.9}}], 2 * HOUR_S, 6.0)
    new_rate = flow_vehicles(7, [flows[0], {**flows[1], "vehicles_per_hour": 900.0}], 2 * HOUR_S, 6.0)
    mine, theirs = table.flow_index == 0, table.flow_index == 1
    for changed in (new_mix, new_rate):
        kept = changed.flow_index == 0
        assert all(np.array_equal(a, b) for a, b in zip(columns(table, mine), columns(changed, kept)))
    other = new_mix.flow_index == 1
    for before, after in zip(columns(table, theirs)[:4], columns(new_mix, other)[:4]):
        np.testing.assert_array_equal(before, after)
    assert not np.array_equal(table.variant[theirs], new_mix.variant[other])


def test_streams_follow_the_documented_rule():
    """Flow f's arrivals, speeds and variants from default_rng([seed, FLOW_STREAM_KEY, f, 0 | 1 | 2])."""
    seed, flows, duration_s = 21, [flow(), flow(vehicles_per_hour=600.0, min_headway_s=0.0)], HOUR_S
    table = flow_vehicles(seed, flows, duration_s, 0.0)
    for index, entry in enumerate(flows):
        arrivals_rng, speeds_rng, variants_rng = (np.random.default_rng([seed, FLOW_STREAM_KEY, index, purpose])
                                                  for purpose in range(3))
        times = push_back(flow_arrival_times_s(arrivals_rng, entry["vehicles_per_hour"], duration_s, 0.0),
                          entry["min_headway_s"], duration_s)
        rows = table.flow_index == index
        np.testing.assert_array_equal(table.entry_time_s[rows], times)
        np.testing.assert_array_equal(table.speed_m_s[rows], flow_speeds_m_s(speeds_rng, times.size, SPEED))
        np.testing.assert_array_equal(table.variant[rows], flow_variants(variants_rng, times.size, entry["mix"]))
