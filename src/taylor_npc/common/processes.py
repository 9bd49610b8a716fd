"""Whether the process that left something behind (a lock, a partial folder) still lives."""

from __future__ import annotations

from pathlib import Path

__all__ = ["start_time", "is_gone"]


def start_time(pid: int) -> str | None:
    """Start time of a process (clock ticks since boot, ``/proc/PID/stat`` field 22);
    None when there is no such process.

    Recorded with a pid, it tells a live owner from a new process that got the pid of
    a dead one.
    """
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat.rsplit(")", 1)[1].split()[19]


def is_gone(pid: int, started: str | None) -> bool:
    """True when process ``pid`` started at ``started`` (:func:`start_time`) has ended:
    no such pid, or the pid now belongs to a process started at another time."""
    now = start_time(pid)
    return now is None or now != started
