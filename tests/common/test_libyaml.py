"""PyYAML's libyaml driven from C (issue 25): the limit count refuses exactly what the
builder refuses for a broken limit, with the builder's message at the builder's line, and
leaves everything else to the builder; the event reader gives the builder the events of
PyYAML's CParser, so that the loader's data, marks and messages are the same on every
reader (the C helpers, CParser, the pure-Python parser).

The property checked on every document below, for several limits: when the count says
"within every limit", the builder reads the document without refusing it; when it says a
limit is broken at line L, the builder refuses the document with that limit's message at
line L (and nothing else); when it stops unsure, nothing is claimed. The documents are the
shipped study and system files and a few thousand seeded random documents of flow and
block collections, anchors and aliases (some undefined, some defined twice), tags (read
and unknown, valid and invalid values), merges, collection keys, long integers, second
documents and syntax errors. Some shapes must be decided by the count (not left unsure),
so that the property is not met by a count that always gives up.
"""

from __future__ import annotations

import random
from pathlib import Path

import pytest

from taylor_npc.common import libyaml
from taylor_npc.common import yaml_marks as ym

REPO = Path(__file__).resolve().parents[2]
SHIPPED = sorted([*REPO.glob("studies/**/*.yaml"), *REPO.glob("examples/**/*.yaml")])
WITHIN, TOO_MANY, TOO_DEEP, TOO_DEEP_ALIAS, UNSURE = 0, 1, 2, 3, -1
MESSAGE = {TOO_MANY: "values", TOO_DEEP: "depth", TOO_DEEP_ALIAS: "alias depth"}
LIMITS = [(4, 2), (12, 3), (40, 6), (300, 100), (ym.MAX_NODES, ym.MAX_DEPTH)]

needs_count = pytest.mark.skipif(not libyaml.available(),
                                reason="the YAML limit count is not built here (no yaml.h "
                                       "when the package was installed, or no libyaml in PyYAML)")


def builder(text: str, max_nodes: int, max_depth: int) -> list[str] | None:
    """The builder's refusal (its lines), None when it reads the document."""
    try:
        ym._load(text, "f.yaml", True, max_nodes, max_depth, precount=False)
    except ym.YamlFileError as exc:
        return exc.errors
    return None


def check(text: str, max_nodes: int, max_depth: int) -> int:
    code, line = libyaml.count(text, max_nodes, max_depth)
    refused = builder(text, max_nodes, max_depth)
    if code == WITHIN:
        assert refused is None, (text, refused)
    elif code in MESSAGE:
        message = ym._limit_message(MESSAGE[code], max_nodes, max_depth)
        assert refused == [f"f.yaml:{line}: (top level): {message}"], (text, code, line)
    else:
        assert code == UNSURE, code
    return code


# --- seeded random documents ---------------------------------------------------------------

# Scalars the builder reads, and (rarer) those where it refuses or merges first.
SCALARS = ["1", "-2.5e3", ".5", "0x1f", "0o17", "abc", "true", "null", "~", "''", '"q"',
           '"a\\0b"', "'<<'", "!!str 5", "!!int 12", "!!float 3", "!!bool yes", "!!null ~",
           "! plain", "!!float .inf", "!!int 0x1f", "!!int -7", "!!float -.5e-3", "!!float 1e5"]
DOUBTS = ["<<", "!!int 1.5", "!!float x", "!!bool maybe", "!!null 0", "!foo 1", "9" * 4500]


class Doc:
    def __init__(self, rng: random.Random) -> None:
        self.rng = rng
        self.anchors: list[str] = []
        self.next_anchor = 0

    def anchor(self) -> str:
        r = self.rng.random()
        if r < 0.15:
            if self.anchors and r < 0.01:
                return f"&{self.rng.choice(self.anchors)} "  # defined twice
            name = f"a{self.next_anchor}"
            self.next_anchor += 1
            self.anchors.append(name)
            return f"&{name} "
        return ""

    def alias(self) -> str:
        if self.rng.random() < 0.005:
            return "*nowhere"
        if not self.anchors:
            return self.scalar()
        return f"*{self.rng.choice(self.anchors)}"

    def scalar(self) -> str:
        return self.rng.choice(DOUBTS if self.rng.random() < 0.01 else SCALARS)

    def key(self, depth: int) -> str:
        r = self.rng.random()
        if r < 0.01:
            return self.node(depth, flow=True)  # a collection (or an alias) as a key
        if r < 0.05:
            return self.alias() + " "
        if r < 0.06:
            return "<<"
        return self.rng.choice(["k", "x", "y", "z", "w"]) + str(self.rng.randrange(3))

    def node(self, depth: int, flow: bool) -> str:
        r = self.rng.random()
        if depth > 7 or r < 0.35:
            return self.anchor() + self.scalar() if r > 0.1 else self.alias()
        is_list = r < 0.7
        right, wrong = ("!!seq ", "!!map ") if is_list else ("!!map ", "!!seq ")
        tag = self.rng.choice(["", "", "", "! ", right])
        if self.rng.random() < 0.01:
            tag = wrong  # a tag the builder refuses on this kind of node
        n = self.rng.randrange(0, 5)
        if is_list:
            inner = ", ".join(self.node(depth + 1, True) for _ in range(n))
            return f"{self.anchor()}{tag}[{inner}]"
        inner = ", ".join(f"{self.key(depth + 1)}: {self.node(depth + 1, True)}"
                          for _ in range(n))
        return f"{self.anchor()}{tag}{{{inner}}}"

    def text(self) -> str:
        lines = []
        for i in range(self.rng.randrange(1, 6)):
            lines.append(f"top{i}: {self.node(0, True)}")
        r = self.rng.random()
        if r < 0.05:
            lines.append("---\nsecond: 1")
        elif r < 0.1:
            lines.insert(self.rng.randrange(len(lines) + 1), "bad: [1, 2")
        elif r < 0.2:  # a block list too
            lines.append("block:\n" + "\n".join(f"  - {self.node(2, True)}" for _ in range(3)))
        return "\n".join(lines) + "\n"


@needs_count
@pytest.mark.parametrize("seed", range(8))
def test_the_count_agrees_with_the_builder_on_random_documents(seed):
    rng = random.Random(seed)
    codes = []
    for _ in range(250):
        text = Doc(rng).text()
        for max_nodes, max_depth in LIMITS:
            codes.append(check(text, max_nodes, max_depth))
    # the count decides most of them (a count that always gave up would pass the rest)
    assert codes.count(WITHIN) > 100 and codes.count(TOO_MANY) > 100, codes
    assert codes.count(UNSURE) < 0.8 * len(codes)


@needs_count
@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.relative_to(REPO).as_posix())
def test_the_count_agrees_with_the_builder_on_every_shipped_file(path):
    text = path.read_text()
    codes = {check(text, n, d) for n, d in LIMITS}
    assert WITHIN in codes or UNSURE in codes  # within the real limits, or left to the builder
    assert check(text, 3, 100) in (TOO_MANY, UNSURE)


# --- shapes the count must decide --------------------------------------------------------------

def _bomb(levels: int) -> str:
    lines = ["l0: &l0 [a, b, c, d, e, f, g, h, i]"]
    lines += [f"l{i}: &l{i} [" + ", ".join([f"*l{i - 1}"] * 9) + "]" for i in range(1, levels)]
    return "\n".join(lines) + "\n"


@needs_count
@pytest.mark.parametrize("text, limits, expected", [
    ("design: {list: [" + ", ".join(["{controller.h: 0.01}"] * 50) + "]}\n", (100, 100), TOO_MANY),
    ("design: {list: [" + ", ".join(["{controller.h: 0.01}"] * 50) + "]}\n", (200, 100), WITHIN),
    ("cases:\n" + "".join(f"  - {{a: {i}, b: [{i}, '{i}']}}\n" for i in range(40)), (100, 5), TOO_MANY),
    ("x: " + "[" * 30 + "]" * 30 + "\n", (10**6, 20), TOO_DEEP),
    ("".join("  " * i + f"k{i}:\n" for i in range(30)) + "  " * 30 + "1\n", (10**6, 20), TOO_DEEP),
    ("a: &a [[[[1]]]]\nb: [[[[[[[[*a]]]]]]]]\n", (10**6, 10), TOO_DEEP_ALIAS),
    (_bomb(9), (10**6, 100), TOO_MANY),
    (_bomb(4), (10**6, 100), WITHIN),
    ("a: &s 5\nb: [*s, *s, *s, *s]\n", (6, 100), TOO_MANY),
    ("a: !!int 12\nb: !!float .5\nc: !!str x\nd: [!!bool on, !!null ~]\n", (10**6, 100), WITHIN),
    # merges of what the builder merges: a mapping, an alias of one, a list of them
    ("base: &b {x: 1}\ncases:\n" + "".join(f"  - {{<<: *b, k: {i}}}\n" for i in range(30)),
     (100, 100), TOO_MANY),
    ("a: &m {x: 1}\nb: &l [*m, {y: 2}]\nc: {<<: *l, z: 3}\nd: {<<: [*m, {w: 1}]}\n"
     "e: {<<: {v: 1}}\nf: [<<, '<<']\n", (10**6, 100), WITHIN),
])
def test_the_count_decides_these_shapes(text, limits, expected):
    assert check(text, *limits) == expected


@needs_count
@pytest.mark.parametrize("text, refusal", [
    ("a: !foo 1\nb: [1, 2, 3, 4, 5, 6, 7, 8]\n", ":1: a: unknown tag !foo"),
    ("a: !!int x\nb: [1, 2, 3, 4, 5, 6, 7, 8]\n", ":1: a: 'x' is not an integer"),
    ("? [a]\n: 1\nb: [1, 2, 3, 4, 5, 6, 7, 8]\n", ":1: (top level): a key must be a name"),
    ("a: *x\nb: [1, 2, 3, 4, 5, 6, 7, 8]\n", ":1: a: undefined alias *x"),
    ("a: &x 1\nb: &x 2\nc: [1, 2, 3, 4, 5, 6, 7, 8]\n", ":2: b: anchor &x is already defined"),
    ("a: [1, 2\nb: [1, 2, 3, 4, 5, 6, 7, 8]\n", ":2: not valid YAML"),
    ("a: 1\n---\nb: [1, 2, 3, 4, 5, 6, 7, 8]\n", ":2: not valid YAML: expected a single document"),
    ("a: {<<: 5}\nb: [1, 2, 3, 4, 5, 6, 7, 8]\n", ":1: a: expected a mapping or list of "
                                                  "mappings for merging"),
    ("a: &l []\nb: {<<: *l}\nc: [1, 2, 3, 4, 5, 6, 7, 8]\n", ":2: b: expected a mapping"),
])
def test_where_the_builder_may_decide_otherwise_the_count_leaves_it_the_verdict(text, refusal):
    """Each document breaks the value limit (8) on line 2 or 3, after a line the builder
    refuses."""
    assert check(text, 8, 100) == UNSURE
    assert builder(text, 8, 100)[0].startswith("f.yaml" + refusal)


# --- the event reader -------------------------------------------------------------------------

def outcome(text: str, **how) -> tuple:
    try:
        data, marks, errors = ym._load(text, "f.yaml", **how)
    except ym.YamlFileError as exc:
        return ("refused", exc.errors)
    return (repr(data), marks.table(), marks.first_nonfinite, errors)


READERS = {"helpers": dict(use_c=True), "CParser": dict(use_c=True, helpers=False),
           "python": dict(use_c=False)}


def cparser_events(text: str) -> list[tuple]:
    """CParser's events as the builder reads them, and its syntax error's line."""
    import yaml

    out = []
    parser = yaml.cyaml.CParser(text)
    try:
        for ev in ym._as_tuples(parser):
            out.append(ev)
    except yaml.YAMLError as exc:
        out.append((libyaml.ERROR, exc.problem_mark.line + 1))
    finally:
        parser.dispose()
    return out


def c_events(text: str) -> list[tuple]:
    return [ev if ev[0] != libyaml.ERROR else ev[:2] for ev in libyaml.events(text)]


@needs_count
@pytest.mark.parametrize("seed", range(4))
def test_the_event_reader_gives_cparsers_events_and_every_reader_the_same_document(seed):
    rng = random.Random(100 + seed)
    for _ in range(200):
        text = Doc(rng).text()
        assert c_events(text) == cparser_events(text), text
        first = outcome(text, **READERS["helpers"])
        for name in ("CParser", "python"):
            assert outcome(text, **READERS[name]) == first, (name, text)


@needs_count
@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.relative_to(REPO).as_posix())
def test_every_reader_reads_every_shipped_file_alike(path):
    text = path.read_text()
    assert c_events(text) == cparser_events(text)
    first = outcome(text, **READERS["helpers"])
    assert first[0] != "refused", first
    for name in ("CParser", "python"):
        assert outcome(text, **READERS[name]) == first, name


@needs_count
def test_the_event_reader_hands_over_long_files_in_batches_and_frees_its_parser():
    """More events than one batch, unicode on the way, and a reader dropped half-way
    (as the builder does when it refuses) closes its parser once."""
    text = "a: [" + ", ".join(f"'é{i}'" for i in range(3 * libyaml.BATCH)) + "]\n"
    assert c_events(text) == cparser_events(text)
    events = libyaml.events(text)
    for _ in range(libyaml.BATCH + 5):
        events.__next__()
    events.close()
    events.close()
    assert events._handle == 0


# --- the loader ---------------------------------------------------------------------------------

@needs_count
def test_a_large_file_over_the_limit_is_refused_by_the_count_without_building(monkeypatch):
    """Past PRECOUNT_BYTES the loader counts first: a file over the value limit is refused
    with the builder's message and line, and the builder never runs."""
    cases = ", ".join(["{controller.h: 0.01}"] * 400_000)
    text = f"study: s\ndesign: {{list: [{cases}]}}\n"
    assert len(text) >= libyaml.PRECOUNT_BYTES
    expected = builder(text, ym.MAX_NODES, ym.MAX_DEPTH)
    assert expected == [f"f.yaml:2: (top level): more than {ym.MAX_NODES} values, counting "
                        "every use of an alias (the limit)"]

    def no_build(*args, **kwargs):
        raise AssertionError("the builder ran")

    monkeypatch.setattr(ym, "_build", no_build)
    with pytest.raises(ym.YamlFileError) as exc:
        ym.load_yaml_with_marks(text, "f.yaml")
    assert exc.value.errors == expected


@needs_count
def test_a_large_file_within_the_limits_loads_as_without_the_count():
    cases = "".join(f"  - {{controller.h: {0.01 + i * 1e-6}, controller.R_11: 1.0e-12}}\n"
                    for i in range(12_000))
    text = f"study: s\ndesign:\n  list:\n{cases}"
    assert len(text) >= libyaml.PRECOUNT_BYTES
    assert libyaml.count(text, ym.MAX_NODES, ym.MAX_DEPTH)[0] == WITHIN
    data, marks, errors = ym.load_yaml_with_marks(text, "f.yaml")
    again, marks_again, errors_again = ym._load(text, "f.yaml", True, precount=False)
    assert data == again and errors == errors_again == []
    assert marks.line(("design", "list", 11_999, "controller.R_11")) == 12_003


def test_without_the_count_the_builder_refuses_the_same_file_alone(monkeypatch):
    """Where the count is not built (no yaml.h at install) or PyYAML has no libyaml, the
    loader is the builder alone: the same refusal, at Python's speed."""
    monkeypatch.setitem(libyaml._STATE, "bound", None)
    assert not libyaml.available()
    cases = ", ".join(["{controller.h: 0.01}"] * 400_000)
    text = f"study: s\ndesign: {{list: [{cases}]}}\n"
    with pytest.raises(ym.YamlFileError) as exc:
        ym.load_yaml_with_marks(text, "f.yaml")
    assert exc.value.errors == [f"f.yaml:2: (top level): more than {ym.MAX_NODES} values, "
                                "counting every use of an alias (the limit)"]
