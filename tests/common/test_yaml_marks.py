"""The YAML loader with line marks (issue 25): one pass over the parser's events, the
same data, marks and messages from libyaml and from the pure-Python parser, limits
checked while parsing, and one scalar resolver (YAML 1.2 core numbers) for files and
``--set`` values alike."""

from __future__ import annotations

import math
from pathlib import Path

import jsonschema
import pytest
import yaml

from taylor_npc.common import yaml_marks as ym
from taylor_npc.common.yaml_marks import YamlFileError, load_yaml_with_marks, parse_yaml_value

REPO = Path(__file__).resolve().parents[2]

both_parsers = pytest.mark.parametrize("use_c", [
    pytest.param(True, id="libyaml", marks=pytest.mark.skipif(
        not ym.HAVE_LIBYAML, reason="PyYAML was built without libyaml here")),
    pytest.param(False, id="python"),
])


def load(text: str, use_c: bool):
    return ym._load(text, "f.yaml", use_c)


def refusal(text: str, use_c: bool) -> list[str]:
    with pytest.raises(YamlFileError) as exc:
        load(text, use_c)
    return exc.value.errors


# --- scalars -------------------------------------------------------------------------------

SCALARS = [
    # YAML 1.2 core schema numbers; YAML 1.1 (plain PyYAML) reads the first three as strings
    ("1e-12", 1e-12), ("1E+3", 1000.0), ("-.5", -0.5), (".5", 0.5), ("+1.", 1.0),
    ("1.0e-8", 1e-8), ("12", 12), ("-3", -3), ("012", 12), ("0x1f", 31), ("0o17", 15),
    ("1e999", math.inf), (".inf", math.inf), ("-.Inf", -math.inf),
    # YAML 1.1 numbers that YAML 1.2 does not have: strings (then refused where a number is due)
    ("1_000", "1_000"), ("1:30", "1:30"), ("0b101", "0b101"), ("0x", "0x"), ("1e", "1e"),
    # booleans as PyYAML has always read them, null, and what stays a string
    ("true", True), ("False", False), ("yes", True), ("off", False), ("null", None),
    ("~", None), ("", None), ("2020-01-01", "2020-01-01"), ("nan", "nan"), ("inf", "inf"),
    ("1e-12x", "1e-12x"), ("+", "+"), (".", "."),
]


@pytest.mark.parametrize("text,expected", SCALARS, ids=[repr(t) for t, _ in SCALARS])
def test_scalars_are_read_by_the_yaml_1_2_core_schema(text, expected):
    got = ym.resolve_scalar(text)
    assert got == expected and type(got) is type(expected)
    # the same reading in a file (both parsers) and in a --set value
    for use_c in ([True, False] if ym.HAVE_LIBYAML else [False]):
        data, _, _ = load(f"k: {text}\n", use_c)
        assert data["k"] == expected and type(data["k"]) is type(expected)
    value = parse_yaml_value(text)
    assert value == expected and type(value) is type(expected)


def test_nan_is_read_as_nan_everywhere():
    assert math.isnan(ym.resolve_scalar(".nan")) and math.isnan(parse_yaml_value(".NaN"))


@both_parsers
def test_quoted_and_tagged_scalars(use_c):
    data, _, _ = load("a: '1e-12'\nb: !!str 12\nc: !!float 1\nd: !!int '7'\ne: ! 12\n"
                      "f: !!bool yes\ng: !!null ''\n", use_c)
    assert data == {"a": "1e-12", "b": "12", "c": 1.0, "d": 7, "e": "12", "f": True, "g": None}
    assert type(data["c"]) is float


@both_parsers
@pytest.mark.parametrize("text,message", [
    ("a: !foo 1\n", "f.yaml:1: a: unknown tag !foo (only !!str, !!int, !!float, !!bool, "
                    "!!null, !!seq and !!map are read)"),
    ("a: !!int x\n", "f.yaml:1: a: 'x' is not an integer (tag !!int)"),
    ("a:\n  - !!binary aGk=\n", "f.yaml:2: a[0]: unknown tag !!binary (only !!str, !!int, "
                                "!!float, !!bool, !!null, !!seq and !!map are read)"),
    ("a: !!set {x}\n", "f.yaml:1: a: unknown tag !!set (only !!str, !!int, !!float, !!bool, "
                       "!!null, !!seq and !!map are read)"),
    ("a: " + "9" * 5000 + "\n", "f.yaml:1: a: Exceeds the limit (4300 digits) for integer "
                                "string conversion: value has 5000 digits; use "
                                "sys.set_int_max_str_digits() to increase the limit"),
])
def test_a_scalar_that_cannot_be_read_is_one_line(use_c, text, message):
    assert refusal(text, use_c) == [message]


def test_set_values_are_read_as_in_a_file():
    from taylor_npc.cli.cosim import parse_assignments

    assert parse_assignments(["controller.R_22=1e-12", "controller.integral=true",
                              "plant.name=abc", "controller.observer_substeps=3"]) == {
        "controller.R_22": 1e-12, "controller.integral": True, "plant.name": "abc",
        "controller.observer_substeps": 3}
    with pytest.raises(ValueError, match=r"^--set 'a\.b=!foo 1': unknown tag !foo"):
        parse_assignments(["a.b=!foo 1"])
    with pytest.raises(ValueError, match=r"^--set 'a\.b=\{': not valid YAML: "):
        parse_assignments(["a.b={"])


# --- structure and marks -------------------------------------------------------------------

@both_parsers
def test_every_key_and_value_has_its_line(use_c):
    data, marks, errors = load("a: 1\nb:\n  c: [10,\n      20]\n  d: {e: x}\n", use_c)
    assert data == {"a": 1, "b": {"c": [10, 20], "d": {"e": "x"}}} and errors == []
    assert marks.line(("a",)) == 1 and marks.line(("b",), of_key=True) == 2
    assert marks.line(("b", "c", 0)) == 3 and marks.line(("b", "c", 1)) == 4
    assert marks.line(("b", "d", "e")) == 5 and marks.line(("b", "d", "e"), of_key=True) == 5
    # a path that is not in the file falls back to its parent
    assert marks.line(("b", "c", 7)) == 3 and marks.line(("zzz",)) == 1


@both_parsers
def test_duplicate_keys_are_reported_and_the_first_kept(use_c):
    data, marks, errors = load("a: 1\nb: {c: 1}\na:\n  x: [1, 2]\n", use_c)
    assert data == {"a": 1, "b": {"c": 1}}
    assert errors == ["f.yaml:3: a: duplicate key (first given on line 1)"]
    assert marks.line(("a",)) == 1  # the kept value's line, not the duplicate's


@both_parsers
def test_merge_keys_and_aliases_point_at_the_lines_written(use_c):
    text = ("base: &b\n  x: 1\n  y: 2\n"
            "d:\n  <<: *b\n  y: 3\n"
            "l: [*b]\n")
    data, marks, errors = load(text, use_c)
    assert data["d"] == {"x": 1, "y": 3} and list(data["d"]) == ["x", "y"]
    assert data["l"] == [{"x": 1, "y": 2}] and errors == []
    assert marks.line(("d", "x")) == 2 and marks.line(("d", "x"), of_key=True) == 2
    assert marks.line(("d", "y")) == 6  # the mapping's own key wins, at its own line
    assert marks.line(("l", 0)) == 7 and marks.line(("l", 0, "y")) == 3


@both_parsers
@pytest.mark.parametrize("text,message", [
    ("? [a, b]\n: 1\n", "f.yaml:1: (top level): a key must be a name, not a list"),
    ("a:\n  <<: 5\n", "f.yaml:2: a: expected a mapping or list of mappings for merging, "
                      "but found a scalar"),
    ("a: *nope\n", "f.yaml:1: a: undefined alias *nope"),
    ("a: &x [1, *x]\n", "f.yaml:1: a[1]: alias *x is inside the node it names "
                        "(a recursive structure)"),
    ("a: &x 1\nb: &x 2\n", "f.yaml:2: b: anchor &x is already defined on line 1"),
    ("a: 1\n---\nb: 2\n", "f.yaml:2: not valid YAML: expected a single document, found another"),
    ("a: [1, 2\n", "f.yaml:2: not valid YAML: expected ',' or ']', but got '<stream end>'"),
    ("a: b: c\n", "f.yaml:1: not valid YAML: mapping values are not allowed here"),
    ("a: \x00\n", "f.yaml:1: not valid YAML: unacceptable character #x0000 "
                  "(special characters are not allowed)"),
])
def test_malformed_documents_are_one_line_from_both_parsers(use_c, text, message):
    assert refusal(text, use_c) == [message]


def test_empty_and_comment_only_documents_are_none():
    for text in ("", "# nothing\n", "---\n"):
        assert load_yaml_with_marks(text, "f")[0] is None


# --- limits, checked while parsing ---------------------------------------------------------

def _bomb(levels: int) -> str:
    lines = ['l0: &l0 ["a", "a", "a", "a", "a", "a", "a", "a", "a"]']
    lines += [f"l{i}: &l{i} [" + ", ".join([f"*l{i - 1}"] * 9) + "]" for i in range(1, levels)]
    return "\n".join(lines) + "\n"


@both_parsers
def test_alias_expansion_counts_towards_the_value_limit(use_c):
    assert refusal(_bomb(9), use_c) == [
        f"f.yaml:7: (top level): more than {ym.MAX_NODES} values, counting every use of an "
        "alias (the limit)"]
    data, _, _ = load(_bomb(3), use_c)  # 1 + 9 + 81 + ... values: far below the limit
    assert len(data["l2"]) == 9 and data["l2"][0] is data["l1"]


@both_parsers
def test_nesting_is_limited_also_through_aliases(use_c):
    deep = "a: " + "[" * ym.MAX_DEPTH + "]" * ym.MAX_DEPTH + "\n"
    assert refusal(deep, use_c) == [f"f.yaml:1: (top level): nesting deeper than "
                                    f"{ym.MAX_DEPTH} levels"]
    half = ym.MAX_DEPTH // 2 + 1
    text = "a: &x " + "[" * half + "]" * half + "\nb: " + "[" * half + "*x" + "]" * half + "\n"
    assert refusal(text, use_c) == [f"f.yaml:2: (top level): nesting deeper than "
                                    f"{ym.MAX_DEPTH} levels after expanding aliases"]
    # 10,000 levels: refused at level 101, never a RecursionError
    assert refusal("a: " + "[" * 10000 + "]" * 10000, use_c)[0].endswith(
        f"nesting deeper than {ym.MAX_DEPTH} levels")


@both_parsers
def test_the_value_limit_refuses_before_the_rest_is_parsed(use_c, monkeypatch):
    """A file over the value limit is refused at the value that crosses it: the syntax
    error at its end is never reached (the parser has not read that far)."""
    monkeypatch.setattr(ym, "MAX_NODES", 3000)
    text = "design: {list: [" + ", ".join(["{x: 1}"] * 2000) + ", ]]]\n"
    assert refusal(text, use_c) == [
        "f.yaml:1: (top level): more than 3000 values, counting every use of an alias "
        "(the limit)"]
    monkeypatch.setattr(ym, "MAX_NODES", 10**6)
    assert refusal(text, use_c)[0].startswith("f.yaml:1: not valid YAML: ")


def test_nonfinite_values_are_found_while_loading():
    for use_c in ([True, False] if ym.HAVE_LIBYAML else [False]):
        _, marks, _ = load("a: 1\nb: [2, .nan]\nc: 1e999\n", use_c)
        assert marks.first_nonfinite == ("b", 1)
        _, marks, _ = load("a: !!float .inf\n", use_c)
        assert marks.first_nonfinite == ("a",)
        _, marks, _ = load("a: '.nan'\nb: [1.5]\n", use_c)
        assert marks.first_nonfinite is None


# --- the two parsers agree on every shipped file -------------------------------------------

SHIPPED = sorted(p.relative_to(REPO).as_posix() for p in (REPO / "studies").rglob("*.yaml"))


def outcome(text: str, use_c: bool):
    """What loading gives: the data (repr: NaN != NaN), marks and errors, or the refusal."""
    try:
        data, marks, errors = ym._load(text, "f.yaml", use_c)
    except YamlFileError as exc:
        return ("refused", exc.errors)
    return (repr(data), marks.table(), marks.first_nonfinite, errors)


@pytest.mark.skipif(not ym.HAVE_LIBYAML, reason="PyYAML was built without libyaml here")
@pytest.mark.parametrize("rel", SHIPPED)
def test_both_parsers_give_the_same_marks_on_shipped_files(rel):
    text = (REPO / rel).read_text(encoding="utf-8")
    c, py = outcome(text, True), outcome(text, False)
    assert c == py
    assert c[0] != "refused" and len(c[1]) > 10, "a shipped file loads, with marks"
    # and the data is what PyYAML's own constructor builds, told that 1e-8 is a float,
    # the lines those of the nodes PyYAML's own composer builds
    assert c[0] == repr(yaml.load(text, Loader=_SafeLoaderReading1e8))
    reference, at_aliases = _composer_lines(yaml.compose(text, Loader=_SafeLoaderReading1e8))
    ours = dict(c[1])
    for path in at_aliases:  # PyYAML gives the anchor's line there, we the alias's
        assert ours.pop(path)[1] >= reference.pop(path)[1]
    assert ours == reference


def _composer_lines(node: yaml.Node) -> tuple[dict, list]:
    """path -> (key line or None, value line) from PyYAML's node graph, and the paths
    where a node shows up a second time (an alias)."""
    out = {(): (None, node.start_mark.line + 1)}
    todo, seen, at_aliases = [(node, ())], set(), []
    while todo:
        n, path = todo.pop()
        if id(n) in seen and path:
            at_aliases.append(path)
        seen.add(id(n))
        children = []  # visited in the order of the file (depth first), anchors first
        if isinstance(n, yaml.MappingNode):
            for k, v in n.value:
                key = yaml.load(yaml.serialize(k), Loader=_SafeLoaderReading1e8)
                out[path + (key,)] = (k.start_mark.line + 1, v.start_mark.line + 1)
                children.append((v, path + (key,)))
        elif isinstance(n, yaml.SequenceNode):
            for i, v in enumerate(n.value):
                out[path + (i,)] = (None, v.start_mark.line + 1)
                children.append((v, path + (i,)))
        todo.extend(reversed(children))
    return out, at_aliases


class _SafeLoaderReading1e8(yaml.SafeLoader):
    """PyYAML's SafeLoader with the float rule the project had before (``1e-8``)."""


_SafeLoaderReading1e8.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    __import__("re").compile(r"^[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][-+]?[0-9]+)?$"),
    list("-+0123456789."))


def test_plain_values_are_valid_by_the_schema():
    """The schema's check of long design lists skips entries that ``_plain_value``
    accepts: each must be valid by the schema's own ``value`` definition."""
    from taylor_npc.studies.schema import _plain_value, build_schema

    schema = build_schema(["p"], [], None)
    value = jsonschema.Draft202012Validator({**schema["$defs"]["value"],
                                             "$defs": schema["$defs"]})
    samples = [0, 1, -2.5, 1e-12, True, False, "paper", "", [1.0], [1, 2.5], [], [True],
               ["a"], [[1]], None, {}, {"a": 1}, [None], 2 ** 80]
    for v in samples:
        if _plain_value(v):
            assert value.is_valid(v), v
    assert [v for v in samples if _plain_value(v)] == [0, 1, -2.5, 1e-12, True, False,
                                                       "paper", "", [1.0], [1, 2.5], 2 ** 80]
