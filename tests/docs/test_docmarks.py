"""The docs markup itself: a wrong figure in a doc must fail the docs test."""

from docmarks import find_missing, lines_match, parse


def test_numbers_match_within_the_printed_precision_only():
    assert lines_match("e = 0.0355 rad", "max e = 0.03554 rad")
    assert not lines_match("e = 0.0355 rad", "max e = 0.0357 rad")
    assert lines_match("peak 5.8e3 N m", "peak 5.83e3 N m")
    assert not lines_match("peak 5.8e3 N m", "peak 5.9e3 N m")
    assert lines_match("3001 rows to t = 3 s in ... s", "x: 3001 rows to t = 3 s in 0.81 s (3.7x)")
    assert not lines_match("3001 rows", "3002 rows")


def test_expected_lines_are_found_in_order():
    printed = "a 1\nb 2\nc 3\n"
    assert find_missing("a 1\nc 3", printed) == []
    assert find_missing("c 3\na 1", printed) == ["a 1"]


def test_blocks_markers_and_outputs_are_parsed():
    md = ("text\n<!-- skip: takes minutes -->\n```sh\nmake demo\n```\n\n"
          "<!-- file: s.yaml -->\n```yaml\na: 1\n```\n```python\nprint(1)\n```\n"
          "```text output\n1\n```\n")
    blocks = parse(md)
    assert [(b.lang, b.runs) for b in blocks] == [("sh", False), ("yaml", False), ("python", True)]
    assert blocks[0].marks == {"skip": "takes minutes"}
    assert blocks[1].marks == {"file": "s.yaml"} and blocks[1].text == "a: 1\n"
    assert blocks[2].output == "1\n"
