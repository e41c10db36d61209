"""The servo design of a machine at a control period, kept between runs.

`controller.servo.design_servo` is the slowest part of a dig's set-up: python-control and its
import (≈ 0.5 s of matplotlib) for gains that depend only on the machine's cylinders and the
period. `servo_gains` keeps each design in one JSON file in the user's cache folder
(``$XDG_CACHE_HOME/digloop/servo-designs.json``, else ``~/.cache/digloop/``) and returns the
stored gains when nothing they depend on has changed, bit-identical to a fresh design.

The key is a SHA-256 over everything the design is a function of: the three
`controller.servo.CylinderModel` (so a machine whose cylinders change misses, one whose
link masses change does not need to), the period, the design's settings, the source of
`controller.servo` and the versions of python-control, numpy and scipy. Floats are stored as
``float.hex`` (exact, and ±inf where a margin is unbounded). The file is JSON, never pickle;
it is written atomically (`envelope.store.atomic_write`), holds at most `MAX_ENTRIES`
designs (the oldest go first) and is read only up to `MAX_FILE_BYTES`. A cache that cannot be
read (missing, corrupt, of another format, an entry of the wrong shape) is a miss, and one
that cannot be written is left as it is: the cache never fails a run.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from pathlib import Path

import kinematics as K
from controller import servo
from controller.servo import LoopGains, ServoGains

FORMAT = "digloop-servo-designs"
VERSION = 1
FILE_NAME = "servo-designs.json"
#: designs kept (a machine at a period each); the oldest go first
MAX_ENTRIES = 64
#: the largest cache file read, bytes (64 designs take ≈ 60 kB)
MAX_FILE_BYTES = 1 << 20

_FIELDS = tuple(f.name for f in dataclasses.fields(LoopGains))


def cache_file() -> Path:
    """``$XDG_CACHE_HOME/digloop/servo-designs.json`` (``~/.cache`` when unset or relative)."""
    base = os.environ.get("XDG_CACHE_HOME", "")
    root = Path(base) if base and os.path.isabs(base) else Path.home() / ".cache"
    return root / "digloop" / FILE_NAME


def _versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for dist in ("control", "numpy", "scipy"):
        try:
            out[dist] = version(dist)
        except PackageNotFoundError:
            out[dist] = "?"
    return out


def design_key(models, control_period_s: float, settings: dict | None = None) -> str:
    """The SHA-256 (hex) of everything `design_servo` (``models``, ``control_period_s``,
    ``settings``) depends on (module docstring)."""
    source = hashlib.sha256(Path(servo.__file__).read_bytes()).hexdigest()
    material = {
        "models": [{k: (v.hex() if isinstance(v, float) else v) for k, v in dataclasses.asdict(m).items()} for m in models],
        "control_period_s": float(control_period_s).hex(),
        "settings": {k: float(v).hex() for k, v in sorted((settings or {}).items())},
        "servo_source": source,
        "versions": _versions(),
    }
    return hashlib.sha256(json.dumps(material, sort_keys=True).encode()).hexdigest()


def _encode(gains: ServoGains) -> dict:
    def enc(v):
        return [x.hex() for x in v] if isinstance(v, tuple) else (v.hex() if isinstance(v, float) else v)

    return {"control_period_s": gains.control_period_s.hex(),
            "loops": [{f: enc(getattr(lg, f)) for f in _FIELDS} for lg in gains.loops]}


def _decode(entry: object) -> ServoGains:
    """The gains of a stored entry; ValueError, TypeError or KeyError for anything malformed."""
    def dec(f: str, v):
        if f == "name":
            if not isinstance(v, str):
                raise TypeError(f"{f}: not a string")
            return v
        if f in ("num", "den"):
            if not isinstance(v, list):
                raise TypeError(f"{f}: not a list")
            return tuple(float.fromhex(x) for x in v)
        return float.fromhex(v)

    loops = entry["loops"]  # type: ignore[index]
    if not isinstance(loops, list) or len(loops) != 3 or any(not isinstance(lg, dict) or set(lg) != set(_FIELDS) for lg in loops):
        raise ValueError("loops: three records of the LoopGains fields")
    gains = tuple(LoopGains(**{f: dec(f, lg[f]) for f in _FIELDS}) for lg in loops)
    return ServoGains(float.fromhex(entry["control_period_s"]), gains)  # type: ignore[index, arg-type]


def _read(path: Path) -> dict:
    """The stored designs by key; {} for a cache that is missing or not ours."""
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
        data = json.loads(raw) if len(raw) <= MAX_FILE_BYTES else None
    except (OSError, ValueError):
        return {}
    if not isinstance(data, dict) or data.get("format") != FORMAT or data.get("version") != VERSION:
        return {}
    designs = data.get("designs")
    return designs if isinstance(designs, dict) else {}


def _write(path: Path, designs: dict) -> None:
    from envelope.store import atomic_write

    keep = dict(list(designs.items())[-MAX_ENTRIES:])
    text = json.dumps({"format": FORMAT, "version": VERSION, "designs": keep}, indent=1, allow_nan=False) + "\n"
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, lambda f: f.write(text.encode("utf-8")))
    except OSError:
        pass  # a read-only home, a full disk: the next run designs again


def servo_gains(machine: K.Machine, control_period_s: float, path: str | Path | None = None) -> ServoGains:
    """`controller.servo.design_servo` of ``machine``'s cylinders (`controller.servo.cylinder_models`)
    at ``control_period_s``, from the cache at ``path`` (default `cache_file`) when it holds it,
    else designed and stored there.

    Raises
    ------
    ValueError
        As `design_servo` (a period ≤ 0, no loop that fits).
    """
    models = servo.cylinder_models(machine)
    path = cache_file() if path is None else Path(path)
    key = design_key(models, control_period_s)
    designs = _read(path)
    if key in designs:
        try:
            gains = _decode(designs[key])
        except (ValueError, TypeError, KeyError, AttributeError):
            gains = None  # a damaged entry: design again and replace it
        if gains is not None and gains.control_period_s == control_period_s:
            return gains
    gains = servo.design_servo(models, control_period_s)
    designs.pop(key, None)
    designs[key] = _encode(gains)
    _write(path, designs)
    return gains


def controller_config(machine: K.Machine, control_period_s: float, **build):
    """`controller.loop.ControllerConfig.build` (``machine``, ``control_period_s``, ``**build``)
    with the servo design of `servo_gains`: what digloop's digs, campaigns and envelope
    learning run."""
    from controller.loop import ControllerConfig

    return ControllerConfig.build(machine, control_period_s, servo=servo_gains(machine, control_period_s), **build)


__all__ = ["FILE_NAME", "FORMAT", "MAX_ENTRIES", "MAX_FILE_BYTES", "VERSION", "cache_file", "controller_config",
           "design_key", "servo_gains"]
