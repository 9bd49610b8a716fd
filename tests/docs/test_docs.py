"""Every command and snippet of README.md, docs/ and examples/ runs, and prints what the
text says it prints (numbers within the printed precision; markup: ``docmarks.py``).

Each page runs in its own working folder, in which ``studies``, ``examples``,
``benchmarks``, ``build_fmu.py`` and ``build`` are links into the checkout, with the
project's environment first on ``PATH`` (as after ``source .venv/bin/activate``).
"""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from docmarks import find_missing, parse

ROOT = Path(__file__).resolve().parents[2]
PAGES = ["README.md", *sorted(str(p.relative_to(ROOT)) for p in (ROOT / "docs").glob("*.md")),
         "examples/README.md"]
LINKED = ["studies", "examples", "benchmarks", "build_fmu.py", "build", "docs"]
BLOCK_TIMEOUT = 900  # s; a block that hangs fails instead of stalling the suite


@pytest.fixture(scope="module")
def built_fmus():
    """``python build_fmu.py`` (README, install) into ``build/fmus``: FMUs up to date are
    kept, the others copied from the FMU cache the test sessions share (or built into
    it), so the pages never run on FMUs of older sources."""
    proc = subprocess.run([sys.executable, str(ROOT / "build_fmu.py"), "--quiet"],
                          cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return ROOT / "build" / "fmus"


def _env(extra: str, tmp: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env.pop("TAYLOR_NPC_FMU_DIR", None)
    env["MPLBACKEND"] = "Agg"
    # the blocks' temporary files in the test's folder: libcosim and ecos, which the
    # pages drive in-process, leave the FMUs they unzip in $TMPDIR
    env["TMPDIR"] = str(tmp)
    for item in shlex.split(extra):
        key, _, value = item.partition("=")
        env[key] = value
    return env


@pytest.mark.parametrize("page", PAGES)
def test_every_block_of_the_page_runs_and_prints_what_it_says(page, tmp_path, built_fmus):
    text = (ROOT / page).read_text(encoding="utf-8")
    for name in LINKED:
        (tmp_path / name).symlink_to(ROOT / name)
    ran = 0
    for block in parse(text):
        where = f"{page}:{block.line}"
        if "skip" in block.marks:
            assert block.marks["skip"].strip(), f"{where}: a skip needs a reason"
            continue
        if "file" in block.marks:
            target = tmp_path / block.marks["file"]
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(block.text, encoding="utf-8")
            continue
        if not block.runs:
            continue
        if block.lang == "sh":
            cmd = ["bash", "-e", "-o", "pipefail", "-c", block.text]
        else:
            script = tmp_path / f"_block_{block.line}.py"
            script.write_text(block.text, encoding="utf-8")
            cmd = [sys.executable, str(script)]
        (tmp_path / "tmp").mkdir(exist_ok=True)
        proc = subprocess.run(cmd, cwd=tmp_path, env=_env(block.marks.get("env", ""), tmp_path / "tmp"),
                              capture_output=True, text=True, timeout=BLOCK_TIMEOUT)
        printed = proc.stdout + proc.stderr
        assert proc.returncode == 0, f"{where}: exit {proc.returncode}\n{printed[-3000:]}"
        if block.output is not None:
            missing = find_missing(block.output, printed)
            assert not missing, (f"{where}: the text says it prints\n  " + "\n  ".join(missing)
                                 + f"\nbut it printed\n{printed[-3000:]}")
        ran += 1
    runnable = [b for b in parse(text) if b.lang in ("sh", "python")]
    assert ran or not runnable, f"{page}: every command block is skipped"


def test_the_cli_reference_is_current():
    from taylor_npc.cli.reference import cli_reference

    assert (ROOT / "docs" / "cli.md").read_text(encoding="utf-8") == cli_reference(), \
        "docs/cli.md is stale: python -m taylor_npc.cli.reference > docs/cli.md"


def test_every_page_is_linked_from_the_readme_or_the_docs_index():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    for page in (ROOT / "docs").glob("*.md"):
        if page.name != "index.md":
            assert f"docs/{page.name}" in readme, f"README.md does not link docs/{page.name}"
    assert "examples/" in readme


def test_the_api_reference_covers_every_public_name():
    import taylor_npc

    api = (ROOT / "docs" / "api.md").read_text(encoding="utf-8")
    for name, (module, attr) in taylor_npc._API.items():
        target = module if attr is None else f"{module}.{attr}"
        assert f"### `{name}`" in api and f"::: {target}" in api, f"docs/api.md lacks {name}"
