"""rclpy QoS profiles to and from the bag's plain :class:`~snake_sim.bag.qos.QosProfile` (recorder, player)."""

from __future__ import annotations

from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

from snake_sim.bag.qos import INFINITE_NS, QosDuration, QosProfile


def qos_to_profile(q: QoSProfile) -> QosProfile:
    """What a publisher offers, as the bag stores it."""

    def duration(d: Duration) -> QosDuration:
        return QosDuration.from_nanoseconds(int(d.nanoseconds))

    return QosProfile(history=q.history.name.lower(), depth=int(q.depth), reliability=q.reliability.name.lower(),
                      durability=q.durability.name.lower(), deadline=duration(q.deadline),
                      lifespan=duration(q.lifespan), liveliness=q.liveliness.name.lower(),
                      liveliness_lease_duration=duration(q.liveliness_lease_duration),
                      avoid_ros_namespace_conventions=bool(q.avoid_ros_namespace_conventions))


def _policy(enum, name: str, default):
    try:
        return enum[name.upper()]
    except KeyError:
        return default


def profile_to_qos(p: QosProfile) -> QoSProfile:
    """A profile for republishing what was recorded (history keep_last or keep_all, depth at least 1)."""
    history = _policy(HistoryPolicy, p.history, HistoryPolicy.KEEP_LAST)
    if history not in (HistoryPolicy.KEEP_LAST, HistoryPolicy.KEEP_ALL):
        history = HistoryPolicy.KEEP_LAST
    depth = p.depth or 100  # discovery reports depth 0 (unknown): keep a deep queue
    profile = QoSProfile(history=history, depth=depth,
                         reliability=_policy(ReliabilityPolicy, p.reliability, ReliabilityPolicy.RELIABLE),
                         durability=_policy(DurabilityPolicy, p.durability, DurabilityPolicy.VOLATILE),
                         liveliness=_policy(LivelinessPolicy, p.liveliness, LivelinessPolicy.AUTOMATIC))
    for key in ("deadline", "lifespan", "liveliness_lease_duration"):
        ns = getattr(p, key).nanoseconds
        if 0 < ns < INFINITE_NS:
            setattr(profile, key, Duration(nanoseconds=ns))
    return profile
