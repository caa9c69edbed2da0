"""Progress bars for long jobs (studies, recovery, long analyses), on tqdm.

On a terminal: tqdm's bar. Elsewhere (CI logs, a pipe, a file): one plain line every few seconds
and a last one at the end, never carriage returns.
"""

from __future__ import annotations

import sys
from typing import IO

from tqdm import tqdm

LOG_INTERVAL = 5.0  # s between lines when stderr is not a terminal


class _LineStream:
    """What tqdm writes, turned into whole lines: each refresh becomes one line."""

    def __init__(self, stream: IO[str]) -> None:
        self.stream = stream

    def write(self, text: str) -> None:
        text = text.replace("\r", "").strip()
        if text:
            self.stream.write(text + "\n")

    def flush(self) -> None:
        self.stream.flush()


def progress(total: float | None, description: str, unit: str = "it", enabled: bool = True,
             stream: IO[str] | None = None, unit_scale: bool = False) -> tqdm:
    """A tqdm bar (``.update(n)``, ``.close()``, a context manager); ``enabled=False``: silent."""
    stream = sys.stderr if stream is None else stream
    interactive = hasattr(stream, "isatty") and stream.isatty()
    return tqdm(total=total, desc=description, unit=unit, unit_scale=unit_scale, disable=not enabled,
                file=stream if interactive else _LineStream(stream), dynamic_ncols=interactive,
                mininterval=0.25 if interactive else LOG_INTERVAL, ascii=not interactive, leave=True)
