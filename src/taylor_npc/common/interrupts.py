"""SIGTERM and SIGHUP handled like Ctrl-C, and the named phases of a command.

A batch system stops a job with SIGTERM, a closed terminal sends SIGHUP; both should
end a command as Ctrl-C does (its clean-up runs, exit 130 with one message), in every
phase of it, from its first import on. :func:`stop_signals_interrupt` makes them raise
:class:`KeyboardInterrupt` (a :class:`Stop` naming the signal); the command-line entry
points install it before they import anything heavy.

:func:`reached` marks a phase (``import``, ``validation``, ``planning``, ``pool``,
``index`` of ``taylor-npc run``; ``extraction``, an FMU unpacked but not yet marked
complete, in any process). It does nothing unless the environment variable ``TAYLOR_NPC_PHASE_GATE``
is ``PHASE:PATH``: then, at that phase, the process writes ``PATH.reached`` and waits
until the file ``PATH`` exists. The fault tests interrupt a command at each phase that
way, deterministically, without relying on wall time (as the toy system's
``TOY_GATE`` holds a run in flight).
"""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

__all__ = ["Stop", "stop_signals_interrupt", "restore_signals", "reached", "received",
           "last_interrupt",
           "PHASE_GATE"]

PHASE_GATE = "TAYLOR_NPC_PHASE_GATE"


class Stop(KeyboardInterrupt):
    """SIGTERM or SIGHUP, handled like Ctrl-C; ``args[0]`` is the signal's name."""


#: Signals received while the handlers were installed, in order (names).
_RECEIVED: list[str] = []


def received() -> int:
    """How many of the signals handled here have arrived so far.

    An interruption can be swallowed on its way: the :class:`KeyboardInterrupt` raised
    inside an in-process pythonfmu FMU's ``doStep`` becomes that FMU's error and the
    master ends the run as failed. A caller compares this count before and after such a
    call and treats the call as interrupted, not failed, when it changed.
    """
    return len(_RECEIVED)


def last_interrupt() -> KeyboardInterrupt:
    """The exception of the last signal received (:class:`Stop`, or a plain Ctrl-C)."""
    name = _RECEIVED[-1] if _RECEIVED else "SIGINT"
    return KeyboardInterrupt() if name == "SIGINT" else Stop(name)


def _raise_stop(signum: int, frame: Any) -> None:
    name = signal.Signals(signum).name
    _RECEIVED.append(name)
    if signum == signal.SIGINT:
        raise KeyboardInterrupt  # as Python's own handler: the message names no signal
    raise Stop(name)


def stop_signals_interrupt() -> dict[int, Any]:
    """Make SIGTERM and SIGHUP raise :class:`Stop`, and count Ctrl-C (main thread only).

    Returns
    -------
    dict
        The previous handlers, for :func:`restore_signals`.
    """
    if threading.current_thread() is not threading.main_thread():
        return {}
    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        if sig == signal.SIGINT and signal.getsignal(sig) is not signal.default_int_handler:
            continue  # Ctrl-C ignored or handled by the host program: leave it so
        previous[sig] = signal.signal(sig, _raise_stop)
    return previous


def restore_signals(previous: dict[int, Any]) -> None:
    """Put back the handlers :func:`stop_signals_interrupt` replaced."""
    for sig, handler in previous.items():
        signal.signal(sig, handler)


def reached(phase: str) -> None:
    """Mark ``phase``; waits on the gate file when ``TAYLOR_NPC_PHASE_GATE`` names it."""
    spec = os.environ.get(PHASE_GATE)
    if not spec:
        return
    name, _, path = spec.partition(":")
    if name != phase or not path:
        return
    gate = Path(path)
    Path(f"{gate}.reached").write_text(f"{os.getpid()}\n")
    while not gate.exists():
        time.sleep(0.01)
