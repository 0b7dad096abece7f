"""The documentation's code, executed as a reader would run it: the tutorial's files are
written, its shell commands and Python blocks run in order in a fresh folder (the slow
counts made smaller, as marked), and what the page says comes out is checked."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[1] / "docs"
#: a fenced block, with the paragraph line before it (a file's path is given as "`path`:")
BLOCK = re.compile(r"(?:^`(?P<path>[^`\n]+)`:\n\n)?^```(?P<lang>\w*)\n(?P<body>.*?)^```\n",
                   re.M | re.S)
#: counts the tests make smaller: the page's, then the test's
SMALLER = {"--runs 20": "--runs 4", "--runs 400": "--runs 24"}


def blocks(page: Path) -> list[tuple[str | None, str, str]]:
    """(path or None, language, text) of every fenced block of ``page``, in order."""
    return [(m["path"], m["lang"], m["body"]) for m in BLOCK.finditer(page.read_text())]


def run_page(page: Path, cwd: Path) -> list[str]:
    """Every block of ``page`` as a reader would take it, in ``cwd``; the outputs."""
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    outputs = []
    for path, lang, body in blocks(page):
        if path:
            (cwd / path).parent.mkdir(parents=True, exist_ok=True)
            (cwd / path).write_text(body)
            continue
        if lang == "sh":
            for old, new in SMALLER.items():
                body = body.replace(old, new)
            cmd = ["bash", "-euo", "pipefail", "-c", body]
        elif lang == "python":
            cmd = [sys.executable, "-c", body]
        else:
            continue  # equations, toml shown without a file: nothing to run
        res = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True,
                             timeout=1800)
        assert res.returncode == 0, f"{page.name}: {body}\n{res.stdout}\n{res.stderr}"
        outputs.append(res.stdout)
    return outputs


def test_the_tutorial_block_finder_sees_every_block():
    found = blocks(DOCS / "your-estimator.md")
    assert [p for p, _, _ in found if p] == ["my-ci/pyproject.toml", "my-ci/my_ci/__init__.py"]
    assert [lang for p, lang, _ in found if not p] == ["sh", "python", "sh", "sh"]


def test_the_own_estimator_tutorial_runs_as_written(tmp_path):
    try:
        outputs = run_page(DOCS / "your-estimator.md", tmp_path)
    finally:
        subprocess.run([sys.executable, "-m", "pip", "uninstall", "-y", "-q", "my-ci"],
                       capture_output=True)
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
