"""Which ROS domain the swim runs on: one where no other swim's nodes would answer its states."""

from __future__ import annotations

import random
import time
from collections.abc import Callable

from .plan import MAX_DOMAIN_ID, LaunchError

# s of discovery before a domain counts as free: loopback discovery takes well under a second on a quiet
# machine, but a running lockstep swim saturates both cores and its participants then answer a newcomer
# late. A busy domain ends the listen early.
DISCOVERY_LISTEN = 2.5


def foreign_nodes(domain: int, listen: float = DISCOVERY_LISTEN) -> list[str]:
    """The nodes already on ``domain`` (after ``listen`` seconds of discovery on this machine)."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node("swim_domain_check", context=context)
    names: set[str] = set()
    try:
        start = time.monotonic()
        while time.monotonic() < start + listen:
            names |= {f"{ns.rstrip('/')}/{name}" for name, ns in node.get_node_names_and_namespaces()
                      if name != "swim_domain_check"}
            if names and time.monotonic() > start + 0.3:  # a moment more: name them all
                break
            time.sleep(0.1)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
    return sorted(names)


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
                  nodes_on: Callable[[int], list[str]] = foreign_nodes) -> int:
    """A domain no other node uses: two swims on one domain would answer each other's states and both
    report the same wrong numbers. A domain the user chose (--domain-id or $ROS_DOMAIN_ID) is checked and
    refused when busy; one chosen here is replaced by another free one."""
    chosen = requested_domain(requested, environment)
    if chosen is not None:
        busy = nodes_on(chosen)
        if busy:
            raise LaunchError(f"ROS domain {chosen} is in use by {', '.join(busy[:4])}"
                              f"{' ...' if len(busy) > 4 else ''} (another swim?); choose another --domain-id")
        return chosen
    for _ in range(attempts):
        domain = random.randint(1, 100)
        if not nodes_on(domain):
            return domain
    raise LaunchError(f"no free ROS domain found in {attempts} tries; give --domain-id")
