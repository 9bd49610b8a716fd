"""Shared helpers of the study tests: write a study file around the toy system."""

from __future__ import annotations

import os
import sys
import textwrap
from pathlib import Path

TESTS_DIR = Path(__file__).resolve().parent
REPO = TESTS_DIR.parent

TOY_HEADER = """\
study: toy
system: {backend: python, callable: "toy_system:make", options: {t_final: 1.0}}
"""


def write_study(tmp_path: Path, body: str, name: str = "study.yaml", header: str = TOY_HEADER) -> Path:
    p = tmp_path / name
    p.write_text(header + textwrap.dedent(body), encoding="utf-8")
    return p


def cli_env() -> dict[str, str]:
    """Environment for a CLI subprocess that must import the toy system."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(TESTS_DIR), str(REPO / "src"),
                                         env.get("PYTHONPATH", "")])
    return env


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "taylor_npc.cli.run", *args]
