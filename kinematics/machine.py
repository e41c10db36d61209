"""Machine model: schema-1 TOML → frozen `Machine`, validated once at the boundary.

A machine is described by the pin coordinates of its front linkage in one reference pose
(``docs/machines.md``). Everything the algorithms need is derived here, once:

* D-H lengths ``a1..a3`` and the joint angles of the reference pose ``q_ref`` (Hemami eq. 4–7,
  with the D-H chain of ``docs/architecture.md``);
* body-local pin coordinates in the D-H frames (boom frame: origin boom joint, x towards the
  stick joint; stick frame: origin stick joint, x towards the bucket joint; bucket frame: origin
  bucket joint, x towards the tool point);
* the law-of-cosines constants of the boom and stick cylinders (Hemami eq. 11, 14) and the
  bucket four-bar (seed 000 eq. 15), with the assembly branch each uses in the reference pose;
* the joint ranges implied by the cylinder strokes.

Angles are represented in the interval of width 2π centred on the reference pose, so a joint
whose range crosses ±π is still one continuous interval.

Cylinder bodies (``bodies.boom_cylinder`` …) take only ``mass``: their centre of gravity is at
mid-length, as seed 000 eq. (13) assumes; the mass is that of one cylinder, multiplied by
``count``. The payload in the bucket is placed at the bucket's centre of gravity.

The optional ``[sensors]`` table describes the pressure transducers (one characteristic for
all six, cap and rod side; `PressureCalibration`): the controller converts volts with it, so it
is the machine's configuration, not part of a measurement::

    [sensors]
    full_scale = 40e6      # Pa at v_full; one number, or [boom, stick, bucket]
    v_zero = 0.5           # V at 0 Pa
    v_full = 4.5           # V at full scale
    v_wire_break = 0.2     # V; a reading below it is a broken wire
    v_short = 4.8          # V; a reading above it is a short

Absent keys take these values (a 400 bar, 0.5–4.5 V ratiometric transducer, Hemami et al.).

The optional ``[angle_sensors]`` table says the joints are sensed as link angles instead of
strokes (`AngleSensors`): inclinometers, or IMUs' pitch relative to gravity. All three joints
are then sensed so, the bucket joint's sensor on the body its table names::

    [angle_sensors.boom]
    offset_rad = 0.012     # the reading with the line boom joint → stick joint level, rad
    [angle_sensors.stick]
    offset_rad = -0.004    # … with stick joint → bucket joint level
    [angle_sensors.bucket]
    body = "rocker"        # bucket (bucket joint → tool point) | rocker (rocker pivot →
    offset_rad = 0.35      #   linkage pin) | link (linkage pin → link pin)
    [angle_sensors.house]  # optional: the house's pitch (its x axis); absent: the house level
    offset_rad = 0.0

Every table needs its ``offset_rad`` (0 included: an offset left out by mistake would be a
constant error on the joint), within ±π. The bucket joint's sensor must tell one bucket angle
from another over the whole stroke: its line's direction β(q3) must move one way, by at least
`MIN_BUCKET_SENSOR_RATE` per rad of bucket, and closing the four-bar from β must give q3 back.
On the shipped machines the link's angle turns back within the stroke, so a sensor there is
refused; the rocker (β′ ≥ 0.27) and the bucket itself (β′ = 1) are accepted.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from . import geometry
from .linkage import Linkage

#: Largest machine file `load_machine` reads, bytes (the shipped ones are ≈ 6 kB).
MAX_FILE_BYTES = 1024 * 1024
#: Largest magnitude of any number in a machine file (SI: no length, mass or pressure comes
#: near it); beyond it derived figures (a bore's square, a cap area × pressure) could overflow.
MAX_ABS_VALUE = 1e9
# Pin-to-pin length in the reference pose may differ from the stroke ends by this much.
REF_LENGTH_TOL_M = 1e-3
# Sampling of each stroke when checking that the linkage stays assembled and away from dead points.
_STROKE_SAMPLES = 401
# A triangle whose doubled area / (longest side)² is below this counts as collinear.
_COLLINEAR_TOL = 1e-6

PIN_NAMES = (
    "boom_joint",
    "boom_cyl_base",
    "boom_cyl_rod",
    "stick_cyl_base",
    "stick_joint",
    "stick_cyl_rod",
    "bucket_cyl_base",
    "rocker_pivot",
    "bucket_joint",
    "linkage_pin",
    "link_pin",
    "tool_point",
)
CYLINDER_NAMES = ("boom", "stick", "bucket")

# The 20-t reference machine's hydraulics (Caterpillar 320 technical specifications, the
# shipped default machine; docs/sources.md): two pumps of 214.5 L/min, and the
# total piston area of its cylinders, boom 2 × Ø120, stick Ø140, bucket Ø120 mm. The simulator's
# pumps and the controller's nominal valve flows scale from these by a machine's piston area.
REF_20T_PUMP_FLOW_M3_S = 2.0 * 214.5e-3 / 60.0
REF_20T_CAP_AREA_M2 = math.pi / 4.0 * (2 * 0.120**2 + 0.140**2 + 0.120**2)
_RIGID_BODIES = ("boom", "stick", "bucket")
_OPTIONAL_BODIES = ("rocker", "link")
_CYLINDER_BODIES = ("boom_cylinder", "stick_cylinder", "bucket_cylinder")


class MachineError(ValueError):
    """A machine description is invalid; the message names the field and the problem."""


class TextFileError(ValueError):
    """A text file that cannot be read as one (`read_text_file`); the message says why, without
    the path, for the caller's own error to name the file its way."""


def read_text_file(path: str | Path, max_bytes: int, what: str) -> str:
    """The UTF-8 text of ``path``, reading at most ``max_bytes`` + 1 bytes (so that an endless
    special file such as /dev/zero is refused too): the one bounded reader of the project's
    text files (machine, scenario and calibration files).

    Raises
    ------
    TextFileError
        ``cannot read: …`` (the OS's reason), ``more than N bytes: too large for a <what>``, or
        ``line L: not UTF-8 text (byte 0x.. at offset O)``.
    """
    try:
        with open(path, "rb") as f:
            raw = f.read(max_bytes + 1)
    except OSError as e:
        raise TextFileError(f"cannot read: {e.strerror or e}") from None
    if len(raw) > max_bytes:
        raise TextFileError(f"more than {max_bytes} bytes: too large for a {what}")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as e:
        line = raw.count(b"\n", 0, e.start) + 1
        raise TextFileError(f"line {line}: not UTF-8 text (byte 0x{raw[e.start]:02x} at offset {e.start})") from None


def read_toml_file(path: str | Path, max_bytes: int, what: str) -> dict:
    """The TOML table of ``path``, read by `read_text_file` (the machine and calibration files).

    Raises
    ------
    TextFileError
        As `read_text_file` does, or ``not valid TOML: …`` (tomllib's reason, with its line).
    """
    text = read_text_file(path, max_bytes, what)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise TextFileError(f"not valid TOML: {e}") from None


Vec = tuple[float, float]


@dataclass(frozen=True, slots=True)
class PressureCalibration:
    """Linear (ratiometric) pressure transducer: volts at the ADC input ↔ pascal.

    ``v_zero`` is the output at 0 Pa and ``v_full`` at ``full_scale_pa`` (0.5 V / 4.5 V on a
    5 V supply, Hemami et al.). Outputs below ``v_wire_break`` or above ``v_short`` cannot come
    from a healthy transducer: they mean a broken wire or a short (Bosch Rexroth PR4
    signal-range check).

    Parameters
    ----------
    full_scale_pa : float
        Pressure at ``v_full``, Pa (e.g. 40e6 for a 400 bar transducer).
    v_zero, v_full : float
        Output at 0 Pa and at full scale, V.
    v_wire_break, v_short : float
        Signal-range limits, V; a reading outside ``[v_wire_break, v_short]`` is a fault.

    Raises
    ------
    ValueError
        If a value is not a finite number, ``full_scale_pa <= 0``, or the voltages are not
        ordered ``v_wire_break < v_zero < v_full < v_short``. The message names the field.
    """

    full_scale_pa: float
    v_zero: float = 0.5
    v_full: float = 4.5
    v_wire_break: float = 0.2
    v_short: float = 4.8

    def __post_init__(self) -> None:
        for name in ("full_scale_pa", "v_zero", "v_full", "v_wire_break", "v_short"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{name}: must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"{name}: must be finite, got {value!r}")
        if self.full_scale_pa <= 0.0:
            raise ValueError(f"full_scale_pa: must be > 0, got {self.full_scale_pa!r}")
        if not self.v_wire_break < self.v_zero:
            raise ValueError(
                f"v_wire_break: must be < v_zero ({self.v_zero!r}), got {self.v_wire_break!r}"
            )
        if not self.v_zero < self.v_full:
            raise ValueError(f"v_full: must be > v_zero ({self.v_zero!r}), got {self.v_full!r}")
        if not self.v_full < self.v_short:
            raise ValueError(f"v_short: must be > v_full ({self.v_full!r}), got {self.v_short!r}")

    def to_pa(self, v: float) -> float:
        """Pressure for an output voltage, Pa (linear, not clipped; NaN stays NaN)."""
        # p = (v − v0) · p_fs / (v_fs − v0)
        return (v - self.v_zero) * self.full_scale_pa / (self.v_full - self.v_zero)

    def to_v(self, p_pa: float) -> float:
        """Output voltage for a pressure, V (linear, not clipped; NaN stays NaN)."""
        return self.v_zero + p_pa * (self.v_full - self.v_zero) / self.full_scale_pa

    def in_range(self, v: float) -> bool:
        """Whether ``v`` passes the signal-range check (False for NaN)."""
        return self.v_wire_break <= v <= self.v_short


#: The transducers of a machine file without a ``[sensors]`` table (400 bar, 0.5–4.5 V).
DEFAULT_CALIBRATION = PressureCalibration(40e6)
_DEFAULT_CALS = (DEFAULT_CALIBRATION, DEFAULT_CALIBRATION, DEFAULT_CALIBRATION)
_SENSOR_KEYS = ("full_scale", "v_zero", "v_full", "v_wire_break", "v_short")

#: The bodies the bucket joint's angle sensor may sit on (`AngleSensors.bucket_body`).
ANGLE_BODIES = ("bucket", "rocker", "link")
#: The smallest |dβ/dq3| a bucket joint's sensor may have anywhere in the stroke, β its line's
#: direction: below it the bucket angle magnifies the sensor's noise more than tenfold (a
#: 0.05° inclinometer noise becomes 0.5° of bucket, ≈ 13 mm at the 20-t machine's 1.5 m
#: bucket). The shipped machines' rockers keep above 0.27 (tests/test_link_angles.py).
MIN_BUCKET_SENSOR_RATE = 0.1
_ANGLE_TABLES = ("boom", "stick", "bucket", "house")


@dataclass(frozen=True, slots=True)
class AngleSensors:
    """Joints sensed as link angles instead of strokes (the machine file's ``[angle_sensors]``):
    inclinometers, or IMUs' pitch relative to gravity, one on the boom, one on the stick and
    one for the bucket joint on the body ``bucket_body`` (`ANGLE_BODIES`), and optionally one
    on the house.

    A sensor reads the pitch of a line of its body in the plane of the linkage (from the
    horizontal, counter-clockwise positive with x forward and y up, as every angle of the
    machine) plus its mounting offset: reading = pitch + offset. The lines are those the
    geometry already has: boom joint → stick joint (boom), stick joint → bucket joint (stick),
    bucket joint → tool point (bucket), rocker pivot → linkage pin (rocker), linkage pin →
    link pin (link), and the x axis of the machine file's frame (house). An offset is what the
    sensor reads with its line level, in radians (the machine file is SI).

    Attributes
    ----------
    bucket_body : str
        The body the bucket joint's sensor sits on: ``"bucket"``, ``"rocker"`` or ``"link"``.
    boom_offset_rad, stick_offset_rad, bucket_offset_rad : float
        Mounting offsets, rad.
    house_offset_rad : float or None
        The house sensor's offset, rad; None: no house sensor, the house taken as level.
    link_side : float
        Derived on load for a sensor on the link: the assembly branch of the four-bar closed
        from the link's direction (`kinematics.geometry.link_side_linkage`); 0.0 otherwise.
    """

    bucket_body: str
    boom_offset_rad: float
    stick_offset_rad: float
    bucket_offset_rad: float
    house_offset_rad: float | None = None
    link_side: float = 0.0


@dataclass(frozen=True, slots=True)
class Cylinder:
    """One hydraulic function: ``count`` identical cylinders acting in parallel."""

    name: str
    count: int
    bore_m: float
    rod_m: float
    length_min_m: float
    length_max_m: float
    mass_kg: float = 0.0  # one cylinder; CoG at mid-length

    @property
    def cap_area_m2(self) -> float:
        """Piston area of all ``count`` cylinders together, m²."""
        return self.count * math.pi / 4.0 * self.bore_m**2

    @property
    def rod_area_m2(self) -> float:
        """Rod-side annulus area of all ``count`` cylinders together, m²."""
        return self.count * math.pi / 4.0 * (self.bore_m**2 - self.rod_m**2)

    @property
    def stroke_m(self) -> float:
        return self.length_max_m - self.length_min_m


@dataclass(frozen=True, slots=True)
class Body:
    """A rigid body of the front linkage; ``cog`` is global, in the reference pose."""

    name: str
    mass_kg: float
    cog: Vec


@dataclass(frozen=True, slots=True)
class Pins:
    """Global pin coordinates [m] in the reference pose (names as in ``docs/machines.md``)."""

    boom_joint: Vec
    boom_cyl_base: Vec
    boom_cyl_rod: Vec
    stick_cyl_base: Vec
    stick_joint: Vec
    stick_cyl_rod: Vec
    bucket_cyl_base: Vec
    rocker_pivot: Vec
    bucket_joint: Vec
    linkage_pin: Vec
    link_pin: Vec
    tool_point: Vec


@dataclass(frozen=True, slots=True)
class MassModel:
    """Masses (kg) and centres of gravity in body frames, derived on load.

    Boom, stick and bucket CoGs are in their D-H frames; the rocker's in a frame at the rocker
    pivot with x towards the linkage pin; the link's at the linkage pin with x towards the link
    pin. Cylinder masses are totals over ``count``, CoG at mid-length (seed 000 eq. 13).
    """

    boom_kg: float
    boom_x: float
    boom_y: float
    stick_kg: float
    stick_x: float
    stick_y: float
    bucket_kg: float
    bucket_x: float
    bucket_y: float
    rocker_kg: float
    rocker_x: float
    rocker_y: float
    link_kg: float
    link_x: float
    link_y: float
    boom_cyl_kg: float
    stick_cyl_kg: float
    bucket_cyl_kg: float
    #: rotational inertia of boom, stick and bucket (empty) about their CoGs, kg·m², where it is
    #: known better than the slender-body model of `kinematics.dynamics` (m ℓ²/12, the default:
    #: None): a calibration's identified inertia (`controller.calibration`). Not read from a machine file.
    inertia_kgm2: tuple[float, float, float] | None = None


@dataclass(frozen=True, slots=True)
class Machine:
    """A backhoe front linkage, its cylinders, masses and hydraulic limits (SI).

    Arrays indexed by joint or cylinder are ordered boom, stick, bucket.
    """

    name: str
    source: str
    origin: str
    ground_y_m: float
    slew_axis_x_m: float
    pins: Pins
    cylinders: tuple[Cylinder, Cylinder, Cylinder]
    bodies: tuple[Body, ...]  # boom, stick, bucket, then rocker/link if given
    bucket_width_m: float
    bucket_capacity_m3: float
    working_pressure_pa: float
    holding_pressure_pa: float
    linkage: Linkage
    mass: MassModel
    q_ref: tuple[float, float, float]
    q_min: tuple[float, float, float]
    q_max: tuple[float, float, float]
    #: pressure transducers of the cap and rod sides, boom, stick, bucket (``[sensors]``)
    cap_cal: tuple[PressureCalibration, PressureCalibration, PressureCalibration] = _DEFAULT_CALS
    rod_cal: tuple[PressureCalibration, PressureCalibration, PressureCalibration] = _DEFAULT_CALS
    #: the joints' angle sensors (``[angle_sensors]``); None: the joints are sensed by strokes
    angle_sensors: AngleSensors | None = None

    @property
    def a(self) -> tuple[float, float, float]:
        """D-H lengths (a1, a2, a3), m (Hemami eq. 4)."""
        lk = self.linkage
        return (lk.a1, lk.a2, lk.a3)

    def body(self, name: str) -> Body | None:
        for b in self.bodies:
            if b.name == name:
                return b
        return None


# ---------------------------------------------------------------------------------------------
# Small geometry helpers (pure float math)


def _sub(p: Vec, q: Vec) -> Vec:
    return (p[0] - q[0], p[1] - q[1])


def _norm(v: Vec) -> float:
    return math.hypot(v[0], v[1])


def _angle(v: Vec) -> float:
    return math.atan2(v[1], v[0])


def _cross(u: Vec, v: Vec) -> float:
    return u[0] * v[1] - u[1] * v[0]


def _to_local(p: Vec, origin: Vec, theta: float) -> Vec:
    """Coordinates of global point p in a frame at ``origin`` rotated by ``theta``."""
    dx, dy = p[0] - origin[0], p[1] - origin[1]
    c, s = math.cos(theta), math.sin(theta)
    return (c * dx + s * dy, -s * dx + c * dy)


def _sign(v: float) -> float:
    return 1.0 if v >= 0.0 else -1.0


# ---------------------------------------------------------------------------------------------
# Loading and validation


def _err(src: str, field: str, problem: str) -> MachineError:
    return MachineError(f"{src}: {field}: {problem}")


def _check_keys(src: str, where: str, table: dict, allowed: tuple[str, ...], required: tuple[str, ...]) -> None:
    prefix = f"{where}." if where else ""
    for k in table:
        if k not in allowed:
            raise _err(src, f"{prefix}{k}", f"unknown key (allowed: {', '.join(allowed)})")
    for k in required:
        if k not in table:
            raise _err(src, f"{prefix}{k}", "missing")


def _number(src: str, field: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _err(src, field, f"expected a number, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise _err(src, field, f"must be finite, got {v!r}")
    if abs(v) > MAX_ABS_VALUE:
        raise _err(src, field, f"must be within ±{MAX_ABS_VALUE:g} (SI units), got {v!r}")
    return v


def _point(src: str, field: str, v: Any) -> Vec:
    if not isinstance(v, list) or len(v) != 2:
        raise _err(src, field, f"expected [x, y], got {v!r}")
    return (_number(src, field + "[0]", v[0]), _number(src, field + "[1]", v[1]))


def _text(src: str, field: str, v: Any) -> str:
    if not isinstance(v, str):
        raise _err(src, field, f"expected a string, got {v!r}")
    return v


def _collinear(p: Vec, q: Vec, r: Vec) -> bool:
    area2 = abs(_cross(_sub(q, p), _sub(r, p)))
    scale = max(_norm(_sub(q, p)), _norm(_sub(r, p)), _norm(_sub(r, q)))
    return scale == 0.0 or area2 / scale**2 < _COLLINEAR_TOL


def machine_from_dict(data: dict, src: str = "<machine>") -> Machine:
    """Build and validate a `Machine` from a parsed schema-1 mapping.

    Raises
    ------
    MachineError
        Naming ``src`` and the dotted field at fault.
    """
    _check_keys(
        src,
        "",
        data,
        ("schema", "name", "source", "origin", "ground_y", "slew_axis_x", "pins", "cylinders", "bodies", "bucket", "hydraulics",
         "sensors", "angle_sensors"),
        ("schema", "name", "pins", "cylinders", "bodies", "bucket", "hydraulics"),
    )
    if data["schema"] != 1 or isinstance(data["schema"], bool):
        raise _err(src, "schema", f"only schema 1 is supported, got {data['schema']!r}")
    name = _text(src, "name", data["name"])
    source = _text(src, "source", data.get("source", ""))
    origin = _text(src, "origin", data.get("origin", ""))
    ground_y = _number(src, "ground_y", data.get("ground_y", 0.0))
    slew_x = _number(src, "slew_axis_x", data.get("slew_axis_x", 0.0))

    for sect in ("pins", "cylinders", "bodies", "bucket", "hydraulics"):
        if not isinstance(data[sect], dict):
            raise _err(src, sect, "expected a table")

    pins = _read_pins(src, data["pins"])
    cyl_t = data["cylinders"]
    _check_keys(src, "cylinders", cyl_t, CYLINDER_NAMES, CYLINDER_NAMES)
    bodies_t = data["bodies"]
    _check_keys(src, "bodies", bodies_t, _RIGID_BODIES + _OPTIONAL_BODIES + _CYLINDER_BODIES, _RIGID_BODIES)
    cyls = [_read_cylinder(src, cname, cyl_t[cname], bodies_t) for cname in CYLINDER_NAMES]
    bodies = _read_bodies(src, bodies_t)
    width, capacity = _read_bucket(src, data["bucket"])
    p_work, p_hold = _read_hydraulics(src, data["hydraulics"])

    cals = _read_sensors(src, data.get("sensors", {}))
    linkage, q_ref = _derive_linkage(pins)
    _check_reference_strokes(src, linkage, q_ref, cyls)
    q_min, q_max = _joint_ranges(src, linkage, q_ref, cyls)
    mass = _derive_mass(pins, q_ref, bodies, cyls)
    angles = None if "angle_sensors" not in data else _read_angle_sensors(src, data["angle_sensors"], linkage, q_ref, q_min, q_max)

    return Machine(
        name=name,
        source=source,
        origin=origin,
        ground_y_m=ground_y,
        slew_axis_x_m=slew_x,
        pins=pins,
        cylinders=tuple(cyls),  # type: ignore[arg-type]
        bodies=tuple(bodies),
        bucket_width_m=width,
        bucket_capacity_m3=capacity,
        working_pressure_pa=p_work,
        holding_pressure_pa=p_hold,
        linkage=linkage,
        mass=mass,
        q_ref=q_ref,
        q_min=q_min,
        q_max=q_max,
        cap_cal=cals,
        rod_cal=cals,
        angle_sensors=angles,
    )


def _read_pins(src: str, pins_t: dict) -> Pins:
    """The ``[pins]`` table, each body's pins distinct and no drive at a dead point."""
    _check_keys(src, "pins", pins_t, PIN_NAMES, PIN_NAMES)
    pins = Pins(**{k: _point(src, f"pins.{k}", pins_t[k]) for k in PIN_NAMES})

    # Distinct pins within each body (a body whose pins coincide has no geometry).
    body_pins = {
        "chassis": ("boom_joint", "boom_cyl_base"),
        "boom": ("boom_joint", "boom_cyl_rod", "stick_cyl_base", "stick_joint"),
        "stick": ("stick_joint", "stick_cyl_rod", "bucket_cyl_base", "rocker_pivot", "bucket_joint"),
        "rocker": ("rocker_pivot", "linkage_pin"),
        "link": ("linkage_pin", "link_pin"),
        "bucket": ("bucket_joint", "link_pin", "tool_point"),
    }
    for body, names in body_pins.items():
        for i, a in enumerate(names):
            for b in names[i + 1 :]:
                if _norm(_sub(getattr(pins, a), getattr(pins, b))) < 1e-6:
                    raise _err(src, f"pins.{b}", f"coincides with pins.{a} (both on the {body})")
    # Triangles the geometry needs: a collinear one is a dead point of the drive it carries.
    triangles = (
        ("boom_joint", "boom_cyl_base", "boom_cyl_rod", "boom cylinder has no moment arm about the boom joint"),
        ("stick_joint", "stick_cyl_base", "stick_cyl_rod", "stick cylinder has no moment arm about the stick joint"),
        ("rocker_pivot", "linkage_pin", "link_pin", "rocker and link are aligned (four-bar dead point)"),
        ("bucket_cyl_base", "rocker_pivot", "linkage_pin", "bucket cylinder is aligned with the rocker (dead point)"),
        ("bucket_joint", "linkage_pin", "link_pin", "link is aligned with the bucket joint (dead point)"),
    )
    for a, b, c, why in triangles:
        if _collinear(getattr(pins, a), getattr(pins, b), getattr(pins, c)):
            raise _err(src, f"pins.{c}", f"collinear with pins.{a} and pins.{b}: {why}")
    return pins


def _read_cylinder(src: str, cname: str, t: Any, bodies_t: dict) -> Cylinder:
    """``[cylinders.NAME]`` with the mass of its ``[bodies.NAME_cylinder]`` (0 if absent)."""
    where = f"cylinders.{cname}"
    if not isinstance(t, dict):
        raise _err(src, where, "expected a table")
    _check_keys(src, where, t, ("count", "bore", "rod", "length_min", "length_max"), ("count", "bore", "rod", "length_min", "length_max"))
    count = t["count"]
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise _err(src, f"{where}.count", f"must be an integer ≥ 1, got {count!r}")
    bore = _number(src, f"{where}.bore", t["bore"])
    rod = _number(src, f"{where}.rod", t["rod"])
    lmin = _number(src, f"{where}.length_min", t["length_min"])
    lmax = _number(src, f"{where}.length_max", t["length_max"])
    if not bore > 0.0:
        raise _err(src, f"{where}.bore", f"must be > 0, got {bore}")
    if not 0.0 < rod < bore:
        raise _err(src, f"{where}.rod", f"must satisfy 0 < rod < bore ({bore}), got {rod}")
    if not lmin > 0.0:
        raise _err(src, f"{where}.length_min", f"must be > 0, got {lmin}")
    if not lmax > lmin:
        raise _err(src, f"{where}.length_max", f"must be > length_min ({lmin}), got {lmax}")
    mass = 0.0
    bt = bodies_t.get(f"{cname}_cylinder")
    if bt is not None:
        bwhere = f"bodies.{cname}_cylinder"
        if not isinstance(bt, dict):
            raise _err(src, bwhere, "expected a table")
        _check_keys(src, bwhere, bt, ("mass",), ("mass",))
        mass = _number(src, f"{bwhere}.mass", bt["mass"])
        if mass < 0.0:
            raise _err(src, f"{bwhere}.mass", f"must be ≥ 0, got {mass}")
    return Cylinder(cname, count, bore, rod, lmin, lmax, mass)


def _read_bodies(src: str, bodies_t: dict) -> list[Body]:
    """The rigid bodies of ``[bodies]`` (boom, stick, bucket; rocker and link if given)."""
    bodies = []
    for bname in _RIGID_BODIES + _OPTIONAL_BODIES:
        bt = bodies_t.get(bname)
        if bt is None:
            continue
        where = f"bodies.{bname}"
        if not isinstance(bt, dict):
            raise _err(src, where, "expected a table")
        _check_keys(src, where, bt, ("mass", "cog"), ("mass", "cog"))
        mass = _number(src, f"{where}.mass", bt["mass"])
        if mass < 0.0:
            raise _err(src, f"{where}.mass", f"must be ≥ 0, got {mass}")
        bodies.append(Body(bname, mass, _point(src, f"{where}.cog", bt["cog"])))
    return bodies


def _read_bucket(src: str, bt: dict) -> tuple[float, float]:
    """``[bucket]``: width (m) and heaped capacity (m³)."""
    _check_keys(src, "bucket", bt, ("width", "capacity"), ("width", "capacity"))
    width = _number(src, "bucket.width", bt["width"])
    capacity = _number(src, "bucket.capacity", bt["capacity"])
    if width <= 0.0:
        raise _err(src, "bucket.width", f"must be > 0, got {width}")
    if capacity <= 0.0:
        raise _err(src, "bucket.capacity", f"must be > 0, got {capacity}")
    return width, capacity


def _read_hydraulics(src: str, ht: dict) -> tuple[float, float]:
    """``[hydraulics]``: working and holding pressure, Pa."""
    _check_keys(src, "hydraulics", ht, ("working_pressure", "holding_pressure"), ("working_pressure", "holding_pressure"))
    p_work = _number(src, "hydraulics.working_pressure", ht["working_pressure"])
    p_hold = _number(src, "hydraulics.holding_pressure", ht["holding_pressure"])
    if p_work <= 0.0:
        raise _err(src, "hydraulics.working_pressure", f"must be > 0, got {p_work}")
    if p_hold <= 0.0:
        raise _err(src, "hydraulics.holding_pressure", f"must be > 0, got {p_hold}")
    return p_work, p_hold


def _check_reference_strokes(src: str, linkage: Linkage, q_ref, cyls: list[Cylinder]) -> None:
    """The reference pose must lie within the strokes (to `REF_LENGTH_TOL_M`)."""
    ref_len = geometry.ram_lengths_linkage(linkage, q_ref)
    for c, length in zip(cyls, ref_len):
        if not (c.length_min_m - REF_LENGTH_TOL_M <= length <= c.length_max_m + REF_LENGTH_TOL_M):
            raise _err(
                src,
                f"cylinders.{c.name}",
                f"pin-to-pin length in the reference pose is {length:.4f} m, outside "
                f"[length_min, length_max] = [{c.length_min_m}, {c.length_max_m}] (tolerance {REF_LENGTH_TOL_M} m)",
            )


def _read_sensors(src: str, st: Any) -> tuple[PressureCalibration, PressureCalibration, PressureCalibration]:
    """The ``[sensors]`` table → one calibration per cylinder (cap and rod alike)."""
    if not isinstance(st, dict):
        raise _err(src, "sensors", "expected a table")
    _check_keys(src, "sensors", st, _SENSOR_KEYS, ())
    if not st:
        return _DEFAULT_CALS
    d = DEFAULT_CALIBRATION
    volts = {k: _number(src, f"sensors.{k}", st.get(k, getattr(d, k))) for k in _SENSOR_KEYS[1:]}
    fs = st.get("full_scale", d.full_scale_pa)
    if isinstance(fs, list):
        if len(fs) != 3:
            raise _err(src, "sensors.full_scale", f"expected one number or 3 (boom, stick, bucket), got {len(fs)}")
        scales = tuple(_number(src, f"sensors.full_scale[{i}]", v) for i, v in enumerate(fs))
    else:
        scales = (_number(src, "sensors.full_scale", fs),) * 3
    out = []
    for i, p in enumerate(scales):
        try:
            out.append(PressureCalibration(p, **volts))
        except ValueError as e:
            field, _, why = str(e).partition(": ")
            key = "full_scale" + (f"[{i}]" if isinstance(fs, list) else "") if field == "full_scale_pa" else field
            raise _err(src, f"sensors.{key}", why) from None
    return (out[0], out[1], out[2])


def _read_angle_sensors(src: str, t: Any, lk: Linkage, q_ref, q_min, q_max) -> AngleSensors:
    """``[angle_sensors]``: a table per sensor (boom, stick, bucket; house optional), each with
    its ``offset_rad``, the bucket's with its ``body``; checked over the bucket's stroke."""
    if not isinstance(t, dict):
        raise _err(src, "angle_sensors", "expected a table")
    _check_keys(src, "angle_sensors", t, _ANGLE_TABLES, _ANGLE_TABLES[:3])
    offsets = {}
    for name in _ANGLE_TABLES:
        if name not in t:
            continue
        where = f"angle_sensors.{name}"
        if not isinstance(t[name], dict):
            raise _err(src, where, "expected a table")
        keys = ("body", "offset_rad") if name == "bucket" else ("offset_rad",)
        _check_keys(src, where, t[name], keys, keys)
        v = _number(src, f"{where}.offset_rad", t[name]["offset_rad"])
        if not -math.pi <= v <= math.pi:
            raise _err(src, f"{where}.offset_rad", f"must be within ±π, got {v!r} (radians, not degrees)")
        offsets[name] = v
    body = t["bucket"]["body"]
    if not isinstance(body, str) or body not in ANGLE_BODIES:
        raise _err(src, "angle_sensors.bucket.body", f"must be one of {', '.join(ANGLE_BODIES)}, got {body!r}")
    side = geometry.link_side_linkage(lk, q_ref[2]) if body == "link" else 0.0
    s = AngleSensors(body, offsets["boom"], offsets["stick"], offsets["bucket"], offsets.get("house"), side)
    _check_bucket_sensor(src, lk, s, q_ref[2], q_min[2], q_max[2])
    return s


def _check_bucket_sensor(src: str, lk: Linkage, s: AngleSensors, q_ref: float, lo: float, hi: float) -> None:
    """The bucket joint's sensor must tell one bucket angle from another over the whole stroke:
    its line's direction β(q3) changes one way, by at least `MIN_BUCKET_SENSOR_RATE` per rad,
    and closing the four-bar from β gives q3 back (to 1e-6 rad, as `_joint_ranges`' branch)."""
    if s.bucket_body == "bucket":
        return  # β = q3
    rates, misses = [], []
    for k in range(_STROKE_SAMPLES):
        q3 = lo + (hi - lo) * k / (_STROKE_SAMPLES - 1)
        rates.append(geometry.fourbar_rates(lk, q3)[2 if s.bucket_body == "rocker" else 5])
        back = geometry.bucket_angle_from_direction_linkage(lk, s, geometry.body_direction_linkage(lk, s.bucket_body, q3), q_ref)
        if not abs(back - q3) <= 1e-6:
            misses.append(q3)
    if not (min(rates) >= MIN_BUCKET_SENSOR_RATE or max(rates) <= -MIN_BUCKET_SENSOR_RATE):
        turns = min(rates) < 0.0 < max(rates)
        raise _err(src, "angle_sensors.bucket.body", (
            f"the {s.bucket_body}'s angle turns back within the bucket's stroke" if turns else
            f"the {s.bucket_body}'s angle moves less than {MIN_BUCKET_SENSOR_RATE} rad per rad of bucket somewhere in the stroke")
            + f" (dβ/dq3 from {min(rates):.3f} to {max(rates):.3f}): it cannot sense the bucket; put it on "
            + " or ".join(b for b in ANGLE_BODIES if b != s.bucket_body))
    if misses:
        raise _err(src, "angle_sensors.bucket.body", f"closing the four-bar from the {s.bucket_body}'s angle does not "
                   f"give the bucket angle back at q3 = {misses[0]:.4f} rad")


def _tri(fixed: Vec, moving: Vec, q: float) -> tuple[float, float, float, float]:
    """Law-of-cosines constants for a cylinder between a point fixed to the previous frame and a
    point on the frame that joint angle ``q`` turns; both given relative to the joint, each in
    its own frame (the moving frame is rotated by q relative to the fixed one)."""
    rf, rm = _norm(fixed), _norm(moving)
    # angle between them at the joint = (q + angle(moving)) − angle(fixed)
    off = math.atan2(moving[1], moving[0]) - math.atan2(fixed[1], fixed[0])
    return rf, rm, off, _sign(math.sin(q + off))


def _derive_linkage(p: Pins) -> tuple[Linkage, tuple[float, float, float]]:
    O, D, H, T = p.boom_joint, p.stick_joint, p.bucket_joint, p.tool_point
    a1, a2, a3 = _norm(_sub(D, O)), _norm(_sub(H, D)), _norm(_sub(T, H))
    th1 = math.atan2(D[1] - O[1], D[0] - O[0])
    th2 = math.atan2(H[1] - D[1], H[0] - D[0])
    th3 = math.atan2(T[1] - H[1], T[0] - H[0])
    # D-H joint angles of the reference pose (docs/architecture.md; Hemami eq. 5–7)
    q1 = th1
    q2 = math.remainder(th2 - th1, 2.0 * math.pi)
    q3 = math.remainder(th3 - th2, 2.0 * math.pi)

    # boom cylinder: A on the chassis (global frame = frame 0), B on the boom (frame 1)
    B = _to_local(p.boom_cyl_rod, O, th1)
    b = _tri(_sub(p.boom_cyl_base, O), B, q1)
    # stick cylinder: C on the boom (frame 1), E on the stick (frame 2); both relative to D
    C = _to_local(p.stick_cyl_base, O, th1)
    E = _to_local(p.stick_cyl_rod, D, th2)
    s = _tri((C[0] - a1, C[1]), E, q2)
    # bucket four-bar in the stick frame (seed 000 eq. 15; Hemami fig. 4)
    F = _to_local(p.bucket_cyl_base, D, th2)
    G = _to_local(p.rocker_pivot, D, th2)
    K = _to_local(p.linkage_pin, D, th2)
    N = _to_local(p.link_pin, D, th2)
    Hs = (a2, 0.0)
    N_b = _to_local(p.link_pin, H, th3)
    lk = Linkage(
        x0=O[0], y0=O[1], a1=a1, a2=a2, a3=a3,
        ax=p.boom_cyl_base[0], ay=p.boom_cyl_base[1], bx=B[0], by=B[1],
        b_rf=b[0], b_rm=b[1], b_off=b[2], b_sgn=b[3],
        cx=C[0], cy=C[1], ex=E[0], ey=E[1],
        s_rf=s[0], s_rm=s[1], s_off=s[2], s_sgn=s[3],
        fx=F[0], fy=F[1], gx=G[0], gy=G[1],
        rocker_m=_norm(_sub(K, G)), link_m=_norm(_sub(N, K)),
        n_r=_norm(N_b), n_ang=math.atan2(N_b[1], N_b[0]),
        br_k=_sign(_cross(_sub(N, G), _sub(K, G))),
        br_f=_sign(_cross(_sub(G, F), _sub(K, F))),
        br_n=_sign(_cross(_sub(K, Hs), _sub(N, Hs))),
    )
    return lk, (q1, q2, q3)


def with_mass_model(m: Machine, mass: MassModel) -> Machine:
    """Machine ``m`` with its mass model replaced by ``mass``, and the boom, stick and bucket
    entries of ``bodies`` (mass, global CoG in the reference pose) made to agree with it.

    For a machine whose masses were identified rather than read from its file
    (`controller.calibration`); geometry, cylinders and limits are ``m``'s.
    """
    import dataclasses

    p, q = m.pins, m.q_ref
    th1 = q[0]
    th2 = th1 + q[1]
    th3 = th2 + q[2]
    frames = {"boom": (p.boom_joint, th1), "stick": (p.stick_joint, th2), "bucket": (p.bucket_joint, th3)}
    bodies = {b.name: b for b in m.bodies}
    for name, (origin, th) in frames.items():
        x, y = getattr(mass, f"{name}_x"), getattr(mass, f"{name}_y")
        c, s = math.cos(th), math.sin(th)
        bodies[name] = Body(name, getattr(mass, f"{name}_kg"), (origin[0] + c * x - s * y, origin[1] + s * x + c * y))
    order = _RIGID_BODIES + _OPTIONAL_BODIES
    return dataclasses.replace(m, mass=mass, bodies=tuple(bodies[n] for n in order if n in bodies))


def _derive_mass(p: Pins, q_ref, bodies: list[Body], cyls: list[Cylinder]) -> MassModel:
    by_name = {b.name: b for b in bodies}
    th1 = q_ref[0]
    th2 = th1 + q_ref[1]
    th3 = th2 + q_ref[2]
    frames = {
        "boom": (p.boom_joint, th1),
        "stick": (p.stick_joint, th2),
        "bucket": (p.bucket_joint, th3),
        "rocker": (p.rocker_pivot, _angle(_sub(p.linkage_pin, p.rocker_pivot))),
        "link": (p.linkage_pin, _angle(_sub(p.link_pin, p.linkage_pin))),
    }
    vals: dict[str, float] = {}
    for name, (origin, th) in frames.items():
        b = by_name.get(name)
        mass, local = (0.0, (0.0, 0.0)) if b is None else (b.mass_kg, _to_local(b.cog, origin, th))
        vals[f"{name}_kg"], vals[f"{name}_x"], vals[f"{name}_y"] = mass, local[0], local[1]
    for c in cyls:
        vals[f"{c.name}_cyl_kg"] = c.count * c.mass_kg
    return MassModel(**vals)


def _joint_ranges(src: str, lk: Linkage, q_ref, cyls) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Joint ranges implied by the strokes; the whole stroke must keep the linkage assembled, on
    the reference branch and away from dead points (moment arm of one sign)."""
    from . import geometry

    lo, hi = [], []
    for i, c in enumerate(cyls):
        arms = []
        qs = []
        for k in range(_STROKE_SAMPLES):
            length = c.length_min_m + (c.length_max_m - c.length_min_m) * k / (_STROKE_SAMPLES - 1)
            q = geometry.joint_angle_linkage(lk, i, length, q_ref[i])
            if not math.isfinite(q):
                raise _err(
                    src,
                    f"cylinders.{c.name}",
                    f"the linkage cannot be assembled at length {length:.4f} m within the stroke "
                    f"[{c.length_min_m}, {c.length_max_m}]",
                )
            qs.append(q)
            arms.append(geometry.moment_arm_linkage(lk, i, q))
        if not (all(a > 0.0 for a in arms) or all(a < 0.0 for a in arms)):
            raise _err(src, f"cylinders.{c.name}", "the stroke passes a dead point (moment arm changes sign)")
        if any(abs(a) < 1e-4 for a in arms):
            raise _err(src, f"cylinders.{c.name}", "the stroke comes within 0.1 mm/rad of a dead point")
        # the reference pose must be on the same branch the inverse map uses
        if abs(geometry.joint_angle_linkage(lk, i, geometry.ram_length_linkage(lk, i, q_ref[i]), q_ref[i]) - q_ref[i]) > 1e-6:
            raise _err(src, f"cylinders.{c.name}", "the reference pose is not on a consistent assembly branch")
        if i == 1 and not (all(math.sin(q) > 0.0 for q in qs) or all(math.sin(q) < 0.0 for q in qs)):
            # Hemami appendix B has two elbow solutions; the stroke must keep to one of them
            raise _err(
                src,
                "cylinders.stick",
                "the stroke takes the stick line through the boom line (q2 = 0 or π): the elbow branch "
                "of the inverse kinematics would be ambiguous",
            )
        lo.append(min(qs[0], qs[-1]))
        hi.append(max(qs[0], qs[-1]))
    return tuple(lo), tuple(hi)


def load_machine(path: str | Path) -> Machine:
    """Read a schema-1 machine TOML file (``docs/machines.md``).

    Raises
    ------
    MachineError
        If the file cannot be read or parsed, is larger than `MAX_FILE_BYTES` (checked while
        reading, so an endless file is refused too), holds a number beyond ±`MAX_ABS_VALUE`, or
        breaks a schema rule (the message names the file and the field or line).
    """
    path = Path(path)
    try:
        data = read_toml_file(path, MAX_FILE_BYTES, "machine file")
    except TextFileError as e:
        raise MachineError(f"{path}: {e}") from None
    return machine_from_dict(data, str(path))


def shipped_machine_names() -> tuple[str, ...]:
    files = resources.files("kinematics").joinpath("machines")
    return tuple(sorted(f.name[:-5] for f in files.iterdir() if f.name.endswith(".toml")))


def shipped_machine(name: str) -> Machine:
    """One of the machines shipped as package data (``default``, ``mini``)."""
    if name not in shipped_machine_names():
        raise MachineError(f"no shipped machine {name!r} (shipped: {', '.join(shipped_machine_names())})")
    res = resources.files("kinematics").joinpath("machines", f"{name}.toml")
    with resources.as_file(res) as p:
        return load_machine(p)


def find_machine(name_or_path: str | Path | None) -> Machine:
    """A machine by what a user or a log names: None the default, a shipped machine's name
    (`shipped_machine_names`), or a machine file's path (`load_machine`).

    Raises
    ------
    MachineError
        If it is neither a shipped name nor a loadable file (the message names the file); a
        plain word (letters, digits, ``_``, ``-``) that is no file either is taken for a
        mistyped name, and the message lists the shipped machines.
    """
    if name_or_path is None:
        return default_machine()
    names = shipped_machine_names()
    if str(name_or_path) in names:
        return shipped_machine(str(name_or_path))
    if isinstance(name_or_path, str) and _PLAIN_NAME.fullmatch(name_or_path) and not Path(name_or_path).exists():
        raise MachineError(f"{name_or_path}: no shipped machine of that name (shipped: {', '.join(names)}), "
                           "and no such machine file")
    return load_machine(name_or_path)


# what `find_machine` reads as a machine's name rather than a path (as sim.scenario's names)
_PLAIN_NAME = re.compile(r"[A-Za-z0-9_\-]+")


_DEFAULT: Machine | None = None


def default_machine() -> Machine:
    """The embedded default: a 20-t class backhoe (see ``machines/default.toml``)."""
    global _DEFAULT  # a cache of an immutable value, not state
    if _DEFAULT is None:
        _DEFAULT = shipped_machine("default")
    return _DEFAULT
