"""Which ROS domain the swim runs on: one where no other node closes the loop (publishes states,
commands or joint offsets), which would answer this swim's states. Observers (recorders, viewers, any
node that publishes none of those topics) may be there: a swim joins them."""

from __future__ import annotations

import random
import time
from collections.abc import Callable

import rclpy

from snake_energy.launch.plan import DOMAIN_CHECK_NODE, MAX_DOMAIN_ID, LaunchError
from snake_sim import topics
from snake_sim.ros.publisher_lock import UNKNOWN_NODE

# s of discovery before a domain counts as free: a newcomer often learns of the participants already
# there at once, but some only at their next periodic announcement (Fast DDS: every 3 s; seen with a
# running swim, whose nodes come into view one at a time). A loop publisher ends the listen early.
DISCOVERY_LISTEN = 3.5


def graph_on(domain: int, listen: float = DISCOVERY_LISTEN) -> tuple[list[str], list[str]]:
    """(every node on ``domain``, the nodes among them that publish a loop topic), after ``listen``
    seconds of discovery on this machine (less when a loop publisher shows up early)."""


    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node(DOMAIN_CHECK_NODE, context=context)
    names: set[str] = set()
    looping: set[str] = set()
    try:
        start = time.monotonic()
        while time.monotonic() < start + listen:
            names |= {f"{ns.rstrip('/')}/{name}" for name, ns in node.get_node_names_and_namespaces()
                      if name != DOMAIN_CHECK_NODE}
            for topic in topics.LOOP_INPUTS:
                looping |= {"(a node discovery has not named yet)" if i.node_name == UNKNOWN_NODE else
                            f"{i.node_namespace.rstrip('/')}/{i.node_name}"
                            for i in node.get_publishers_info_by_topic(topic)}
            # Nodes and their endpoints arrive one participant at a time, some only at the others' next
            # periodic announcement (docs/ros.md: the domain check): only the whole listen can say that none loops.
            if looping:
                break
            time.sleep(0.1)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
    return sorted(names), sorted(looping)


def foreign_nodes(domain: int, listen: float = DISCOVERY_LISTEN) -> list[str]:
    """The nodes already on ``domain``."""
    return graph_on(domain, listen)[0]


def requested_domain(requested: int | None, environment: str | None) -> int | None:
    """--domain-id, else $ROS_DOMAIN_ID, checked; None when neither is set."""
    if requested is not None or not environment:
        return requested
    try:
        value = int(environment)
    except ValueError:
        raise LaunchError(f"ROS_DOMAIN_ID must be a whole number, got {environment!r}") from None
    if not 0 <= value <= MAX_DOMAIN_ID:
        raise LaunchError(f"ROS_DOMAIN_ID must be 0-{MAX_DOMAIN_ID}, got {value}")
    return value


def choose_domain(requested: int | None, environment: str | None, attempts: int = 5,
                  graph: Callable[[int], tuple[list[str], list[str]]] = graph_on) -> tuple[int, list[str]]:
    """A domain where no other node closes the loop: two swims on one domain would answer each other's
    states and both report the same wrong numbers. A domain the user chose (--domain-id or
    $ROS_DOMAIN_ID) is refused only when another node publishes a loop topic there (observers may
    watch and record); one chosen here has no nodes at all. Returns the domain and the observers on it."""
    chosen = requested_domain(requested, environment)
    if chosen is not None:
        observers, busy = graph(chosen)
        if busy:
            raise LaunchError(f"ROS domain {chosen} already has a loop: {', '.join(busy[:4])}"
                              f"{' ...' if len(busy) > 4 else ''} publishes states, commands or joint offsets "
                              "(another swim?); choose another --domain-id")
        return chosen, observers
    for _ in range(attempts):
        domain = random.randint(1, 100)
        if not graph(domain)[0]:
            return domain, []
    raise LaunchError(f"no free ROS domain found in {attempts} tries; give --domain-id")
