"""``snake-bag VERB ...``: the ``ros2 bag`` verbs for this project's bags (and any rosbag2 MCAP bag).

    snake-bag record  -o BAG [-a | TOPIC ... | -e REGEX] [-x REGEX] [--max-bag-size B] [--max-bag-duration S]
    snake-bag play    BAG [-r RATE] [-l] [--topics T ...] [--start-offset S] [--clock [HZ]]
    snake-bag info    BAG
    snake-bag recover BAG        (alias: reindex)
    snake-bag analyze BAG [--json] [--csv] [--animate FILE.gif|FILE.mp4] ...

``recorder`` and ``player`` are record and play as node executables (``ros2 run underwater_snake recorder``).
``info``, ``recover`` and ``analyze`` need no ROS runtime; ``record`` and ``play`` take ``--ros-args``.
"""

from __future__ import annotations

import sys


def _record(argv: list[str]) -> int:
    from snake_sim.bag import recorder_node

    return recorder_node.main(["snake-bag record", *argv])


def _play(argv: list[str]) -> int:
    from snake_sim.bag import player_node

    return player_node.main(["snake-bag play", *argv])


def _info(argv: list[str]) -> int:
    from snake_sim.bag import info

    return info.main(argv)


def _recover(argv: list[str]) -> int:
    from snake_sim.bag import recover

    return recover.main(argv)


def _analyze(argv: list[str]) -> int:
    from . import analyze

    return analyze.main(argv)


VERBS = {"record": _record, "play": _play, "info": _info, "recover": _recover, "reindex": _recover,
         "analyze": _analyze}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__.strip())
        return 0 if argv else 2
    verb, rest = argv[0], argv[1:]
    if verb not in VERBS:
        print(f"snake-bag: unknown verb {verb!r}; one of {', '.join(VERBS)}", file=sys.stderr)
        return 2
    return VERBS[verb](rest)


if __name__ == "__main__":
    sys.exit(main())
