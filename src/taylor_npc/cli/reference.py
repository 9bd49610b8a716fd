"""The CLI reference, ``docs/cli.md``, made from the parser so it cannot drift.

``python -m taylor_npc.cli.reference > docs/cli.md`` writes it; a test compares the file
with this module's output.
"""

from __future__ import annotations

import os
import sys

__all__ = ["cli_reference"]

WIDTH = 88


def cli_reference() -> str:
    """Markdown: the top-level help, then each subcommand's ``--help``, at a fixed width."""
    from . import build_parser

    saved = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(WIDTH)  # argparse wraps at the terminal width
    try:
        parser = build_parser()
        sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
        parts = ["# Command-line reference", "",
                 "Generated from the parser by `python -m taylor_npc.cli.reference` "
                 "(a test checks it is current). Every command takes `--help`.", "",
                 "```text", parser.format_help().rstrip(), "```", ""]
        for name, p in sub.choices.items():
            parts += [f"## taylor-npc {name}", "", "```text", p.format_help().rstrip(), "```", ""]
        return "\n".join(parts)
    finally:
        if saved is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = saved


if __name__ == "__main__":
    sys.stdout.write(cli_reference())
