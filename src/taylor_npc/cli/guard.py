"""The last line of defence of every subcommand: an escaping error is one line."""

from __future__ import annotations

import argparse
import sys

from ..control.errors import TaylorNPCError

__all__ = ["guarded"]


def guarded(args: argparse.Namespace) -> int:
    """Run a subcommand's handler; an error that escapes it is one line, never a traceback.

    Invalid input is exit 2; a file that cannot be read or written (an OSError) exit 1
    with the path and the OS error; Ctrl-C 130. Anything else is a bug of ours, reported
    in one line (``TAYLOR_NPC_TRACEBACK=1`` shows the traceback).
    """
    import os

    cmd = getattr(args, "command", None) or "taylor-npc"
    try:
        return int(args.func(args) or 0)
    except (TaylorNPCError, FileNotFoundError, KeyError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"taylor-npc {cmd}: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\ntaylor-npc {cmd}: interrupted", file=sys.stderr)
        return 130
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
