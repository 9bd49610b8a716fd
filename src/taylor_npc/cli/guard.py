"""The last line of defence of every subcommand: an escaping error is one line."""

from __future__ import annotations

import argparse
import sys

__all__ = ["guarded", "interrupted", "INTERRUPT_HINTS"]

#: What an interruption leaves behind, by subcommand (said with the interruption).
INTERRUPT_HINTS = {"run": "finished runs are kept; runs in flight stay pending; run the "
                          "same command to resume"}


def interrupted(cmd: str, exc: KeyboardInterrupt) -> int:
    """The one message of an interrupted command (Ctrl-C, SIGTERM, SIGHUP); exit 130."""
    why = f" ({exc.args[0]})" if exc.args else ""
    hint = INTERRUPT_HINTS.get(cmd)
    print(f"\ntaylor-npc {cmd}: interrupted{why}" + (f": {hint}" if hint else ""),
          file=sys.stderr)
    return 130


def guarded(args: argparse.Namespace) -> int:
    """Run a subcommand's handler; an error that escapes it is one line, never a traceback.

    Invalid input is exit 2; a file that cannot be read or written (an OSError) exit 1
    with the path and the OS error; Ctrl-C, SIGTERM, SIGHUP 130. Anything else is a bug
    of ours, reported in one line (``TAYLOR_NPC_TRACEBACK=1`` shows the traceback).
    """
    import os

    cmd = getattr(args, "command", None) or "taylor-npc"
    try:
        from ..control.errors import TaylorNPCError

        return int(args.func(args) or 0)
    except (TaylorNPCError, FileNotFoundError, KeyError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"taylor-npc {cmd}: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        return interrupted(cmd, exc)
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"taylor-npc {cmd}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 1
    except Exception as exc:  # noqa: BLE001 - the last line of defence
        if os.environ.get("TAYLOR_NPC_TRACEBACK"):
            raise
        print(f"taylor-npc {cmd}: internal error: {type(exc).__name__}: {exc} "
              "(please report it; TAYLOR_NPC_TRACEBACK=1 shows where)", file=sys.stderr)
        return 1
