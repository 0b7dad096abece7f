"""The README's Python blocks, run as a reader would run them: each one followed by a
``text`` block prints what that block says, its numbers to the last digit shown (give or
take one unit there: another machine may round the other way)."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
#: the pages that show the example with its output: the README and the docs' first page
SHOWN = (README, README.parent / "docs" / "getting-started.md")
FENCE = re.compile(r"^```(\w*)\n(.*?)^```$", re.MULTILINE | re.DOTALL)
NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")


def python_blocks_with_output(text: str) -> list[tuple[str, str]]:
    """(code, expected output) of every ``python`` block whose next block is ``text``."""
    blocks = [(m.group(1), m.group(2)) for m in FENCE.finditer(text)]
    return [(code, out) for (lang, code), (nxt, out) in zip(blocks, blocks[1:], strict=False)
            if lang == "python" and nxt == "text"]  # fmt: skip


def assert_prints_as_documented(got: str, expected: str) -> None:
    """The same lines and words; each number within one unit of its last shown digit."""
    got_lines, want_lines = got.strip().splitlines(), expected.strip().splitlines()
    assert len(got_lines) == len(want_lines), (got, expected)
    for g, w in zip(got_lines, want_lines, strict=True):
        assert NUMBER.sub("#", g).split() == NUMBER.sub("#", w).split(), (g, w)
        for a, b in zip(NUMBER.findall(g), NUMBER.findall(w), strict=True):
            unit = 10.0 ** -len(b.partition(".")[2]) if "." in b else 1.0
            assert abs(float(a) - float(b)) <= unit * 1.01, (a, b, g, w)


def test_the_comparison_is_loose_only_where_it_should_be():
    shown = "ut-sci   RMSE 7.95 m, ANEES 2.76 [2.68, 2.86] (ideal 2): optimistic"
    assert_prints_as_documented(shown.replace("7.95", "7.96"), shown)  # the last digit
    for wrong in (shown.replace("7.95", "7.97"), shown.replace("optimistic", "consistent"),
                  shown.replace("ut-sci", "isam2"), shown + "\nanother line"):  # fmt: skip
        with pytest.raises(AssertionError):
            assert_prints_as_documented(wrong, shown)


def test_the_readme_python_example_prints_what_it_says():
    pairs = {}
    for page in SHOWN:
        found = python_blocks_with_output(page.read_text())
        assert found, f"{page.name}'s Python example has no output block after it"
        pairs.update(dict.fromkeys(found))  # the same example on both pages runs once
    for code, expected in pairs:
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            exec(compile(code, str(README), "exec"), {"__name__": "__readme__"})
        assert_prints_as_documented(buf.getvalue(), expected)
