"""The ``snake-bag`` executable: the bag verbs of :mod:`snake_sim.bag.cli` and the energy analysis.

The bag core sits in the bottom layer and cannot import the energy analysis, so the executable is
this module, one layer up, handing ``analyze`` to the bag CLI as one more verb.
"""

from __future__ import annotations

import sys

from snake_sim.bag import cli


def analyze(argv: list[str]) -> int:
    """``snake-bag analyze``: the energy analysis of a bag."""
    from snake_energy.analysis import analyze as analysis  # costly: matplotlib, numba

    return analysis.main(argv)


def main(argv: list[str] | None = None) -> int:
    """``snake-bag VERB ...`` with every verb, ``analyze`` included."""
    return cli.main(argv, {"analyze": analyze})


if __name__ == "__main__":
    sys.exit(main())
