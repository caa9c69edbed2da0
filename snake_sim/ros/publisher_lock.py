"""Trust one publisher per input topic: a result must come from the swim's own nodes only.

A node's result depends on a few inputs (the monitor's /snake/applied_work and /snake/odom, the
controller's /snake/joint_offset_stamped, the guidance's /snake/odom). A stray publisher on one of
them (a second swim, a played bag, a user's script) would mix its messages in, and the node would
report a wrong number that looks right. The first publisher seen is locked in by its GID; while it
lives, any other publisher on the topic is an intruder: the node refuses the topic's messages while
more than one publisher is there (it cannot tell whose a message is: rclpy's message info carries no
GID, and the EventsExecutor cannot deliver message info at all, docs/ros.md) and reports the intruder
as an ERROR, which stops a swim. When the locked publisher is gone and exactly one remains (a
restarted node), that one is locked in instead.

ROS-free: the node feeds it the graph, as (GID, node name) pairs, and the publisher count at each message.
"""

from __future__ import annotations

from collections.abc import Iterable

UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"  # what the graph reports before discovery has named the node


class PublisherLock:
    """Which publisher a topic is taken from: the one seen first; others are intruders."""
    def __init__(self, topic: str) -> None:
        self.topic = topic
        self.gid: bytes | None = None
        self.node_name = ""
        self.refused = 0  # messages refused while the topic had more than one publisher
        self.intruder: str | None = None  # node name of a second publisher seen in the graph

    def on_graph(self, publishers: Iterable[tuple[bytes, str]]) -> None:
        """The topic's publishers now, as (GID, node name)."""
        present = {gid: ("" if name == UNKNOWN_NODE else name) for gid, name in publishers}
        if (self.gid is None or self.gid not in present) and len(present) == 1:
            ((self.gid, self.node_name),) = present.items()
        elif self.gid is not None and present.get(self.gid):  # discovery may name a node only after its endpoints
            self.node_name = present[self.gid]
        others = sorted(name or "(not yet named)" for gid, name in present.items() if gid != self.gid)
        if others and (self.intruder is None or "(not yet named)" in self.intruder):
            # Locked: the others are intruders. Never locked (several from the first look): all of them.
            self.intruder = others[0] if self.gid is not None else ", ".join(others)

    def admit(self, publisher_count: int) -> bool:
        """Whether a message that arrived while the topic had ``publisher_count`` publishers is used."""
        if publisher_count <= 1:
            return True
        self.refused += 1
        return False

    @property
    def problem(self) -> str | None:
        """One line for the node's diagnostics, or None while only one publisher has spoken. It names no
        count, so a status repeated every second reads the same (and is reported once)."""
        if self.intruder is not None and self.gid is None:
            return (f"several publishers of {self.topic} from the start (nodes {self.intruder}): their messages "
                    "are refused and this run's results are not trusted")
        if self.intruder is not None:
            besides = f", besides {self.node_name!r}" if self.node_name else ""
            return (f"a second publisher of {self.topic} (node {self.intruder!r}{besides}): its messages are "
                    "refused and this run's results are not trusted")
        if self.refused:
            return (f"refused messages on {self.topic} sent while it had several publishers: this run's results "
                    "are not trusted")
        return None
