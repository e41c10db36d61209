"""The documentation's examples run, and its links and pages exist.

Every ```python block of README.md and docs/ is executed, each in a fresh namespace with a
temporary folder as the working directory. A comment on the line before a block changes that:

* ``<!-- no-run: WHY -->`` skips the block, with WHY as the visible reason (a long campaign,
  a real machine);
* ``<!-- needs: runs -->`` runs it in a folder holding ``runs/``, what the README's main job
  leaves there: one loam dig (seed 1) written by `digloop.campaign.run_campaign`, its run log
  ``runs/run_0001.parquet`` and ``runs/summary.json``. It is made once per test session.

Shell blocks (```sh) are not run. The strict site build (``mkdocs build --strict``) runs in CI
as a step of its own; here only what is cheap: every page in mkdocs.yml's nav exists, every
relative link of the Markdown files points at a file, every ``::: module`` of the API reference
names a module that exists.
"""

from __future__ import annotations

import importlib.util
import os
import re
from pathlib import Path
from typing import NamedTuple

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PAGES = [ROOT / "README.md", *sorted(DOCS.rglob("*.md"))]

_FENCE = re.compile(r"^```(\w*)\s*$")
_MARK = re.compile(r"^<!--\s*(no-run|needs)\s*:\s*(.*?)\s*-->\s*$")
_LINK = re.compile(r"\]\(([^)\s]+)\)")


class Block(NamedTuple):
    path: Path
    line: int  # 1-based line of the opening fence
    lang: str
    code: str
    mark: tuple[str, str] | None  # ("no-run", why) or ("needs", what)

    @property
    def name(self) -> str:
        return f"{self.path.relative_to(ROOT)}:{self.line}"


def blocks(path: Path) -> list[Block]:
    """The fenced code blocks of a Markdown file, each with the marker on the line before it."""
    out: list[Block] = []
    lines = path.read_text(encoding="utf-8").splitlines()
    i = 0
    while i < len(lines):
        m = _FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        start, lang = i, m.group(1)
        j = i + 1
        while j < len(lines) and lines[j].strip() != "```":
            j += 1
        if j == len(lines):
            raise AssertionError(f"{path.relative_to(ROOT)}:{start + 1}: a code block that never closes")
        mark = _MARK.match(lines[start - 1].strip()) if start > 0 else None
        out.append(Block(path, start + 1, lang, "\n".join(lines[start + 1 : j]) + "\n",
                         (mark.group(1), mark.group(2)) if mark else None))
        i = j + 1
    return out


PYTHON = [b for p in PAGES for b in blocks(p) if b.lang == "python"]


def test_the_pages_have_python_examples():
    """The walk finds the README's examples (the parametrised test cannot pass on nothing)."""
    assert sum(b.path.name == "README.md" for b in PYTHON) >= 2
    assert len(PYTHON) >= 6


def test_markers_are_known_and_say_why():
    for b in PYTHON:
        if b.mark is not None:
            kind, what = b.mark
            assert what, f"{b.name}: a {kind} marker without its reason"
            assert kind == "no-run" or what == "runs", f"{b.name}: needs {what!r} (known: runs)"


@pytest.fixture(scope="session")
def main_job_runs(tmp_path_factory) -> Path:
    """``runs/`` as the main job leaves it: one loam dig, seed 1 (made once, shared by the
    pytest-xdist workers through a lock in their common temporary folder)."""
    import fcntl

    import kinematics as K
    from digloop.campaign import run_campaign
    from sim.scenario import load_scenario

    base = tmp_path_factory.getbasetemp()
    folder = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "docs_main_job"
    folder.mkdir(exist_ok=True)
    with open(folder / "lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (folder / "runs" / "summary.json").exists():
            run_campaign(load_scenario("loam"), K.default_machine(), [1], out_dir=folder / "runs", jobs=1)
    return folder / "runs"


@pytest.mark.parametrize("block", PYTHON, ids=[b.name for b in PYTHON])
def test_python_block_runs(block: Block, tmp_path, monkeypatch, request):
    if block.mark is not None and block.mark[0] == "no-run":
        pytest.skip(f"{block.name}: {block.mark[1]}")
    if block.mark == ("needs", "runs"):
        (tmp_path / "runs").symlink_to(request.getfixturevalue("main_job_runs"), target_is_directory=True)
    monkeypatch.chdir(tmp_path)
    code = compile(block.code, block.name, "exec")
    exec(code, {"__name__": "__main__"})  # noqa: S102 - the documentation's own examples


def test_readme_holds_the_two_commands():
    """A newcomer does everything with these two; .ci/run and bench/cli.py follow them."""
    sh = [b.code.strip() for b in blocks(ROOT / "README.md") if b.lang == "sh"]
    assert ('python3 -m venv .venv && . .venv/bin/activate && pip install ".[test]" && '
            "digloop dig --learn 6 --runs 4 --out runs --rrd runs/digs.rrd") in sh
    assert "python -m pytest -n auto -q" in sh


@pytest.mark.parametrize("page", PAGES, ids=[str(p.relative_to(ROOT)) for p in PAGES])
def test_relative_links_point_at_files(page: Path):
    text = re.sub(r"```.*?```", "", page.read_text(encoding="utf-8"), flags=re.S)
    bad = []
    for target in _LINK.findall(text):
        if re.match(r"[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
            continue  # a URL, or an anchor on the same page
        if not (page.parent / target.split("#")[0]).exists():
            bad.append(target)
    assert not bad, f"{page.relative_to(ROOT)}: links to missing files: {bad}"


def test_every_nav_page_exists_and_every_page_is_in_the_nav():
    yaml = pytest.importorskip("yaml")
    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text(encoding="utf-8"))

    def pages(entry) -> list[str]:
        if isinstance(entry, str):
            return [entry]
        if isinstance(entry, list):
            return [p for e in entry for p in pages(e)]
        return [p for v in entry.values() for p in pages(v)]

    nav = pages(config["nav"])
    assert [p for p in nav if not (DOCS / p).is_file()] == []
    assert sorted(str(p.relative_to(DOCS)) for p in DOCS.rglob("*.md")) == sorted(nav)


def test_api_reference_names_modules_that_exist():
    names = [m.group(1) for p in sorted((DOCS / "reference").glob("*.md"))
             for m in re.finditer(r"^::: ([\w.]+)\s*$", p.read_text(encoding="utf-8"), flags=re.M)]
    assert len(names) > 40
    assert [n for n in names if importlib.util.find_spec(n) is None] == []
