"""``snake-bag VERB ...``: the ``ros2 bag`` verbs for this project's bags (and any rosbag2 MCAP bag).

    snake-bag record  -o BAG [-a | TOPIC ... | -e REGEX] [-x REGEX] [--max-bag-size B] [--max-bag-duration S]
    snake-bag play    BAG [-r RATE] [-l] [--topics T ...] [--start-offset S] [--clock [HZ]]
    snake-bag info    BAG
    snake-bag recover BAG        (alias: reindex)
    snake-bag analyze BAG [--json] [--csv] [--animate FILE.gif|FILE.mp4] ...

``recorder`` and ``player`` are record and play as node executables (``ros2 run underwater_snake recorder``).
``info``, ``recover`` and ``analyze`` need no ROS runtime; ``record`` and ``play`` take ``--ros-args``.
``analyze`` is the energy analysis of ``snake_energy.analysis``, a layer above this package: the
``snake-bag`` executable (:mod:`snake_energy.analysis.bag_cli`) hands it to :func:`main` as an extra verb.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping

from snake_sim.bag import info, recover

Verb = Callable[[list[str]], int]


def record(argv: list[str]) -> int:
    """``snake-bag record``: the recorder node with ``argv`` as its arguments."""
    from snake_sim.bag.ros import recorder_node  # costly: rclpy

    return recorder_node.main(["snake-bag record", *argv])


def play(argv: list[str]) -> int:
    """``snake-bag play``: the player node with ``argv`` as its arguments."""
    from snake_sim.bag.ros import player_node  # costly: rclpy

    return player_node.main(["snake-bag play", *argv])


VERBS: dict[str, Verb] = {"record": record, "play": play, "info": info.main, "recover": recover.main,
                          "reindex": recover.main}


def main(argv: list[str] | None = None, extra_verbs: Mapping[str, Verb] | None = None) -> int:
    """Run the verb ``argv[0]`` on the rest of ``argv``; 2 with one line for a verb that does not exist."""
    argv = sys.argv[1:] if argv is None else list(argv)
    verbs = {**VERBS, **(extra_verbs or {})}
    if not argv or argv[0] in ("-h", "--help"):
        print((__doc__ or "").strip())
        return 0 if argv else 2
    verb, rest = argv[0], argv[1:]
    if verb not in verbs:
        print(f"snake-bag: unknown verb {verb!r}; one of {', '.join(verbs)}", file=sys.stderr)
        return 2
    return verbs[verb](rest)


if __name__ == "__main__":
    sys.exit(main())
