"""The command line: the demo writes its figures; bad input exits 2 with one line."""

import struct
import subprocess
import sys
from pathlib import Path

import pytest

from taylor_npc import cli


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", path
    return struct.unpack(">II", data[16:24])


def test_demo_writes_eight_figures_and_a_summary(tmp_path):
    pytest.importorskip("matplotlib")
    assert cli.main(["demo", "--presets", "--out", str(tmp_path)]) == 0
    figs = sorted(p.name for p in tmp_path.glob("fig*.png"))
    assert len(figs) == 8, figs
    for f in figs:
        w, h = png_size(tmp_path / f)
        assert w > 300 and h > 200
    lines = (tmp_path / "summary.csv").read_text().splitlines()
    assert lines[0].startswith("preset,status")
    assert len(lines) == 1 + 8 and all(",ok," in line for line in lines[1:])


def test_presets_lists_every_preset(capsys):
    from taylor_npc import presets

    assert cli.main(["presets"]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in presets.PRESETS)


def test_unknown_subcommand_fails_cleanly():
    out = subprocess.run([sys.executable, "-m", "taylor_npc.cli", "nonsense"], capture_output=True, text=True)
    assert out.returncode == 2
    assert "invalid choice" in out.stderr
