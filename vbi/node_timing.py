"""The timing decisions of the suite's nodes, transport-free: a wait with its timeout and its log lines
(:class:`Wait`), a regular tick (:class:`Ticker`: the bridge's heartbeat and repeated status, a vehicle's repeated
hello) and the pacing of published samples to the wall clock (:class:`Pacer`, the ``real_time_factor``
parameter). Times are ``time.monotonic()`` seconds, passed in; no ROS import, no sleeping here.
"""

from __future__ import annotations

#: A wait is first reported this long after it started (s), then every :data:`REPORT_INTERVAL_S`.
FIRST_REPORT_S = 2.0
REPORT_INTERVAL_S = 5.0


class Wait:
    """A wait for a peer: it expires ``timeout_s`` after its start or after the peer's last progress, and is due
    to be reported :data:`FIRST_REPORT_S` after its start, then every :data:`REPORT_INTERVAL_S`.

    Parameters
    ----------
    timeout_s : float
        The longest wait without progress.
    start : float
        When the wait started.
    progress : object, optional
        What the peer reports it has done so far (see :meth:`progressed`).
    """

    def __init__(self, timeout_s: float, start: float, progress=None):
        self.timeout_s = timeout_s
        self.deadline = start + timeout_s
        self.next_report = start + FIRST_REPORT_S
        self.seen = progress

    def progressed(self, progress, now: float) -> None:
        """Restart the timeout if the peer's ``progress`` changed: a peer that is busy for long (publishing many
        topics) is not taken for a lost one."""
        if progress != self.seen:
            self.seen, self.deadline = progress, now + self.timeout_s

    def expired(self, now: float) -> bool:
        """Whether the wait has lasted ``timeout_s`` without progress."""
        return now > self.deadline

    def report_due(self, now: float) -> bool:
        """Whether to say what is awaited now (then not again for :data:`REPORT_INTERVAL_S`)."""
        if now <= self.next_report:
            return False
        self.next_report = now + REPORT_INTERVAL_S
        return True


class Ticker:
    """Something done every ``interval_s``: :meth:`due` says when, counting the ticks.

    Parameters
    ----------
    interval_s : float
        The time between ticks.
    last : float
        When the last tick was (0: the first is due at once).
    """

    def __init__(self, interval_s: float, last: float = 0.0):
        self.interval_s, self.last, self.count = interval_s, last, 0

    def due(self, now: float) -> bool:
        """Whether a tick is due at ``now`` (then it is counted and the next one is ``interval_s`` later)."""
        if now - self.last < self.interval_s:
            return False
        self.last = now
        self.count += 1
        return True


class Pacer:
    """Samples published in step with the wall clock, ``real_time_factor`` times as fast (0: as fast as possible):
    the first paced sample fixes the wall time of t = 0.

    Parameters
    ----------
    real_time_factor : float
        Simulated seconds per wall second; 0 (or less) for no pacing.
    """

    def __init__(self, real_time_factor: float):
        self.real_time_factor = real_time_factor
        self.wall_start: float | None = None

    @property
    def paced(self) -> bool:
        return self.real_time_factor > 0

    def delay_s(self, time_ns: int, now: float) -> float:
        """How long to wait before the sample stamped ``time_ns`` goes out (0 or less: it is due)."""
        if not self.paced:
            return 0.0
        if self.wall_start is None:
            self.wall_start = now - time_ns / 1e9 / self.real_time_factor
        return self.wall_start + time_ns / 1e9 / self.real_time_factor - now

    def wall_duration_s(self, duration_s: float) -> float:
        """The wall time a paced run of ``duration_s`` simulated seconds takes (0 unpaced)."""
        return duration_s / self.real_time_factor if self.paced else 0.0
