"""Documented parameters agree with signatures (after python-control's ``docstrings_test.py``).

Every public function, method and class of ``kinematics``, ``controller``, ``sim`` and
``digloop`` whose numpydoc docstring has a "Parameters" section must document exactly the
parameters of its signature: no stale name that the signature no longer has, no parameter left
out. ``self``/``cls`` are not documented; ``*args``/``**kwargs`` may be written with or without
their stars. Callables without a Parameters section are not checked (the test does not demand
docstrings), but the number checked must stay above an honest floor so the test cannot pass
vacuously.

What is checked:

* a function: its signature against its docstring;
* a class that is not a dataclass/NamedTuple: ``__init__`` against its own docstring, or against
  the class docstring when ``__init__`` has no Parameters section (numpydoc's convention); its
  public methods, classmethods and staticmethods defined on the class itself;
* a frozen dataclass whose class docstring has a Parameters section: its ``init=True`` fields
  against that section (plus its own public methods, as above).

Only the module's ``__all__`` is walked (or, without ``__all__``, the public names the module
itself defines); an object re-exported by a package is checked once, under its defining module.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import inspect
import pkgutil
import re
from typing import Callable, NamedTuple

PACKAGES = ("kinematics", "controller", "envelope", "sim", "runlog", "canbus", "digloop", "viz")

# The number of callables with a Parameters section found when this test was written was 44;
# the floor leaves room for a few to be merged away, not for the walk to break silently.
MIN_CHECKED = 40

# ---------------------------------------------------------------------------------------------
# Docstring parsing

_UNDERLINE = re.compile(r"^\s*(-{3,}|={3,})\s*$")
_NAME = r"\*{0,2}[A-Za-z_]\w*"
_PARAM_LINE = re.compile(rf"^(?P<names>{_NAME}(?:\s*,\s*{_NAME})*)\s*(?::.*)?$")


def _indent(line: str) -> int:
    return len(line) - len(line.lstrip())


def parse_parameters(doc: str | None) -> list[str] | None:
    """Names documented in the "Parameters" section of a numpydoc docstring.

    Returns None when there is no such section. Names keep their stars (``*args``,
    ``**kw``). A line at the section's indentation that is not ``name``, ``name : type`` or
    ``a, b : type`` is returned as ``"?<line>"`` so the caller reports it instead of skipping it.
    """
    if not doc:
        return None
    lines = inspect.cleandoc(doc).splitlines()
    start = None
    for i in range(len(lines) - 1):
        if lines[i].strip() == "Parameters" and _UNDERLINE.match(lines[i + 1]):
            start = i
            break
    if start is None:
        return None
    level = _indent(lines[start])
    names: list[str] = []
    i = start + 2
    while i < len(lines):
        line = lines[i]
        if not line.strip():
            i += 1
            continue
        if _indent(line) < level:
            break
        if _indent(line) == level:
            if i + 1 < len(lines) and _UNDERLINE.match(lines[i + 1]):
                break  # the next heading (Returns, Raises, Notes, …)
            m = _PARAM_LINE.match(line.strip())
            if m:
                names.extend(n.strip() for n in m.group("names").split(","))
            else:
                names.append("?" + line.strip())
        i += 1
    return names


# ---------------------------------------------------------------------------------------------
# Checking one callable


class Mismatch(NamedTuple):
    qualname: str
    missing: tuple[str, ...]  # in the signature, not documented
    extra: tuple[str, ...]  # documented, not in the signature (or unparseable / duplicated)

    def __str__(self) -> str:
        parts = []
        if self.missing:
            parts.append("missing " + ", ".join(self.missing))
        if self.extra:
            parts.append("extra " + ", ".join(self.extra))
        return f"{self.qualname}: " + "; ".join(parts)


def compare(qualname: str, documented: list[str], params: dict[str, str]) -> Mismatch | None:
    """Compare documented names with ``params`` (name → "", "*" or "**" for its kind)."""
    seen: dict[str, str] = {}
    extra: list[str] = []
    for raw in documented:
        if raw.startswith("?"):
            extra.append(f"unparseable line {raw[1:]!r}")
            continue
        stars = raw[: len(raw) - len(raw.lstrip("*"))]
        name = raw.lstrip("*")
        if name in seen:
            extra.append(f"{raw} (documented twice)")
            continue
        seen[name] = stars
        if name not in params:
            extra.append(raw)
        elif stars and stars != params[name]:
            extra.append(f"{raw} (the signature has {params[name]}{name})")
    missing = tuple(f"{params[n]}{n}" for n in params if n not in seen)
    if missing or extra:
        return Mismatch(qualname, missing, tuple(extra))
    return None


_STARS = {inspect.Parameter.VAR_POSITIONAL: "*", inspect.Parameter.VAR_KEYWORD: "**"}


def signature_params(func: Callable, drop_first: bool = False) -> dict[str, str]:
    """Parameter name → stars of ``func``; ``drop_first`` drops an unbound ``self``/``cls``."""
    sig = inspect.signature(func)
    items = list(sig.parameters.values())
    if drop_first and items and items[0].name in ("self", "cls"):
        items = items[1:]
    return {p.name: _STARS.get(p.kind, "") for p in items}


def check_function(qualname: str, func: Callable, doc: str | None = None,
                   drop_first: bool = False) -> tuple[bool, Mismatch | None]:
    """(checked, mismatch) for ``func`` against ``doc`` (default: its own docstring)."""
    documented = parse_parameters(func.__doc__ if doc is None else doc)
    if documented is None:
        return False, None
    try:
        params = signature_params(func, drop_first)
    except (TypeError, ValueError):  # no introspectable signature
        return False, None
    return True, compare(qualname, documented, params)


def _is_namedtuple(cls: type) -> bool:
    return issubclass(cls, tuple) and hasattr(cls, "_fields")


def check_class(qualname: str, cls: type) -> list[tuple[bool, Mismatch | None]]:
    """Results for a class: fields or ``__init__``, then its own public methods."""
    results = []
    if dataclasses.is_dataclass(cls):
        documented = parse_parameters(cls.__doc__)
        if documented is not None and cls.__dataclass_params__.frozen:
            params = {f.name: "" for f in dataclasses.fields(cls) if f.init}
            results.append((True, compare(qualname, documented, params)))
    elif not _is_namedtuple(cls) and "__init__" in cls.__dict__:
        init = cls.__dict__["__init__"]
        doc = init.__doc__ if parse_parameters(init.__doc__) is not None else cls.__doc__
        results.append(check_function(f"{qualname}.__init__", init, doc, drop_first=True))
    for name, attr in cls.__dict__.items():
        if name.startswith("_"):
            continue
        if isinstance(attr, staticmethod):
            results.append(check_function(f"{qualname}.{name}", attr.__func__))
        elif isinstance(attr, classmethod):
            results.append(check_function(f"{qualname}.{name}", attr.__func__, drop_first=True))
        elif inspect.isfunction(attr):
            results.append(check_function(f"{qualname}.{name}", attr, drop_first=True))
    return results


# ---------------------------------------------------------------------------------------------
# Walking the public API


def _modules():
    for pkg_name in PACKAGES:
        pkg = importlib.import_module(pkg_name)
        yield pkg
        for info in pkgutil.walk_packages(pkg.__path__, pkg_name + "."):
            if info.name.rsplit(".", 1)[-1].startswith("_"):  # __main__ runs the CLI on import
                continue
            yield importlib.import_module(info.name)


def _public_objects():
    """(qualified name, object) of each public function/class, once each."""
    seen: set[int] = set()
    for mod in _modules():
        names = getattr(mod, "__all__", None)
        if names is None:
            names = [n for n, v in vars(mod).items()
                     if not n.startswith("_") and getattr(v, "__module__", None) == mod.__name__]
        for name in names:
            obj = getattr(mod, name)
            if not (inspect.isfunction(obj) or inspect.isclass(obj)):
                continue
            home = getattr(obj, "__module__", "") or ""
            if home.split(".")[0] not in PACKAGES or id(obj) in seen:
                continue
            seen.add(id(obj))
            yield f"{home}.{obj.__qualname__}", obj


@functools.cache
def collect() -> tuple[int, tuple[Mismatch, ...]]:
    """(number of callables checked, mismatches) over the public API (walked once per run)."""
    checked = 0
    mismatches: list[Mismatch] = []
    for qualname, obj in _public_objects():
        results = check_class(qualname, obj) if inspect.isclass(obj) else [check_function(qualname, obj)]
        for was_checked, mismatch in results:
            checked += was_checked
            if mismatch is not None:
                mismatches.append(mismatch)
    return checked, tuple(mismatches)


# ---------------------------------------------------------------------------------------------
# Tests


def test_documented_parameters_match_signatures():
    checked, mismatches = collect()
    print(f"{checked} callables with a Parameters section checked")
    assert checked >= MIN_CHECKED, f"only {checked} callables checked (< {MIN_CHECKED}): is the walk broken?"
    walked = {qualname.split(".")[0] for qualname, _ in _public_objects()}
    assert walked == set(PACKAGES), f"no public objects found in {set(PACKAGES) - walked}"
    assert not mismatches, (f"{len(mismatches)} docstring(s) disagree with their signature:\n  "
                            + "\n  ".join(str(m) for m in mismatches))


# --- the checker itself ----------------------------------------------------------------------


def _good(m, q: float, *args, scale: float = 1.0, **kw) -> float:
    """Correct.

    Parameters
    ----------
    m : Machine
        The machine.
    q : float
        Joint angle, rad.
    *args
        Extra positionals.
    scale : float, optional
        Gain, dimensionless.
    **kw
        Passed on.

    Returns
    -------
    float
    """


def _good_kw(x_m, y_m, **kw) -> None:
    """Correct, with several names on one line and ``kw`` without its stars.

    Parameters
    ----------
    x_m, y_m : float
        Position, m.
    kw
        Passed on.
    """


def _stale(m, q_new: float, flag: bool = False) -> None:
    """Documents a parameter that went, misses two.

    Parameters
    ----------
    m : Machine
    q_old : float
        Joint angle, rad.

    Notes
    -----
    flag : bool
        Not a parameter entry: it is in the Notes section.
    """


def _stars(a, **kw) -> None:
    """Wrong stars, a duplicate and a prose line at the entries' indentation.

    Parameters
    ----------
    *a : float
    a : float
    **kw
    This sentence is not an entry.
    """


class _Cls:
    """A class whose __init__ is documented in the class docstring.

    Parameters
    ----------
    gain : float
        Gain.
    """

    def __init__(self, gain: float, offset: float) -> None:
        pass

    @classmethod
    def make(cls, n: int) -> "_Cls":
        """Parameters
        ----------
        n : int
            Count.
        """

    @staticmethod
    def helper(x: float) -> float:
        """Static.

        Parameters
        ----------
        y : float
        """


@dataclasses.dataclass(frozen=True)
class _Frozen:
    """Fields.

    Parameters
    ----------
    a_m : float
        Length, m.
    c : float
        Stale.
    """

    a_m: float
    b_s: float
    cache: dict = dataclasses.field(default_factory=dict, init=False)


def test_parser_sections():
    assert parse_parameters(None) is None
    assert parse_parameters("No sections.\n\nReturns\n-------\nfloat\n") is None
    assert parse_parameters(_good_kw.__doc__) == ["x_m", "y_m", "kw"]
    assert parse_parameters(_stale.__doc__) == ["m", "q_old"]


def test_checker_accepts_correct():
    assert check_function("_good", _good) == (True, None)
    assert check_function("_good_kw", _good_kw) == (True, None)


def test_checker_flags_wrong():
    ok, mm = check_function("_stale", _stale)
    assert ok and set(mm.missing) == {"q_new", "flag"} and mm.extra == ("q_old",)
    ok, mm = check_function("_stars", _stars)
    assert ok and not mm.missing
    assert len(mm.extra) == 3 and "documented twice" in mm.extra[1] and "unparseable" in mm.extra[2]
    assert "(the signature has a)" in mm.extra[0]
    by_name = {m.qualname: m for _, m in check_class("_Cls", _Cls) if m is not None}
    assert by_name["_Cls.__init__"].missing == ("offset",)
    assert "_Cls.make" not in by_name  # a correct classmethod, cls dropped
    assert by_name["_Cls.helper"] == Mismatch("_Cls.helper", ("x",), ("y",))
    [(ok, mm)] = check_class("_Frozen", _Frozen)
    assert ok and mm == Mismatch("_Frozen", ("b_s",), ("c",))  # init=False field not demanded
