"""The code a reader must hold in mind (docs/architecture.md, "Sizes a reader can hold"): no
function over `MAX_FUNCTION_LINES` lines and no module over `MAX_MODULE_LINES`, anywhere in the
project's code. A function on a per-step path may stay longer where splitting it would cost
that step measurably; it says so in a comment line directly above its ``def`` (or decorator)
that starts with ``# Long by choice:`` and gives the figure, and there are at most
`MAX_LONG_BY_CHOICE` of them."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("kinematics", "controller", "envelope", "sim", "runlog", "canbus", "viz", "digloop")
#: the project's code: the packages, the benches and the scripts (tests are not counted)
CODE = (*PACKAGES, "bench", "scripts")
MAX_FUNCTION_LINES = 100
MAX_MODULE_LINES = 1000
MAX_LONG_BY_CHOICE = 3
MARK = "# Long by choice:"


def _files() -> list[Path]:
    return sorted(f for d in CODE for f in (ROOT / d).rglob("*.py"))


def _functions(tree: ast.AST):
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield node


def _start(node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """The first line of a function with its decorators (1-based)."""
    return min([node.lineno, *(d.lineno for d in node.decorator_list)])


def long_functions() -> list[tuple[str, int, bool]]:
    """(``path:name``, lines from ``def`` to the last line, marked ``Long by choice``) of every
    function over the limit."""
    out = []
    for f in _files():
        text = f.read_text(encoding="utf-8")
        lines = text.splitlines()
        for node in _functions(ast.parse(text)):
            n = node.end_lineno - node.lineno + 1
            if n > MAX_FUNCTION_LINES:
                above = lines[_start(node) - 2].strip() if _start(node) >= 2 else ""
                out.append((f"{f.relative_to(ROOT)}:{node.name}", n, above.startswith(MARK)))
    return out


def test_the_walk_finds_the_code():
    files = _files()
    assert len(files) > 50 and any(f.name == "loop.py" for f in files)
    assert sum(1 for f in files for _ in _functions(ast.parse(f.read_text(encoding="utf-8")))) > 500


def test_no_function_a_reader_must_scroll():
    unmarked = [f"{name}: {n} lines" for name, n, marked in long_functions() if not marked]
    assert not unmarked, f"over {MAX_FUNCTION_LINES} lines without a '{MARK}' line above: {unmarked}"


def test_long_by_choice_is_rare_and_says_why():
    marked = [(name, n) for name, n, m in long_functions() if m]
    assert len(marked) <= MAX_LONG_BY_CHOICE, marked
    for f in _files():
        for line in f.read_text(encoding="utf-8").splitlines():
            if line.strip().startswith(MARK):
                reason = line.strip()[len(MARK):]
                assert any(c.isdigit() for c in reason) and "%" in reason, (f.name, line)


def test_no_module_over_the_limit():
    big = [f"{f.relative_to(ROOT)}: {n}" for f in _files()
           if (n := len(f.read_text(encoding="utf-8").splitlines())) > MAX_MODULE_LINES]
    assert not big, big


def test_the_check_sees_a_long_function(tmp_path, monkeypatch):
    """The walk counts a function from its ``def`` to its last line: one of the limit passes,
    one more fails, and the mark above it (through a decorator) is found."""
    pkg = tmp_path / "bench"
    pkg.mkdir()
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES - 1))
    (pkg / "ok.py").write_text(f"def ok():\n{body}\n", encoding="utf-8")
    (pkg / "bad.py").write_text(f"def bad():\n{body}\n    y = 0\n", encoding="utf-8")
    (pkg / "marked.py").write_text(f"{MARK} 3 % of the step\n@staticmethod\ndef fine():\n{body}\n    y = 0\n",
                                   encoding="utf-8")
    monkeypatch.setitem(globals(), "ROOT", tmp_path)
    found = {name.split(":")[1]: (n, m) for name, n, m in long_functions()}
    assert found == {"bad": (MAX_FUNCTION_LINES + 1, False), "fine": (MAX_FUNCTION_LINES + 1, True)}


def test_every_package_is_installed():
    """setuptools installs the packages pyproject.toml names, no others: a package folder left
    out imports in a checkout and fails in an installed wheel; the DBC is package data."""
    import tomllib

    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]
    found = {".".join(f.parent.relative_to(ROOT).parts) for d in PACKAGES for f in (ROOT / d).rglob("__init__.py")}
    assert found - set(cfg["packages"]) == set(), found - set(cfg["packages"])
    assert "*.dbc" in cfg["package-data"]["canbus"]
