"""The records of a scenario: frozen dataclasses that validate themselves, field by field.

`Scenario` and its parts — `SoilSpec` (with `SoilOverrides`, `SoilVariability`, the zones
`SoilZoneSpec` and the scripted rocks `SoilRockSpec`), `TerrainSpec` and `Probe` — with the
constants that bound them. Each record checks its values when it is built and raises
ValueError whose message starts with the offending field (``x_m[0]: …``), whether it is built
in code or by the TOML reader `sim.scenario`, which prefixes the dotted key of the table it
came from (``soil.zones[1].x_m[0]: …``). The TOML schema, with what each key means, is the
`sim.scenario` docstring.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

from sim._checks import check_bounds as _check_bound
from sim._checks import real_number as _check_number
from sim.imu import check_imu_faults
from sim.mismatch import PlantMismatch
from sim.sensors import Fault, SensorSettings
from sim.soil import NOISE_TAU_MIN_S

SOIL_CLASS_NAMES = (
    "loose_sand",
    "dense_sand",
    "sandy_loam",
    "loam",
    "medium_clay",
    "stiff_clay",
    "gravel",
)
SHIPPED_MACHINES = ("default", "mini")
PROBE_KINDS = ("constant", "ramp", "step")
FLAT_TERRAIN_X_RANGE_M = (-2.0, 12.0)
DEFAULT_CELL_M = 0.025

#: Longest run a scenario may ask for, s (a dig takes 10–20 s; an hour of 1 ms steps is 3.6·10⁶).
MAX_DURATION_S = 3600.0
#: Most cells of the terrain's height profile (the shipped terrains have ≈ 560; 1 mm over 1 km).
MAX_TERRAIN_CELLS = 1_000_000
# Relative tolerance of "a whole multiple of step_s".
_MULTIPLE_RTOL = 1e-9


def _is_whole_multiple(a: float, b: float) -> bool:
    if not math.isfinite(a / b):  # 1e308 / 1e-300: no whole number of steps
        return False
    n = round(a / b)
    return n >= 1 and abs(a / b - n) <= _MULTIPLE_RTOL * n



@dataclass(frozen=True, slots=True)
class SoilOverrides:
    """Values that replace those of the soil class; None keeps the class value.

    Parameters
    ----------
    density_kg_m3 : float or None
        Bulk density, kg/m³; > 0.
    cohesion_pa : float or None
        Cohesion c, Pa; ≥ 0.
    friction_deg : float or None
        Internal friction angle φ, degrees; 0 ≤ φ < 90.
    metal_friction_deg : float or None
        Soil–metal friction angle δ, degrees; 0 ≤ δ < 90.
    adhesion_pa : float or None
        Adhesion c_a, Pa; ≥ 0.
    swell : float or None
        Swell factor (loose / bank volume); ≥ 1.
    """

    density_kg_m3: float | None = None
    cohesion_pa: float | None = None
    friction_deg: float | None = None
    metal_friction_deg: float | None = None
    adhesion_pa: float | None = None
    swell: float | None = None

    def __post_init__(self) -> None:
        bounds: dict[str, dict[str, float]] = {
            "density_kg_m3": {"gt": 0.0},
            "cohesion_pa": {"ge": 0.0},
            "friction_deg": {"ge": 0.0, "lt": 90.0},
            "metal_friction_deg": {"ge": 0.0, "lt": 90.0},
            "adhesion_pa": {"ge": 0.0},
            "swell": {"ge": 1.0},
        }
        for name, bound in bounds.items():
            value = getattr(self, name)
            if value is not None:
                x = _check_number(name, value)
                _check_bound(name, x, **bound)
                object.__setattr__(self, name, x)

    def items(self) -> tuple[tuple[str, float], ...]:
        """The overrides that are set, as ``(field name, value)`` pairs in field order."""
        return tuple((f.name, getattr(self, f.name)) for f in fields(self)
                     if getattr(self, f.name) is not None)


@dataclass(frozen=True, slots=True)
class SoilVariability:
    """Model calibration and stochastic layers of the soil model; None keeps its default.

    The names follow ``sim.soil.SoilParams`` (``rocks_per_m`` is its ``rock_density_per_m``);
    the defaults live there, not here.

    Parameters
    ----------
    calibration : float or None
        Multiplier on the whole modelled resistance, > 0.
    cohesion_cov : float or None
        Coefficient of variation of the per-run draw of cohesion (and adhesion), ≥ 0.
    tan_friction_cov : float or None
        Coefficient of variation of the per-run draw of tan φ, 0 ≤ COV < 1/3.
    spatial_cov : float or None
        Coefficient of variation of the spatially correlated strength multiplier, ≥ 0.
    spatial_correlation_m : float or None
        Its correlation length along x, m, > 0.
    noise_cov : float or None
        Coefficient of variation of the time-correlated shear-failure multiplier, ≥ 0.
    noise_tau_s : float or None
        Its correlation time, s, > 0.
    rocks_per_m : float or None
        Poisson rate of rocks along x, 1/m, ≥ 0.
    """

    calibration: float | None = None
    cohesion_cov: float | None = None
    tan_friction_cov: float | None = None
    spatial_cov: float | None = None
    spatial_correlation_m: float | None = None
    noise_cov: float | None = None
    noise_tau_s: float | None = None
    rocks_per_m: float | None = None

    def __post_init__(self) -> None:
        positive = ("calibration", "spatial_correlation_m", "noise_tau_s")
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None:
                continue
            x = _check_number(f.name, value)
            _check_bound(f.name, x, **({"gt": 0.0} if f.name in positive else {"ge": 0.0}))
            object.__setattr__(self, f.name, x)
        if self.noise_tau_s is not None and not self.noise_tau_s >= NOISE_TAU_MIN_S:
            raise ValueError(f"noise_tau_s: must be >= {NOISE_TAU_MIN_S} s (ten periods of the soil "
                             f"noise's grid), got {self.noise_tau_s!r}")
        if self.tan_friction_cov is not None and not self.tan_friction_cov < 1.0 / 3.0:
            raise ValueError(f"tan_friction_cov: must be < 1/3 (tan φ is clipped at 3σ), "
                             f"got {self.tan_friction_cov!r}")

    def items(self) -> tuple[tuple[str, float], ...]:
        """The settings that are set, as ``(field name, value)`` pairs in field order."""
        return tuple((f.name, getattr(self, f.name)) for f in fields(self)
                     if getattr(self, f.name) is not None)


def _check_interval(key: str, value: object, *, ge: float | None = None) -> tuple[float, float]:
    if isinstance(value, (str, bytes)) or not isinstance(value, (tuple, list)) or len(value) != 2:
        raise ValueError(f"{key}: expected [low, high], got {value!r}")
    lo = _check_number(f"{key}[0]", value[0])
    hi = _check_number(f"{key}[1]", value[1])
    if ge is not None and not lo >= ge:
        raise ValueError(f"{key}: {key}[0] must be ≥ {ge:g}, got {[lo, hi]!r}")
    if not lo < hi:
        raise ValueError(f"{key}: must be increasing ({key}[0] < {key}[1]), got {[lo, hi]!r}")
    return (lo, hi)


@dataclass(frozen=True, slots=True)
class SoilZoneSpec:
    """A box of different ground within the soil (TOML ``[[soil.zones]]``).

    A zone must name a class or set at least one override.

    Parameters
    ----------
    x_m : (float, float)
        Horizontal extent, m (machine frame), ``x_m[0] < x_m[1]``.
    depth_m : (float, float)
        Extent below the original (uncut) surface, m, ``0 ≤ depth_m[0] < depth_m[1]``.
    class_name : str or None
        One of `SOIL_CLASS_NAMES` (TOML key ``class``); None: the scenario's ``[soil]`` soil,
        its overrides included.
    overrides : SoilOverrides
        Values replacing those of the zone's soil (applied after the class).
    """

    x_m: tuple[float, float]
    depth_m: tuple[float, float]
    class_name: str | None = None
    overrides: SoilOverrides = SoilOverrides()

    def __post_init__(self) -> None:
        object.__setattr__(self, "x_m", _check_interval("x_m", self.x_m))
        object.__setattr__(self, "depth_m", _check_interval("depth_m", self.depth_m, ge=0.0))
        if self.class_name is not None and self.class_name not in SOIL_CLASS_NAMES:
            raise ValueError(f"class: must be one of {', '.join(SOIL_CLASS_NAMES)}, "
                             f"got {self.class_name!r}")
        if not isinstance(self.overrides, SoilOverrides):
            raise ValueError(f"overrides: must be a SoilOverrides, got {self.overrides!r}")
        if self.class_name is None and not self.overrides.items():
            raise ValueError("class: a zone needs a class or at least one soil override")


@dataclass(frozen=True, slots=True)
class SoilRockSpec:
    """A scripted rock (TOML ``[[soil.rocks]]``), added to the seeded Poisson rocks.

    Parameters
    ----------
    x_m : float
        Centre, m (machine frame).
    depth_m : float
        Depth of the centre below the original surface, m, ≥ 0.
    radius_m : float
        Radius, m, > 0.
    break_force_n : float
        Contact force that dislodges it, N, > 0.
    """

    x_m: float
    depth_m: float
    radius_m: float
    break_force_n: float

    def __post_init__(self) -> None:
        bounds: dict[str, dict[str, float]] = {
            "x_m": {}, "depth_m": {"ge": 0.0}, "radius_m": {"gt": 0.0},
            "break_force_n": {"gt": 0.0},
        }
        for name, bound in bounds.items():
            x = _check_number(name, getattr(self, name))
            _check_bound(name, x, **bound)
            object.__setattr__(self, name, x)


@dataclass(frozen=True, slots=True)
class SoilSpec:
    """The soil of a scenario: a class of `SOIL_CLASS_NAMES`, overrides and variability.

    Parameters
    ----------
    class_name : str
        One of `SOIL_CLASS_NAMES` (TOML key ``class``).
    enabled : bool
        False: no soil resistance at all (probe experiments).
    overrides : SoilOverrides
        Values replacing the class values.
    variability : SoilVariability
        Stochastic settings.
    zones : tuple of SoilZoneSpec
        Boxes of different ground, in file order (later ones win where they overlap).
    rocks : tuple of SoilRockSpec
        Scripted rocks, added to the Poisson ones.
    """

    class_name: str
    enabled: bool = True
    overrides: SoilOverrides = SoilOverrides()
    variability: SoilVariability = SoilVariability()
    zones: tuple[SoilZoneSpec, ...] = ()
    rocks: tuple[SoilRockSpec, ...] = ()

    def __post_init__(self) -> None:
        if self.class_name not in SOIL_CLASS_NAMES:
            raise ValueError(f"class: must be one of {', '.join(SOIL_CLASS_NAMES)}, "
                             f"got {self.class_name!r}")
        if not isinstance(self.enabled, bool):
            raise ValueError(f"enabled: must be true or false, got {self.enabled!r}")
        object.__setattr__(self, "zones", tuple(self.zones))
        object.__setattr__(self, "rocks", tuple(self.rocks))
        for group, items, kind in (("zones", self.zones, SoilZoneSpec),
                                   ("rocks", self.rocks, SoilRockSpec)):
            for i, item in enumerate(items):
                if not isinstance(item, kind):
                    raise ValueError(f"{group}[{i}]: must be a {kind.__name__}, got {item!r}")


@dataclass(frozen=True, slots=True)
class TerrainSpec:
    """Initial ground profile: piecewise linear through ``points``, constant beyond the ends.

    Parameters
    ----------
    points : tuple of (x_m, y_m)
        At least two points, m, with x strictly increasing.
    cell_m : float
        Cell width of the height profile the simulator keeps, m; > 0, and at most
        `MAX_TERRAIN_CELLS` cells from the first point's x to the last's.
    """

    points: tuple[tuple[float, float], ...]
    cell_m: float = DEFAULT_CELL_M

    def __post_init__(self) -> None:
        pts = tuple(self.points)
        if len(pts) < 2:
            raise ValueError(f"points: need at least 2 points, got {len(pts)}")
        clean = []
        for i, p in enumerate(pts):
            if isinstance(p, (str, bytes)) or len(p) != 2:
                raise ValueError(f"points[{i}]: expected [x, y], got {p!r}")
            clean.append((_check_number(f"points[{i}][0]", p[0]),
                          _check_number(f"points[{i}][1]", p[1])))
        for i in range(1, len(clean)):
            if not clean[i][0] > clean[i - 1][0]:
                raise ValueError(f"points[{i}][0]: x must increase strictly, got "
                                 f"{clean[i][0]!r} after {clean[i - 1][0]!r}")
        object.__setattr__(self, "points", tuple(clean))
        cell = _check_number("cell_m", self.cell_m)
        _check_bound("cell_m", cell, gt=0.0)
        cells = (clean[-1][0] - clean[0][0]) / cell
        if not cells <= MAX_TERRAIN_CELLS:
            raise ValueError(f"cell_m: {cell!r} m over x = {clean[0][0]!r} … {clean[-1][0]!r} m is {cells:.3g} cells, "
                             f"more than the simulator keeps ({MAX_TERRAIN_CELLS})")
        object.__setattr__(self, "cell_m", cell)

    @classmethod
    def flat(cls, y_m: float, x_range_m: tuple[float, float] = FLAT_TERRAIN_X_RANGE_M,
             cell_m: float = DEFAULT_CELL_M) -> TerrainSpec:
        """Level ground at height ``y_m`` over ``x_range_m``."""
        return cls(((x_range_m[0], y_m), (x_range_m[1], y_m)), cell_m)

    def height_at(self, x_m: float) -> float:
        """Ground height at ``x_m``, m (linear between points, end values beyond)."""
        pts = self.points
        if x_m <= pts[0][0]:
            return pts[0][1]
        if x_m >= pts[-1][0]:
            return pts[-1][1]
        i = bisect.bisect_right([p[0] for p in pts], x_m)
        (x0, y0), (x1, y1) = pts[i - 1], pts[i]
        return y0 + (y1 - y0) * (x_m - x0) / (x1 - x0)


@dataclass(frozen=True, slots=True)
class Probe:
    """A scripted external wrench at the tool point, applied TO the bucket.

    Parameters
    ----------
    kind : str
        ``"constant"`` or ``"step"``: ``wrench`` over the window, 0 outside it (``step`` reads as
        a step at ``start_s``, held by default). ``"ramp"``: rises linearly from 0 over
        ``ramp_s``, then holds ``wrench`` to the end of the window.
    wrench : tuple of 3 float
        Fx, Fy (N) and Mz (N·m), global frame.
    start_s : float
        Start of the window, s; ≥ 0.
    duration_s : float
        Length of the window, s; > 0, ``math.inf`` allowed.
    ramp_s : float or None
        Rise time, s; ramp only (required there), 0 < ramp_s ≤ duration_s.
    """

    kind: str
    wrench: tuple[float, float, float]
    start_s: float = 0.0
    duration_s: float = math.inf
    ramp_s: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in PROBE_KINDS:
            raise ValueError(f"kind: must be one of {', '.join(PROBE_KINDS)}, got {self.kind!r}")
        w = self.wrench
        if isinstance(w, (str, bytes)) or len(w) != 3:
            raise ValueError(f"wrench: expected 3 values [Fx, Fy, Mz], got {w!r}")
        object.__setattr__(self, "wrench",
                           tuple(_check_number(f"wrench[{i}]", x) for i, x in enumerate(w)))
        start = _check_number("start_s", self.start_s)
        _check_bound("start_s", start, ge=0.0)
        object.__setattr__(self, "start_s", start)
        duration = _check_number("duration_s", self.duration_s, allow_inf=True)
        _check_bound("duration_s", duration, gt=0.0)
        object.__setattr__(self, "duration_s", duration)
        if self.kind == "ramp":
            if self.ramp_s is None:
                raise ValueError("ramp_s: required for kind 'ramp'")
            ramp = _check_number("ramp_s", self.ramp_s)
            _check_bound("ramp_s", ramp, gt=0.0)
            if ramp > duration:
                raise ValueError(f"ramp_s: must be ≤ duration_s ({duration!r}), got {ramp!r}")
            object.__setattr__(self, "ramp_s", ramp)
        elif self.ramp_s is not None:
            raise ValueError(f"ramp_s: only for kind 'ramp', not {self.kind!r}")

    @property
    def end_s(self) -> float:
        """End of the window, s (exclusive)."""
        return self.start_s + self.duration_s

    def wrench_at(self, t_s: float) -> tuple[float, float, float]:
        """Wrench ``(Fx, Fy, Mz)`` at time ``t_s`` (N, N, N·m); zeros outside the window."""
        if not self.start_s <= t_s < self.end_s:
            return (0.0, 0.0, 0.0)
        fx, fy, mz = self.wrench
        if self.kind == "ramp" and t_s < self.start_s + self.ramp_s:
            scale = (t_s - self.start_s) / self.ramp_s
            return (scale * fx, scale * fy, scale * mz)
        return (fx, fy, mz)


@dataclass(frozen=True, slots=True)
class Scenario:
    """One experiment, validated (see the module docstring for the TOML schema).

    Parameters
    ----------
    name, description : str
        Identification.
    machine : str or Path
        A shipped machine name of `SHIPPED_MACHINES`, or the absolute path of a machine TOML.
    seed : int
        Seed of the run, ≥ 0.
    duration_s, step_s, control_period_s : float
        Length of the run, plant step and controller period, s; ``control_period_s`` is a whole
        multiple of ``step_s``.
    soil : SoilSpec
    terrain : TerrainSpec
    sensors : SensorSettings
        Its ``sample_period_s`` is a whole multiple of ``step_s``, or ``step_s`` one of it.
    faults : tuple of Fault
        Each starting before ``duration_s``.
    probes : tuple of Probe
        Each starting before ``duration_s``.
    plant : PlantMismatch
        How the simulated machine differs from its machine file (``[plant]``; default none).
    source : Path or None
        File the scenario was loaded from (not compared).

    Raises
    ------
    ValueError
        On a cross-field inconsistency; the message starts with the dotted key.
    """

    name: str
    machine: str | Path
    seed: int
    duration_s: float
    soil: SoilSpec
    terrain: TerrainSpec
    description: str = ""
    step_s: float = 0.002
    control_period_s: float = 0.01
    sensors: SensorSettings = SensorSettings()
    faults: tuple[Fault, ...] = ()
    probes: tuple[Probe, ...] = ()
    plant: PlantMismatch = PlantMismatch()
    source: Path | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name: must be a non-empty string, got {self.name!r}")
        if isinstance(self.machine, str):
            if self.machine not in SHIPPED_MACHINES:
                raise ValueError(f"machine: must be one of {', '.join(SHIPPED_MACHINES)} "
                                 f"or an absolute path, got {self.machine!r}")
        elif not isinstance(self.machine, Path) or not self.machine.is_absolute():
            raise ValueError(f"machine: must be one of {', '.join(SHIPPED_MACHINES)} "
                             f"or an absolute path, got {self.machine!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed: must be an integer ≥ 0, got {self.seed!r}")
        for key in ("duration_s", "step_s", "control_period_s"):
            x = _check_number(key, getattr(self, key))
            _check_bound(key, x, gt=0.0)
            object.__setattr__(self, key, x)
        if self.duration_s > MAX_DURATION_S:
            raise ValueError(f"duration_s: at most {MAX_DURATION_S:g} s (a dig takes seconds), got {self.duration_s!r}")
        if self.step_s > self.duration_s:
            raise ValueError(f"step_s: must be ≤ duration_s ({self.duration_s!r}), "
                             f"got {self.step_s!r}")
        if not _is_whole_multiple(self.control_period_s, self.step_s):
            raise ValueError(f"control_period_s: must be a whole multiple of step_s "
                             f"({self.step_s!r}), got {self.control_period_s!r}")
        period = self.sensors.sample_period_s
        if not (_is_whole_multiple(period, self.step_s) or _is_whole_multiple(self.step_s, period)):
            raise ValueError(f"sensors.sample_period_s: must be a whole multiple of step_s "
                             f"({self.step_s!r}) or divide it, got {period!r}")
        imu = self.sensors.imu
        object.__setattr__(self, "faults", tuple(self.faults))
        check_imu_faults(imu, self.faults)
        object.__setattr__(self, "probes", tuple(self.probes))
        if not isinstance(self.plant, PlantMismatch):
            raise ValueError(f"plant: must be a PlantMismatch, got {self.plant!r}")
        for group, items in (("faults", self.faults), ("probes", self.probes)):
            for i, item in enumerate(items):
                if not item.start_s < self.duration_s:
                    raise ValueError(f"{group}[{i}].start_s: must be < duration_s "
                                     f"({self.duration_s!r}), got {item.start_s!r}")

    @property
    def control_every_steps(self) -> int:
        """Plant steps per controller period."""
        return round(self.control_period_s / self.step_s)

    @property
    def sample_every_steps(self) -> int:
        """Plant steps per sensor sample period (1 when the sensors sample faster than the plant
        steps)."""
        return max(1, round(self.sensors.sample_period_s / self.step_s))

    @property
    def samples_per_step(self) -> int:
        """Sensor sample periods per plant step (1 when the plant steps faster than the sensors
        sample): the sample index advances by this much each step."""
        return max(1, round(self.step_s / self.sensors.sample_period_s))

    def at_step(self, step_s: float) -> Scenario:
        """This scenario at plant step ``step_s``, for step-size studies; the sensors keep their
        period where it and the step are whole multiples one of the other, else they sample
        once a step (the link IMUs sample at their own instants whatever the step,
        `sim.plant`)."""
        sensors = self.sensors
        period = sensors.sample_period_s
        if not (_is_whole_multiple(period, step_s) or _is_whole_multiple(step_s, period)):
            sensors = replace(sensors, sample_period_s=step_s)
        return replace(self, step_s=step_s, sensors=sensors)

    def probe_wrench_at(self, t_s: float) -> tuple[float, float, float]:
        """Sum of all probe wrenches at ``t_s`` (N, N, N·m)."""
        fx = fy = mz = 0.0
        for p in self.probes:
            wx, wy, wm = p.wrench_at(t_s)
            fx, fy, mz = fx + wx, fy + wy, mz + wm
        return (fx, fy, mz)


__all__ = ["DEFAULT_CELL_M", "FLAT_TERRAIN_X_RANGE_M", "MAX_DURATION_S", "MAX_TERRAIN_CELLS", "PROBE_KINDS",
           "SHIPPED_MACHINES", "SOIL_CLASS_NAMES", "Probe", "Scenario", "SoilOverrides", "SoilRockSpec", "SoilSpec",
           "SoilVariability", "SoilZoneSpec", "TerrainSpec"]
