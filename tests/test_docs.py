"""The documentation's code, executed as a reader would run it: every shell and Python
block of the README and of every page in docs/, in order, in a fresh folder; a page's
files (a block after "`path`:") are written first. Where a block is too slow or cannot
run inside the tests, the comment before it says what the test does instead:

- ``<!-- test: replace: OLD => NEW; ... -->``: run it with these substitutions (smaller
  counts, shorter windows);
- ``<!-- test: instead: COMMAND (why) -->``: run COMMAND in its place;
- ``<!-- test: skip: why -->``: not run (the set-up and the test suite, which .ci/run runs);
- ``<!-- test: team file -->``: a TOML team file, read and simulated.

The README's Python example is also compared with the output it shows
(``tests/test_readme.py``); the own-estimator tutorial's outputs are checked below."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import require_shared_data

try:
    import tomllib
except ImportError:  # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
SHARED = ROOT.parent / "shared"
#: a fenced block, with the comment or the "`path`:" line before it
BLOCK = re.compile(
    r"(?:^<!-- test: (?P<test>.*?) -->\n|^`(?P<path>[^`\n]+)`:\n\n)?"
    r"^```(?P<lang>\w*)\n(?P<body>.*?)^```\n",
    re.M | re.S,
)
#: the pages whose code runs as a whole in a test of its own (below)
OWN_TEST = ("your-estimator.md",)


def blocks(page: Path) -> list[dict]:
    """Every fenced block of ``page``, in order: its path (a file), language, text and
    test instruction."""
    return [m.groupdict() for m in BLOCK.finditer(page.read_text())]


def prepared(body: str, test: str | None, cwd: Path) -> str | None:
    """The shell text a block runs as in the tests (None: not run): its instruction
    applied, the repository's own paths made absolute, outputs in ``cwd``."""
    if test:
        kind, _, arg = test.partition(":")
        if kind == "skip":
            return None
        if kind == "instead":
            body = arg.split(" (")[0].strip() + "\n"
        elif kind == "replace":
            for pair in arg.split(";"):
                old, new = (s.strip() for s in pair.split("=>"))
                assert old in body, f"the block has no {old!r} to replace"
                body = body.replace(old, new)
    body = re.sub(r"(?<![\w/.])(tests|experiments)/", rf"{ROOT}/\1/", body)
    body = body.replace("../shared/", f"{SHARED}/")
    return body


def run_page(page: Path, cwd: Path) -> list[str]:
    """Every block of ``page`` as a reader would take it, in ``cwd``; the outputs of
    those that ran. A Python block followed by the output it prints (a ``text`` block)
    is left to ``tests/test_readme.py``, which runs it and compares."""
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    outputs = []
    found = blocks(page)
    for i, b in enumerate(found):
        if b["lang"] == "python" and i + 1 < len(found) and found[i + 1]["lang"] == "text":
            continue
        if b["path"]:
            (cwd / b["path"]).parent.mkdir(parents=True, exist_ok=True)
            (cwd / b["path"]).write_text(b["body"])
            continue
        if b["test"] == "team file":
            check_team_file(b["body"])
            continue
        if b["lang"] in ("sh", "bash"):
            text = prepared(b["body"], b["test"], cwd)
            if text is None:
                continue
            cmd = ["bash", "-euo", "pipefail", "-c", text]
        elif b["lang"] == "python":
            cmd = [sys.executable, "-c", b["body"]]
        else:
            continue  # output shown, a layout, a file without a name: nothing to run
        res = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True,
                             timeout=1800)  # fmt: skip
        assert res.returncode == 0, f"{page.name}: {cmd[-1]}\n{res.stdout}\n{res.stderr}"
        outputs.append(res.stdout)
    return outputs


def check_team_file(text: str) -> None:
    """A TOML team file the docs show is one coopfg reads and simulates."""
    from coopfg.config import ScenarioConfig
    from coopfg.simulation.team import generate_team
    from coopfg.simulation.teamfile import team_from_dict

    config = ScenarioConfig(epochs=20)
    team = generate_team(team_from_dict(tomllib.loads(text), config), config, 0, range(2))
    assert team.agents >= 2 and team.ranges.shape[0] == 2


PAGES = [ROOT / "README.md", *sorted(p for p in DOCS.glob("*.md") if p.name not in OWN_TEST)]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_block_of_the_page_runs(page, tmp_path):
    needs_data = any("../shared/" in b["body"] for b in blocks(page))
    if needs_data:
        require_shared_data(SHARED)
    run_page(page, tmp_path)


def test_every_runnable_block_is_run_or_says_why_not():
    for page in [ROOT / "README.md", *DOCS.glob("*.md")]:
        for b in blocks(page):
            if b["lang"] in ("sh", "bash", "python") and b["test"]:
                kind = b["test"].partition(":")[0]
                assert kind in ("replace", "instead", "skip"), (page.name, b["test"])
                if kind == "skip":
                    assert b["test"].partition(":")[2].strip(), "a skip says why"


def test_a_replacement_that_no_longer_matches_fails():
    with pytest.raises(AssertionError, match="no '--runs 100'"):
        prepared("coopfg compare --runs 50\n", "replace: --runs 100 => --runs 3", Path("."))
    assert prepared("x\n", "skip: why", Path(".")) is None
    assert prepared("a tests/data b\n", None, Path(".")) == f"a {ROOT}/tests/data b\n"


def test_the_tutorial_block_finder_sees_every_block():
    found = blocks(DOCS / "your-estimator.md")
    assert [b["path"] for b in found if b["path"]] == ["my-ci/pyproject.toml",
                                                       "my-ci/my_ci/__init__.py"]  # fmt: skip
    assert [b["lang"] for b in found if not b["path"]] == ["sh", "python", "sh", "sh"]


def test_the_own_estimator_tutorial_runs_as_written(tmp_path):
    try:
        outputs = run_page(DOCS / "your-estimator.md", tmp_path)
    finally:
        subprocess.run([sys.executable, "-m", "pip", "uninstall", "-y", "-q", "my-ci"],
                       capture_output=True)  # fmt: skip
    checked = outputs[1]
    pair, team = checked.split("inflated-ekf (team)")
    assert "inflated-ekf (pair): passed" in pair and ": consistent" in pair, checked
    # what the page says was measured: optimistic on the team, reported as not claimed
    assert team.startswith(": passed") and ": optimistic (not claimed" in team, checked
    rows = (tmp_path / "out" / "inflated-team" / "summary.csv").read_text()
    assert "inflated-ekf" in rows and "isam2" in rows
    paper = tmp_path / "out" / "inflated-paper" / "estimators"
    assert "inflated-ekf" in (paper / "inflated-ekf" / "table_range_noise.md").read_text()
    info = (tmp_path / "out" / "inflated-team" / "run_info.json").read_text()
    assert "InflatedEKF" in info and "estimator_code" in info


@pytest.mark.parametrize("page", sorted(DOCS.glob("*.md")), ids=lambda p: p.name)
def test_every_docs_page_has_closed_fences(page):
    assert page.read_text().count("```") % 2 == 0
