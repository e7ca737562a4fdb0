"""The nodes' timing decisions (vbi.node_timing), on given times: no clock, no sleep."""

from vbi.node_timing import FIRST_REPORT_S, REPORT_INTERVAL_S, Pacer, Ticker, Wait


def test_a_wait_expires_after_its_timeout_unless_the_peer_progresses():
    wait = Wait(10.0, start=100.0, progress=0)
    assert not wait.expired(110.0) and wait.expired(110.5)
    wait.progressed(0, 108.0)  # no change: the deadline stays
    assert wait.expired(110.5)
    wait.progressed(1, 108.0)  # progress: 10 s from now
    assert not wait.expired(117.9) and wait.expired(118.1)


def test_a_wait_is_reported_after_its_first_delay_then_at_intervals():
    wait = Wait(60.0, start=0.0)
    times = [0.5 * k for k in range(1, 41)]  # 0.5 .. 20 s
    reported = [now for now in times if wait.report_due(now)]
    assert reported[0] == FIRST_REPORT_S + 0.5
    assert all(b - a >= REPORT_INTERVAL_S for a, b in zip(reported, reported[1:]))
    assert reported == [2.5, 8.0, 13.5, 19.0]


def test_a_ticker_ticks_once_per_interval_and_counts():
    ticker = Ticker(0.5, last=10.0)
    ticks = [now for now in (10.2, 10.5, 10.7, 11.0, 11.6) if ticker.due(now)]
    assert ticks == [10.5, 11.0, 11.6] and ticker.count == 3
    assert Ticker(0.5).due(0.5)  # last 0: the first tick is due at once


def test_a_pacer_keeps_the_samples_in_step_with_the_wall_clock():
    pacer = Pacer(2.0)  # twice as fast as real time
    assert pacer.delay_s(1_000_000_000, now=50.0) == 0.0  # the first sample fixes t = 1 s at 50 s wall time
    assert pacer.delay_s(3_000_000_000, now=50.25) == 0.75  # t = 3 s is due 1 s of wall time later
    assert pacer.wall_duration_s(10.0) == 5.0


def test_an_unpaced_run_never_waits():
    pacer = Pacer(0.0)
    assert not pacer.paced and pacer.delay_s(5_000_000_000, now=1.0) == 0.0 and pacer.wall_duration_s(10.0) == 0.0
