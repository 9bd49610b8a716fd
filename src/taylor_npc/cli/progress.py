"""Progress lines with an ETA for the subcommands that take more than a few seconds.

One line per finished item on stderr (or the stream given), so it reads the same in a
terminal, a CI log and a pipe: ``[3/20] label  0:04 elapsed, ETA 0:23``. The ETA is the
mean time per finished item times the items left; ``--quiet`` passes ``stream=None``.
"""

from __future__ import annotations

import math
import sys
import time
from typing import IO

__all__ = ["Progress", "format_duration"]


def format_duration(seconds: float) -> str:
    """``m:ss`` (or ``h:mm:ss`` from an hour on); ``--:--`` when not finite."""
    if not math.isfinite(seconds):
        return "--:--"
    s = round(seconds)
    h, rest = divmod(s, 3600)
    m, s = divmod(rest, 60)
    return f"{h:d}:{m:02d}:{s:02d}" if h else f"{m:d}:{s:02d}"


class Progress:
    """Counts finished items out of ``total`` and prints one line per item with an ETA.

    Parameters
    ----------
    total : int
        Number of items the command will finish.
    stream : text stream or None
        Where the lines go (default stderr); ``None`` prints nothing.
    """

    def __init__(self, total: int, stream: IO[str] | None = sys.stderr) -> None:
        self.total, self.stream, self.done = total, stream, 0
        self.t0 = time.monotonic()

    def step(self, label: str) -> None:
        """One more item finished; print its line."""
        self.done += 1
        if self.stream is None:
            return
        elapsed = time.monotonic() - self.t0
        left = max(self.total - self.done, 0)
        eta = elapsed / self.done * left if self.done else float("inf")
        width = len(str(self.total))
        self.stream.write(f"[{self.done:{width}d}/{self.total}] {label}  "
                          f"{format_duration(elapsed)} elapsed, ETA {format_duration(eta)}\n")
        self.stream.flush()
