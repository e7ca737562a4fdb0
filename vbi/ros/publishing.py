"""What a producing node publishes, and when: the queue of committed samples on their way to the streams, and
the subscribers a node waits for before it publishes (the bridge and vehicle nodes)."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable

from vbi.ros.batch_serializer import CommittedBatch


def awaited_subscribers(streams: list[tuple], wait_for_subscribers: int, recorder_topics: set[str] | None,
                        at_most_one=None) -> tuple[list, str]:
    """The (publisher, subscriber count) pairs a node waits for before it publishes its streams, and a line saying
    so: ``wait_for_subscribers`` per stream (at most one on the publisher ``at_most_one``, the bridge's /clock);
    with -1, one on each stream a running recorder announced (``recorder_topics``), none without one.

    Parameters
    ----------
    streams : list of (publisher, topic)
        The node's streams.
    wait_for_subscribers : int
        The node's parameter: subscribers per stream, -1 for the recorder's.
    recorder_topics : set of str or None
        What a running recorder announced it records; None if no recorder was seen.
    at_most_one : Publisher, optional
        A publisher waited for by at most one subscriber.

    Returns
    -------
    tuple of (list, str)
        The pairs and the log line.
    """
    if wait_for_subscribers >= 0:
        count = wait_for_subscribers
        awaited = [(publisher, min(count, 1) if publisher is at_most_one else count)
                   for publisher, _ in streams] if count else []
        return awaited, f"waiting for {count} subscriber(s) per stream" if count else "not waiting for subscribers"
    if recorder_topics is None:
        return [], "no recorder: not waiting"
    awaited = [(publisher, 1) for publisher, topic in streams if topic in recorder_topics]
    return awaited, f"waiting for the recorder's subscriptions ({len(awaited)} topics)"


def subscribers_ready(awaited: list[tuple]) -> bool:
    """Every awaited publisher has its subscribers (:func:`awaited_subscribers`)."""
    return all(publisher.get_subscription_count() >= count for publisher, count in awaited)


class PublishQueue:
    """Committed samples on their way to a node's streams: gathered into batches (:class:`CommittedBatch`), turned
    into rows when a batch is due (``rows(commits)``: a list of mappings of equally long arrays), and published
    (``publish(rows)``) in slices of at most ``slice_rows`` rows per call, so that the lockstep's next message is
    handled between slices."""

    def __init__(self, rows: Callable[[list], Iterable[dict]], publish: Callable[[dict], None], slice_rows: int):
        self.batch = CommittedBatch()
        self.pending: deque[dict] = deque()
        self._rows, self._publish, self.slice_rows = rows, publish, slice_rows

    def add(self, commit, steps: int) -> None:
        """Queue a commit of ``steps`` solver steps."""
        self.batch.add(commit, steps)

    def publish(self, force: bool = False, eager: bool = False) -> bool:
        """Publish the rows of the batch once it is due (or ``eager``, or ``force``d), at most ``slice_rows`` rows
        unless ``force``d (then everything). Returns whether rows are still pending."""
        if self.batch.items and (force or eager or self.batch.due()):
            self.pending.extend(self._rows(self.batch.take()))
        budget = None if force else self.slice_rows
        while self.pending and (budget is None or budget > 0):
            rows = self.pending[0]
            size = len(next(iter(rows.values())))
            count = size if budget is None else min(size, budget)
            self._publish({name: values[:count] for name, values in rows.items()})
            if count == size:
                self.pending.popleft()
            else:
                self.pending[0] = {name: values[count:] for name, values in rows.items()}
            if budget is not None:
                budget -= count
        return bool(self.pending)
