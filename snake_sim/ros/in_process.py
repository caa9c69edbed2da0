"""Hand-off between nodes composed in one process, in the spirit of rclcpp's intra-process delivery.

rclpy has no intra-process communication: a message between two nodes of one process goes through
Fast DDS, a copy, a listener thread and the executor's dispatch, and the receiver decodes the bytes
the sender has just encoded. In ``swim --composed`` that plumbing cost several times the physics of
a step. Here the simulator hands each state, and the controller each command, straight to the other
node as the arrays the message carries; both still publish the same bytes on their topics for every
subscriber (the recorder, a viewer, the energy monitor when it reads them).

A recorder in the process takes what the nodes publish on their busy topics the same way
(:func:`record_as_published`): the same bytes, without a subscription; through Fast DDS each message
to a reader in the same process cost the loop more than the recorder's own writing.

Handing over inside the publishing callback would run the receiver in the middle of the sender's
work, and recurse without end in lockstep (a state's answer steps the simulator, which publishes the
next state, ...). Deliveries therefore go through a :class:`Trampoline`: a queue that a task of the
executor drains in order, one delivery after another, giving the executor its turn (services, timers,
a pause) at least every ``budget`` seconds.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable

from rclpy.serialization import serialize_message

BUDGET = 0.002  # s of hand-offs before the executor serves the process's other callbacks


class Trampoline:
    """Runs posted deliveries in order from the executor, never one inside another or inside the caller."""

    def __init__(self, executor, budget: float = BUDGET) -> None:
        self.queue: deque[tuple[Callable, tuple]] = deque()
        self.budget = budget
        self.scheduled = False
        self.closed = False
        self.delivered = 0
        self.executor = executor

    def post(self, deliver: Callable, *args) -> None:
        """Queue ``deliver(*args)`` for the executor's next turn."""
        if self.closed:
            return
        self.queue.append((deliver, args))
        if not self.scheduled:
            self.scheduled = True
            self.executor.create_task(self.drain)  # the EventsExecutor has no guard conditions; tasks it has

    def close(self) -> None:
        """Deliver nothing more: the loop stops here (a task already with the executor finds nothing to do)."""
        self.closed = True
        self.queue.clear()

    def drain(self) -> None:
        """Deliver what is queued, and what those deliveries post, until the queue is empty or the budget
        is spent (then the rest in a new task, after the executor's other work)."""
        self.scheduled = False
        if self.closed:
            return
        deadline = time.perf_counter() + self.budget
        while self.queue:
            deliver, args = self.queue.popleft()
            self.scheduled = True  # what this delivery posts waits in the queue for this loop
            try:
                deliver(*args)
            finally:
                self.scheduled = False
            self.delivered += 1
            if self.queue and time.perf_counter() > deadline:
                self.scheduled = True
                self.executor.create_task(self.drain)
                return


def record_as_published(publisher, record: Callable[[str, bytes], None]) -> None:
    """From now on every message ``publisher`` (an rclpy Publisher) sends also goes to ``record`` as
    (topic, its CDR bytes), right after it is published."""
    publish, topic = publisher.publish, publisher.topic_name

    def publish_and_record(msg) -> None:
        publish(msg)
        if not isinstance(msg, bytes):
            msg = serialize_message(msg)
        record(topic, msg)

    publisher.publish = publish_and_record
