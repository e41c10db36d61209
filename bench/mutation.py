"""Benchmark: mutation score of the controller's protections (mutmut 3).

    pip install ".[bench]"
    python bench/mutation.py [--module safety|sensing|estimator|residuals|envelope_logic|loop|path ...] [--jobs N]
                             [--keep DIR] [--survivors-file PATH] [--rescore DIR] [--renumber REV]

mutmut changes one operator, constant or argument at a time in the code under test (a
*mutant*: ``x <= lo`` → ``x < lo``, ``0.5`` → ``1.5``, ``return v`` → ``return None``) and runs
the tests that call the function; a mutant that no test notices is a behaviour change the
suite would let through. The code measured is what protects the machine:

* ``safety``    — `controller/safety.py`, all of it (the supervisor);
* ``sensing``   — `controller/sensing.py`, all of it (the sensor checks);
* ``estimator`` — `controller/estimator.py`, all of it (the force estimator: its IMU parity,
  gyro-bias and carry checks, the update, the weighing, and the config's validation);
* ``residuals`` — `controller/residuals.py`, all of it (the stroke-drift residual);
* ``envelope_logic`` — `controller/envelope_logic.py`, all of it (the reaction to the band);
* ``loop``      — the tick's composition in `controller/loop.py`: ``step`` and its stages
  ``_faults``, ``_sensor_faults``, ``_nis_high``, ``_contents``, ``_adjust``, ``_tick_info`` (not
  the config builder, not the `Controller` shell);
* ``path``      — `controller/path.py`, all of it (modes, positioning, progress and its lag
  limit, the bucket held while backing off).

The working tree is left alone: its tracked and untracked-but-not-ignored files are copied to
a temporary directory, the mutmut configuration is written into the copy's pyproject.toml,
and ``mutmut run`` runs there, one mutant per core (``--jobs``). mutmut's stats run records
which tests call each mutated function; a mutant then runs those tests only, fastest first
(by their recorded call time), stopping at the first failure. The stats run sees the fast
unit tests only: `SLOW_TESTS`, the closed-loop digs, are left out of the mutation run, so
these scores are what the unit tests of each block catch on their own; so are `SOURCE_TESTS`,
which read the code's text rather than run it (in mutmut's copy a mutated module holds every
mutant of it). A pytest plugin
written into the copy stops the run if a project package is imported from anywhere but
mutmut's ``mutants/`` copy (the editable install maps the packages to the working tree), and
memoises the servo design (see `_PLUGIN`). A killed mutant costs its fastest failing test; a
surviving one every test that calls its function (for the tick's blocks, hundreds), so the wall
time (``bench_s``) grows with the survivors more than with the mutants.

The tests see the code under test as mutmut's parent process left it: a configuration built at
a test module's import is built before any mutant is active, so the limits a configuration
derives when it is built (`SensingConfig`'s pressure range, `EstimatorConfig`'s parity gain)
are tested only by tests that build their own.

Counting, per module (``--module``, default all of them):

* ``mutants``   — mutants of the measured functions;
* ``killed``    — a test failed with the mutant in place;
* ``survived``  — every test that calls the function passed;
* ``no_tests``  — no test of the mutation run calls the function; counted as not killed;
* ``timeout``   — the tests ran past mutmut's limit (15 × (their recorded call time + 10 s)
  wall, or twice that in CPU time). Nothing measured loops, so a timeout is load, not a
  verdict: not checked;
* ``not_checked`` — no verdict otherwise: suspicious (pytest crashed), segfault, skipped,
  interrupted, never run;
* ``equivalent`` — listed in ``bench/mutation_equivalent.toml`` (name → why no test can tell
  it from the original); a listed mutant that was killed is counted as killed, with a warning;
* ``score`` = killed / (mutants − equivalent − timeout − not_checked)
  = killed / (killed + survived + no_tests).

Printed: the table, the surviving mutants per module (name, function and the changed line;
``--survivors-file`` writes the full diffs), the equivalent mutants with their reasons, the
bench's wall time, and as the last line one JSON object: ``mutation_score_<module>`` (a
fraction, null for a module not run), ``mutants`` and ``survivors`` (survived + no tests,
equivalents left out, over the modules run) and ``bench_s``. ``--keep DIR`` keeps the copy;
``cd DIR && mutmut browse`` then shows every mutant, and ``--rescore DIR`` scores that run again,
without running anything, against the equivalents listed now (read the survivors, list the
ones no test can tell apart with their reasons, rescore). An edit renumbers the mutants after
it in its function: ``--renumber REV`` (no run) renames the listed equivalents from git
revision REV's numbering to the working tree's, mutant by mutant by their diffs.
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
EQUIVALENT_FILE = Path(__file__).resolve().parent / "mutation_equivalent.toml"
# what a kept run's copy records of the run (for --rescore)
RUN_FILE = "bench-mutation-run.json"

# module key → (file, mutmut mutant-name globs; mutmut names a mutant
# ``<module>.x_<function>__mutmut_<n>``, methods ``<module>.xǁ<Class>ǁ<method>__mutmut_<n>``)
MODULES: dict[str, tuple[str, tuple[str, ...]]] = {
    "safety": ("controller/safety.py", ("controller.safety.*",)),
    "sensing": ("controller/sensing.py", ("controller.sensing.*",)),
    "estimator": ("controller/estimator.py", ("controller.estimator.*",)),
    "residuals": ("controller/residuals.py", ("controller.residuals.*",)),
    "envelope_logic": ("controller/envelope_logic.py", ("controller.envelope_logic.*",)),
    "loop": (
        "controller/loop.py",
        tuple(f"controller.loop.x_{f}__mutmut_*" for f in (
            "step", "_faults", "_sensor_faults", "_nis_high", "_contents", "_adjust", "_tick_info")),
    ),
    "path": ("controller/path.py", ("controller.path.*",)),
}

# Closed-loop digs, left out of the mutation run. Each simulates seconds of digging (1–2 s a
# test), and mutmut would run every one of them for each mutant of every function a dig
# touches, which is all of the code measured here: hours instead of minutes, for tests that
# check the whole loop rather than one block's rules. test_cli's digs go with them (its
# `rate` tests call none of the measured code).
SLOW_TESTS = (
    "tests/test_closed_loop.py",
    "tests/test_protections.py",  # closed-loop protection tests
    "tests/test_cli.py",
    "tests/test_cli_doors.py",  # the command line's digs, as test_cli's
    "tests/test_campaign.py",  # campaigns of digs
    "tests/test_fault_campaign.py",  # faulted campaigns of digs (a 30-run campaign as a module fixture)
    # campaigns on Ray: besides digs, ray.init in mutmut's process leaves its gRPC client
    # threads there, and a process forked after it (the process-pool campaign of the same test,
    # every mutant's run) can crash collecting the client's copy (SIGSEGV in grpc's Channel)
    "tests/test_ray.py",
    "tests/test_viz.py",  # recordings of digs
    "tests/test_browser.py",
    "tests/test_contents.py",  # closed-loop digs on unplanned ground
    "tests/test_offline.py",  # a simulated run recorded and estimated offline
    "tests/test_imu_closed_loop.py",  # digs with link IMUs
    "tests/test_contact.py",  # digs at four plant steps, and the soil force's spectrum
    "tests/test_envelope_logic.py::test_a_boulder_dig_with_an_envelope_finishes",
    "tests/test_envelope_logic.py::test_backing_off_the_tick_runs_the_path_back_with_the_bucket_held",
    "tests/test_envelope_logic.py::test_the_tick_with_an_envelope_keeps_the_nominal_plan_inside_the_band",
)

# Tests of the source text, left out of the mutation run: they call none of the measured code,
# and mutmut's copy of a mutated module holds all of its mutants, which fails them in the stats
# run and stops the bench: its length (controller/sensing.py: 60 664 lines, over test_layout's
# module limit), the mutated kinds in its Reason(...) calls ("XXmissingXX"), the mutated
# record(...) calls (record(None, ...)).
SOURCE_TESTS = (
    "tests/test_layout.py",
    "tests/test_types.py::test_every_reason_kind_is_one_word_in_the_table",
    "tests/test_types.py::test_positional_records_name_their_fields_in_order",
)

# statuses of `mutmut results`, by column
_COLUMN = {
    "killed": "killed",
    "caught by type check": "killed",
    "survived": "survived",
    "no tests": "no_tests",
    "timeout": "timeout",
}
_COLUMNS = ("mutants", "killed", "survived", "no_tests", "timeout", "not_checked", "equivalent")

# A pytest plugin written into the copy (``-p`` on every pytest run of mutmut's):
# * the guard: stop if a project module was imported from anywhere but mutants/ (an editable
#   install maps the packages to the working tree, behind sys.path but there);
# * the servo design memoised: python-control's loop design takes 1.5–2 s, and test_loop's
#   module fixture pays it in every forked mutant run. The servo is not measured and its
#   inputs (cylinder models, period) come from code that is not mutated, so a design computed
#   once in mutmut's main process and inherited by the forks is the same design (were servo.py
#   ever measured, the memo would hide its mutants: drop it then).
_PLUGIN = '''\
"""Written by bench/mutation.py: the import guard and the memoised servo design."""
import functools
import os
import sys

import pytest

_HERE = os.path.dirname(os.path.abspath(__file__))
_PACKAGES = {packages!r}


def _memoised(design):
    cache = {{}}

    @functools.wraps(design)
    def memo(models, control_period_s, **kw):
        key = (tuple(models), control_period_s, tuple(sorted(kw.items())))
        try:
            hit = cache.get(key)
        except TypeError:  # unhashable arguments: design afresh
            return design(models, control_period_s, **kw)
        if hit is None:
            hit = cache[key] = design(models, control_period_s, **kw)
        return hit

    memo.bench_memoised = True
    return memo


def pytest_configure(config):
    import controller.servo as servo

    design = getattr(servo, "design_servo", None)
    if design is not None and not getattr(design, "bench_memoised", False):
        servo.design_servo = _memoised(design)


def pytest_collection_finish(session):
    wrong = sorted(
        f"{{name}} ({{getattr(mod, '__file__', None)}})"
        for name, mod in list(sys.modules.items())
        if name.partition(".")[0] in _PACKAGES
        and getattr(mod, "__file__", None) is not None
        and not os.path.abspath(mod.__file__).startswith(_HERE + os.sep)
    )
    if wrong:
        pytest.exit("project modules imported from outside " + _HERE + ": " + ", ".join(wrong), returncode=4)
'''
_PLUGIN_NAME = "_bench_mutation_plugin"


def copy_tree(src: Path, dst: Path) -> int:
    """Copy the tracked and untracked-but-not-ignored files of the repository ``src`` to ``dst``.

    Returns
    -------
    int
        Files copied.
    """
    out = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=src, check=True, capture_output=True,
    ).stdout.decode()
    n = 0
    for rel in sorted(set(filter(None, out.split("\0")))):
        path = src / rel
        if rel.split("/", 1)[0] == "mutants" or not path.is_file():  # deleted, or a submodule
            continue
        (dst / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(path, dst / rel)
        n += 1
    return n


def write_config(work: Path, modules: list[str]) -> list[str]:
    """Write ``[tool.mutmut]`` into the copy's pyproject.toml and the pytest plugin beside it.

    Returns
    -------
    list of str
        The mutant-name globs to pass to ``mutmut run``.
    """
    packages = sorted(p.name for p in work.iterdir() if (p / "__init__.py").is_file() and p.name != "tests")
    (work / f"{_PLUGIN_NAME}.py").write_text(_PLUGIN.format(packages=tuple(packages)))
    # everything but the mutated package goes into mutants/ unchanged, so that the tests find
    # the project's other packages (and data files) in the copy, never in the working tree
    also_copy = sorted(p.name for p in work.iterdir() if p.name not in ("controller", "mutants"))
    deselect = [f"--deselect={t}" if "::" in t else f"--ignore={t}" for t in SLOW_TESTS + SOURCE_TESTS]
    cfg = {
        "source_paths": ["controller"],
        "only_mutate": [MODULES[m][0] for m in modules],
        "also_copy": also_copy,
        # the stats run (which tests call which function) and the forced-fail check
        "pytest_add_cli_args_test_selection": ["tests", *deselect],
        # every pytest run: the plugin; no cache writes
        "pytest_add_cli_args": ["-p", _PLUGIN_NAME, "-p", "no:cacheprovider"],
        # the limit is 15 × (the tests' recorded time + this) s; mutmut records a test's call
        # only, not its fixtures (test_loop's take seconds), and its default of 1 s is tight
        # under load. Nothing measured loops, so a generous limit costs nothing
        "timeout_constant": 10.0,
        # the copy is not a git repository; nothing to compare with
        "use_git_change_detection": False,
    }
    pyproject = work / "pyproject.toml"
    text = pyproject.read_text(encoding="utf-8")
    if "mutmut" in tomllib.loads(text).get("tool", {}):
        raise SystemExit("pyproject.toml already has a [tool.mutmut] table; this bench writes its own")
    lines = ["", "[tool.mutmut]"] + [f"{k} = {json.dumps(v, ensure_ascii=False)}" for k, v in cfg.items()]
    pyproject.write_text(text.rstrip("\n") + "\n" + "\n".join(lines) + "\n", encoding="utf-8")
    tomllib.loads(pyproject.read_text(encoding="utf-8"))  # what mutmut will read must parse
    return [g for m in modules for g in MODULES[m][1]]


def _mutmut() -> str:
    exe = Path(sys.executable).with_name("mutmut")
    found = str(exe) if exe.exists() else shutil.which("mutmut")
    if not found:
        raise SystemExit('mutmut not found: pip install ".[bench]"')
    return found


def run_mutmut(work: Path, globs: list[str], jobs: int, log_path: Path) -> None:
    """``mutmut run`` in ``work``; its output goes to ``log_path``, its progress line here once a minute."""
    cmd = [_mutmut(), "run", "--max-children", str(jobs), *globs]
    print("$", " ".join(cmd[:4]), " ".join(globs), flush=True)
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)  # nothing but the mutants/ copy may provide the project
    t0 = last = time.monotonic()
    status = ""
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(cmd, cwd=work, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        assert proc.stdout is not None
        buf = b""
        while chunk := proc.stdout.read1(65536):
            log.write(chunk)
            buf = (buf + chunk)[-4096:]
            # the progress line is rewritten in place with \r
            parts = [p for p in buf.replace(b"\n", b"\r").split(b"\r") if p.strip()]
            if parts:
                status = parts[-1].decode(errors="replace").strip()
            now = time.monotonic()
            if now - last >= 60.0 and status:
                print(f"  [{(now - t0) / 60:5.1f} min] {status}", flush=True)
                last = now
        rc = proc.wait()
    print(f"  [{(time.monotonic() - t0) / 60:5.1f} min] {status}", flush=True)
    if rc != 0:
        tail = log_path.read_bytes()[-6000:].decode(errors="replace").replace("\r", "\n")
        print(tail, file=sys.stderr)
        raise SystemExit(f"mutmut run failed (exit {rc}); its output: {log_path}")


def results(work: Path) -> dict[str, str]:
    """Mutant name → mutmut status, from ``mutmut results --all true``."""
    out = subprocess.run([_mutmut(), "results", "--all", "true"], cwd=work, check=True, capture_output=True, text=True).stdout
    status = {}
    for line in out.splitlines():
        name, sep, st = line.strip().rpartition(": ")
        if sep and "__mutmut_" in name:
            status[name] = st
    return status


_DIFFS = """
import json, sys
from mutmut.mutation.diff_apply import get_diff_for_mutant
print(json.dumps({n: get_diff_for_mutant(n) for n in json.load(sys.stdin)}))
"""


def diffs(work: Path, names: list[str]) -> dict[str, str]:
    """Mutant name → unified diff, in one process (``mutmut show`` per name costs 0.6 s each;
    it is the fallback if mutmut's internals have moved)."""
    out = subprocess.run([sys.executable, "-c", _DIFFS], cwd=work, input=json.dumps(names), capture_output=True, text=True)
    if out.returncode == 0:
        return json.loads(out.stdout)
    found = {}
    for n in names:
        r = subprocess.run([_mutmut(), "show", n], cwd=work, capture_output=True, text=True)
        found[n] = r.stdout.strip() if r.returncode == 0 else f"(mutmut show failed: {r.stderr.strip()[-200:]})"
    return found


def one_line(d: str) -> str:
    """The changed lines of a diff as ``old → new`` (``⏎`` between lines)."""
    old = [x[1:].strip() for x in d.splitlines() if x.startswith("-") and not x.startswith("---")]
    new = [x[1:].strip() for x in d.splitlines() if x.startswith("+") and not x.startswith("+++")]
    return f"{' ⏎ '.join(old)}  →  {' ⏎ '.join(new)}"


def function_of(name: str) -> str:
    """``controller.path.x__smooth__mutmut_3`` → ``_smooth``; methods as ``Class.method``."""
    mangled = name.rpartition(".")[2].partition("__mutmut_")[0]
    if mangled.startswith("xǁ"):
        return mangled[2:].replace("ǁ", ".")
    return mangled[2:]


def load_equivalent(path: Path) -> dict[str, str]:
    """Mutant name → reason from the equivalent-mutants file (absent: none)."""
    if not path.exists():
        return {}
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    bad = [k for k, v in data.items() if not isinstance(v, str) or not v.strip()]
    if bad:
        raise SystemExit(f"{path}: each entry must be a mutant name = a one-line reason; not: {bad}")
    return data


def tally(status: dict[str, str], modules: list[str], equivalent: dict[str, str]) -> dict[str, dict]:
    """Per module: the columns, the score and the mutants by column."""
    out = {}
    for mod in modules:
        globs = MODULES[mod][1]
        names = sorted((n for n in status if any(fnmatch.fnmatchcase(n, g) for g in globs)), key=_natural)
        row = {c: 0 for c in _COLUMNS}
        by: dict[str, list[str]] = {c: [] for c in _COLUMNS}
        for n in names:
            col = _COLUMN.get(status[n], "not_checked")
            if n in equivalent and col != "killed":
                col = "equivalent"
            row[col] += 1
            by[col].append(n)
        row["mutants"] = len(names)
        checked = row["killed"] + row["survived"] + row["no_tests"]
        row["score"] = row["killed"] / checked if checked else None
        out[mod] = {"row": row, "by": by, "names": names}
    return out


def _natural(name: str) -> tuple[str, int]:
    head, _, n = name.rpartition("__mutmut_")
    return head, int(n) if n.isdigit() else 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--module", action="extend", nargs="+", choices=list(MODULES),
                    help="modules to measure (one or more, the flag repeatable; default all)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="mutmut's --max-children (default: the CPU count)")
    ap.add_argument("--keep", type=Path, metavar="DIR", help="make the copy in DIR (new or empty) and keep it, for `mutmut browse`")
    ap.add_argument("--survivors-file", type=Path, metavar="PATH", help="write the surviving mutants with their diffs here")
    ap.add_argument("--rescore", type=Path, metavar="DIR",
                    help="no run: score the run kept in DIR (--keep) again, against the equivalents listed now")
    ap.add_argument("--renumber", metavar="REV",
                    help="no run: rename the listed equivalents from git revision REV's numbering to the working tree's")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    modules = [m for m in MODULES if m in (args.module or MODULES)]
    equivalent = load_equivalent(EQUIVALENT_FILE)

    if args.rescore is not None:
        return rescore(args.rescore.resolve(), modules, equivalent, args.survivors_file)
    if args.renumber is not None:
        return renumber(args.renumber, modules, equivalent)
    if args.keep is not None:
        work = args.keep.resolve()
        if work.exists() and any(work.iterdir()):
            raise SystemExit(f"--keep {work}: exists and is not empty")
        work.mkdir(parents=True, exist_ok=True)
        tmp = None
    else:
        tmp = tempfile.TemporaryDirectory(prefix="digloop-mutation-")
        work = Path(tmp.name)
    try:
        n = copy_tree(ROOT, work)
        globs = write_config(work, modules)
        print(f"copied {n} files of {ROOT} to {work}; modules: {', '.join(modules)}; jobs: {args.jobs}")
        print(f"left out of the mutation run: {', '.join(SLOW_TESTS + SOURCE_TESTS)}")
        run_mutmut(work, globs, args.jobs, work / "mutmut-run.log")
        bench_s = time.perf_counter() - t0
        (work / RUN_FILE).write_text(json.dumps({"modules": modules, "jobs": args.jobs, "bench_s": bench_s}), encoding="utf-8")
        status = results(work)
        table = tally(status, modules, equivalent)
        shown = {n for t in table.values() for c in ("survived", "no_tests", "equivalent") for n in t["by"][c]}
        diff = diffs(work, sorted(shown))
    finally:
        if tmp is not None:
            tmp.cleanup()
    report(table, status, diff, modules, equivalent, args.jobs, bench_s, args.survivors_file)
    if args.keep is not None:
        print(f"copy kept: {work} (cd there and run `mutmut browse`; `--rescore {work}` scores it again)")
    return 0


def rescore(work: Path, modules: list[str], equivalent: dict[str, str], survivors_file: Path | None) -> int:
    """Score the run kept in ``work`` again (its mutmut results, the equivalents listed now)."""
    try:
        run = json.loads((work / RUN_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise SystemExit(f"--rescore {work}: not a run kept by this bench ({RUN_FILE}: {e})") from None
    modules = [m for m in modules if m in run["modules"]]
    status = results(work)
    table = tally(status, modules, equivalent)
    shown = {n for t in table.values() for c in ("survived", "no_tests", "equivalent") for n in t["by"][c]}
    report(table, status, diffs(work, sorted(shown)), modules, equivalent, run["jobs"], run["bench_s"], survivors_file)
    return 0


def mutant_diffs(code: str, path: str) -> dict[str, tuple[str, ...]]:
    """Mutant name (``<module>.x_<function>__mutmut_<n>``) → its changed lines (``-``/``+``
    lines against the function's original), for the source ``code`` of ``path`` as mutmut 3
    mutates it (its generator, run in a scratch directory: it reads its configuration there)."""
    import ast
    import difflib

    module = path.removesuffix(".py").replace("/", ".")
    here = Path.cwd()
    with tempfile.TemporaryDirectory(prefix="digloop-mutants-") as scratch:
        (Path(scratch) / "pyproject.toml").write_text('[tool.mutmut]\nsource_paths = ["controller"]\n', encoding="utf-8")
        os.chdir(scratch)
        try:
            from mutmut.mutation.file_mutation import mutate_file_contents

            mutated = mutate_file_contents(path, code)
        finally:
            os.chdir(here)
    lines = mutated.code.splitlines()
    body = {n.name: lines[n.lineno:n.end_lineno] for n in ast.walk(ast.parse(mutated.code))
            if isinstance(n, ast.FunctionDef) and "__mutmut_" in n.name}
    out = {}
    for name in mutated.mutant_names:
        short = name.rpartition(".")[2]
        orig = body[short.rpartition("__mutmut_")[0] + "__mutmut_orig"]
        changed = difflib.unified_diff(orig, body[short], lineterm="", n=0)
        out[f"{module}.{short}"] = tuple(c for c in changed if c[:1] in "+-" and not c.startswith(("+++", "---")))
    return out


def renumber(rev: str, modules: list[str], equivalent: dict[str, str]) -> int:
    """Rename the listed equivalents of ``modules`` from revision ``rev``'s mutant numbering to
    the working tree's: each keeps the mutant with its diff (the k-th of identical diffs in
    its function stays the k-th). Rewrites the equivalents file (atomically) and prints every
    rename, and the entries it cannot place (their mutant changed or gone: read them again)."""
    from envelope.store import atomic_write

    renames: dict[str, str] = {}
    for mod in modules:
        path = MODULES[mod][0]
        try:
            old_code = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:{path}"], capture_output=True,
                                      text=True, check=True).stdout
        except subprocess.CalledProcessError as e:
            raise SystemExit(f"--renumber {rev}: {path}: {e.stderr.strip()}") from None
        old, new = mutant_diffs(old_code, path), mutant_diffs((ROOT / path).read_text(encoding="utf-8"), path)
        for name in (n for n in equivalent if n in old):
            key = (name.rpartition("__mutmut_")[0], old[name])
            same_old = [n for n in old if (n.rpartition("__mutmut_")[0], old[n]) == key]
            same_new = [n for n in new if (n.rpartition("__mutmut_")[0], new[n]) == key]
            if len(same_new) != len(same_old):
                print(f"cannot place {name}: its change is not in the working tree as it was at {rev}: {old[name]}")
            elif same_new[same_old.index(name)] != name:
                renames[name] = same_new[same_old.index(name)]
    for a, b in renames.items():
        print(f"{a} -> {b}")
    text = EQUIVALENT_FILE.read_text(encoding="utf-8")
    for a, b in renames.items():  # through placeholders: a rename may take a name another gives up
        text = text.replace(f'"{a}" =', f'"\0{b}" =')
    text = text.replace('"\0', '"')
    atomic_write(EQUIVALENT_FILE, lambda f: f.write(text.encode("utf-8")))
    print(f"{len(renames)} entries renamed in {EQUIVALENT_FILE}")
    return 0


def report(table: dict, status: dict[str, str], diff: dict[str, str], modules: list[str], equivalent: dict[str, str],
           jobs: int, bench_s: float, survivors_file: Path | None) -> None:
    """Print the table, the survivors and equivalents, and the JSON line (last)."""

    # -- the table
    head = f"{'module':<10}" + "".join(f"{c:>12}" for c in _COLUMNS) + f"{'score':>8}"
    rows = [head, "-" * len(head)]
    for mod, t in table.items():
        r = t["row"]
        score = f"{r['score']:.3f}" if r["score"] is not None else "—"
        rows.append(f"{mod:<10}" + "".join(f"{r[c]:>12}" for c in _COLUMNS) + f"{score:>8}")
    print("\n" + "\n".join(rows))

    # -- survivors, equivalents, stale entries (warnings on stdout: the JSON line stays last)
    lines_out = ["\n".join(rows) + "\n"]
    for mod, t in table.items():
        left = t["by"]["survived"] + t["by"]["no_tests"]
        print(f"\n{mod}: {len(left)} surviving mutant(s)")
        lines_out.append(f"# {mod}: {len(left)} surviving mutant(s)\n")
        for n in sorted(left, key=_natural):
            tag = " [no tests]" if n in t["by"]["no_tests"] else ""
            print(f"  {n}{tag}  {function_of(n)}: {one_line(diff[n])}")
            lines_out.append(f"## {n}{tag} ({function_of(n)})\n{diff[n]}\n")
        for n in t["by"]["timeout"] + t["by"]["not_checked"]:
            print(f"  ({status[n]}) {n}  {function_of(n)}")
    listed = {n for n in equivalent if any(n.startswith(MODULES[m][0][:-3].replace("/", ".") + ".") for m in modules)}
    measured = {n for t in table.values() for n in t["names"]}
    for n in sorted(listed - measured):
        print(f"warning: {EQUIVALENT_FILE.name} lists {n}, which is no longer a mutant of the measured code")
    for n in sorted(listed & measured):
        if _COLUMN.get(status[n]) == "killed":
            print(f"warning: {EQUIVALENT_FILE.name} lists {n}, but a test killed it: not equivalent")
    eq = [n for t in table.values() for n in t["by"]["equivalent"]]
    print(f"\nequivalent mutants ({len(eq)}, left out of the scores):")
    for n in sorted(eq, key=_natural):
        print(f"  {n}  {function_of(n)}: {one_line(diff[n])}\n      why: {equivalent[n]}")
    if survivors_file is not None:
        survivors_file.write_text("\n".join(lines_out), encoding="utf-8")
        print(f"survivors with diffs: {survivors_file}")

    total = sum(t["row"]["mutants"] for t in table.values())
    print(f"\nbench wall time {bench_s:.0f} s for {total} mutants ({bench_s / max(total, 1):.2f} s per mutant, {jobs} jobs)")
    out: dict[str, float | int | None] = {}
    for mod in MODULES:
        s = table[mod]["row"]["score"] if mod in table else None
        out[f"mutation_score_{mod}"] = round(s, 4) if s is not None else None
    out["mutants"] = total
    out["survivors"] = sum(t["row"]["survived"] + t["row"]["no_tests"] for t in table.values())
    out["bench_s"] = round(bench_s, 1)
    print(json.dumps(out))


if __name__ == "__main__":
    raise SystemExit(main())
