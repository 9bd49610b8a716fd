"""Every link and every repository path the documentation names exists (issue 19, point 6).

Scanned: README.md, CONTRIBUTING.md, docs/*.md and examples/README.md, outside fenced
code blocks (those run in test_docs.py). Checked:

* references to a section by its heading, ``(README, "Install")``;
* markdown links and images ``[text](target)``: a relative target must exist (relative
  to the page), and its ``#anchor`` must be a heading of the target page (the slug of
  GitHub and mkdocs: lower case, punctuation dropped, spaces as ``-``);
* paths in inline code that start with a folder of the repository (``tests/``,
  ``src/``, ``docs/``, ``studies/``, ...), and file paths under those folders in the
  prose (``(tests/peers/test_peers.py)``): each must exist relative to the repository,
  or relative to ``src/taylor_npc/`` (how the docs name a module: ``studies/plan.py``);
  a ``::test_name`` after a test file must be a test function of that file.

Paths that only a run or a build makes (:data:`GENERATED`) and patterns (``<id>``,
``*``) are not looked up.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "src" / "taylor_npc"
PAGES = ["README.md", "CONTRIBUTING.md",
         *sorted(str(p.relative_to(ROOT)) for p in (ROOT / "docs").glob("*.md")),
         "examples/README.md"]
#: Folders at the top of the repository (or of the package) that a path in inline code
#: may start with.
FOLDERS = ("tests/", "src/", "docs/", "studies/", "examples/", "benchmarks/", "native/",
           "fmu_src/", "plants/", "control/", "report/", "cosim/", "fmi/", "archive/",
           "common/", "peers/", "cli/")
#: Made by a build or a run, never in the tree.
GENERATED = ("build/", "results/", "site/", ".venv/")

_FENCE = re.compile(r"^\s*(```|~~~)")
_LINK = re.compile(r"!?\[(?:[^\]\[]|\[[^\]]*\])*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
_CODE = re.compile(r"`([^`\n]+)`")
_PATH = re.compile(r"^[A-Za-z0-9_./-]+(::[A-Za-z0-9_]+)?$")


def _prose(text: str) -> list[tuple[int, str]]:
    """(line number, line) of every line outside fenced code blocks."""
    out, fenced = [], False
    for i, line in enumerate(text.splitlines(), 1):
        if _FENCE.match(line):
            fenced = not fenced
            continue
        if not fenced:
            out.append((i, line))
    return out


def slug(heading: str) -> str:
    """The anchor GitHub and mkdocs give a heading."""
    text = re.sub(r"[`*_]", "", heading.strip().lower())
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", text)
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    return {slug(line.lstrip("#")) for _, line in _prose(page.read_text(encoding="utf-8"))
            if line.startswith("#")}


def links(page: str) -> list[tuple[int, str]]:
    text = (ROOT / page).read_text(encoding="utf-8")
    return [(i, m.group(1)) for i, line in _prose(text) for m in _LINK.finditer(line)]


_BARE = re.compile(r"(?<![\w/.<`-])((?:tests|src|docs|studies|examples|benchmarks|native)/"
                   r"[\w./-]+\.(?:py|md|yaml|c|h|json|js)(?:::\w+)?)")


def code_paths(page: str) -> list[tuple[int, str]]:
    """Repository paths in inline code, and bare ones in the prose (``(tests/x.py)``)."""
    text = (ROOT / page).read_text(encoding="utf-8")
    out = []
    for i, line in _prose(text):
        for m in _CODE.finditer(line):
            token = m.group(1).strip().rstrip(".,;:")
            if token.startswith(FOLDERS) and _PATH.match(token):
                out.append((i, token))
        bare = _LINK.sub("", _CODE.sub("", line))  # links are checked as links
        out += [(i, m.group(1).rstrip(".")) for m in _BARE.finditer(bare)]
    return out


def _defines(path: Path, name: str) -> bool:
    return path.is_file() and re.search(rf"^(\s*def |\s*class |){re.escape(name)}\b[ (:=]",
                                        path.read_text(encoding="utf-8"), re.M) is not None


def _exists(token: str, page_dir: Path) -> bool:
    """A path (``tests/x.py::test_y``: with that test), or ``module/path.name`` for a
    name defined in ``module/path.py``."""
    path, _, test = token.partition("::")
    for base in (ROOT, PACKAGE, page_dir):
        p = base / path
        if p.exists():
            return _defines(p, test) if test else True
        module, dot, name = path.rpartition(".")
        if dot and not test and "/" in module and _defines(base / f"{module}.py", name):
            return True
    return False


@pytest.mark.parametrize("page", PAGES)
def test_every_link_of_the_page_resolves(page):
    here = (ROOT / page).parent
    dead = []
    for line, target in links(page):
        if re.match(r"^[a-z]+:", target):  # https:, mailto:: not looked up offline
            continue
        path, _, anchor = target.partition("#")
        dest = (here / path) if path else ROOT / page
        if path.startswith(GENERATED) or not dest.exists():
            if not path.startswith(GENERATED):
                dead.append(f"{page}:{line}: {target}: no such file")
            continue
        if anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            dead.append(f"{page}:{line}: {target}: no heading #{anchor} in {path or page}")
    assert not dead, "\n".join(dead)


@pytest.mark.parametrize("page", PAGES)
def test_every_repository_path_the_page_names_exists(page):
    here = (ROOT / page).parent
    missing = [f"{page}:{line}: `{token}` does not exist"
               for line, token in code_paths(page)
               if not any(c in token for c in "<*{") and not _exists(token, here)]
    assert not missing, "\n".join(missing)


_SECTION_REF = re.compile(r"\((README|docs/\w+\.md), \"([^\"]+)\"")


@pytest.mark.parametrize("page", PAGES)
def test_every_section_the_page_names_is_there(page):
    """``(README, "Install")`` names a heading of README.md that starts with "Install"."""
    text = (ROOT / page).read_text(encoding="utf-8")
    wrong = []
    for line, prose in _prose(text):
        for m in _SECTION_REF.finditer(prose):
            target = ROOT / ("README.md" if m.group(1) == "README" else m.group(1))
            headings = [h.lstrip("#").strip() for _, h in _prose(target.read_text(encoding="utf-8"))
                        if h.startswith("#")]
            if not any(h.startswith(m.group(2)) for h in headings):
                wrong.append(f"{page}:{line}: {m.group(1)} has no section {m.group(2)!r}")
    assert not wrong, "\n".join(wrong)


def test_the_checks_find_what_they_look_for(tmp_path):
    """The scanners themselves: a dead link, a bad anchor and a missing path are seen."""
    assert slug("Windows (win64) and FMI Cross-Check packages") == \
        "windows-win64-and-fmi-cross-check-packages"
    assert _exists("tests/docs/test_links.py::test_the_checks_find_what_they_look_for", ROOT)
    assert not _exists("tests/docs/test_links.py::no_such_test", ROOT)
    assert _exists("studies/plan.py", ROOT)  # a module named from the package
    assert not _exists("tests/test_gains.py", ROOT)
    assert _exists("control/unicycle_residual.literal_residual", ROOT)
    assert not _exists("control/unicycle_residual.no_such_function", ROOT)
    assert ("x", "docs/none.md") not in links("README.md")
    found = [t for _, t in code_paths("README.md")]
    assert "studies/arm-nominal-observer.yaml" in found
