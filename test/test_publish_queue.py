"""The nodes' shared publication helpers (vbi/ros/common.py) against hand-counted cases: the publish queue's
batches and slices, the awaited subscribers of each wait_for_subscribers setting, the drop count."""

from __future__ import annotations

import numpy as np

from vbi.ros.batch_serializer import PUBLISH_BATCH_STEPS
from vbi.ros.publishing import PublishQueue, awaited_subscribers, subscribers_ready


class FakePublisher:
    def __init__(self, subscribers: int):
        self.subscribers = subscribers

    def get_subscription_count(self) -> int:
        return self.subscribers


def queue_of(slice_rows: int):
    published = []
    queue = PublishQueue(lambda commits: [{"samples": np.arange(a, b)} for a, b in commits],
                         lambda rows: published.append(rows["samples"].tolist()), slice_rows)
    return queue, published


def test_a_due_batch_is_published_in_slices():
    queue, published = queue_of(slice_rows=4)
    queue.add((0, 3), 3)
    queue.add((3, 3 + PUBLISH_BATCH_STEPS), PUBLISH_BATCH_STEPS)  # due: PUBLISH_BATCH_STEPS steps or more
    assert queue.publish() is True
    assert published == [[0, 1, 2], [3]]  # at most 4 rows a call, across the commits
    assert queue.publish() is True and published[-1] == [4, 5, 6, 7]
    assert queue.publish(force=True) is False
    assert sum(len(rows) for rows in published) == 3 + PUBLISH_BATCH_STEPS
    assert published[-1][-1] == 2 + PUBLISH_BATCH_STEPS


def test_an_eager_queue_publishes_a_batch_at_once():
    queue, published = queue_of(slice_rows=10)
    queue.add((0, 2), 2)
    assert queue.publish(eager=True) is False and published == [[0, 1]]


def test_the_awaited_subscribers_of_each_setting():
    sensor, clock = FakePublisher(2), FakePublisher(1)
    streams = [(sensor, "/a"), (clock, "/clock")]
    awaited, line = awaited_subscribers(streams, 2, None, at_most_one=clock)
    assert awaited == [(sensor, 2), (clock, 1)] and line == "waiting for 2 subscriber(s) per stream"
    assert subscribers_ready(awaited) and not subscribers_ready([(sensor, 3)])
    assert awaited_subscribers(streams, 0, {"/a"}) == ([], "not waiting for subscribers")
    assert awaited_subscribers(streams, -1, None) == ([], "no recorder: not waiting")
    assert awaited_subscribers(streams, -1, {"/clock"}) == ([(clock, 1)],
                                                           "waiting for the recorder's subscriptions (1 topics)")
