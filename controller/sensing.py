"""Sensor validation and conversion: `Measurement` → pressures, ram forces and joint angles.

One pure step per control tick, in the shape every block of the tick has (docs/architecture.md,
the shape of a block; on plain floats, as the layers say of hot paths)::

    state = init(config)
    sample, state = step(config, state, measurement)

Every signal goes through these checks, first failing one wins and is named in
``SensedSample.reasons`` as a `Reason` (``where`` = ``"<cylinder>.<signal>"``, ``kind`` as below,
``detail`` the figures; ``str`` gives ``"<cylinder>.<signal>: <kind> (<detail>)"``):

* ``missing``   — the acquisition layer marked the sample invalid, or it is not a finite number;
* ``stale``     — ``stamp_s`` has not advanced for more than ``stale_periods`` control periods
  (every signal of the tick is then invalid);
* ``wire_break`` / ``short`` — transducer output below ``v_wire_break`` / above ``v_short`` of
  its calibration (Bosch Rexroth PR4 signal-range check, `kinematics.PressureCalibration`, from
  the machine's ``[sensors]`` table);
* ``out_of_range`` — a stroke (pin-to-pin length) outside the cylinder's
  ``[length_min_m − margin, length_max_m + margin]``;
* ``jump``      — the change since the last accepted value exceeds what the hydraulics can do:
  |Δp| > ṗ_max·Δt + p_noise (and |ΔL| > L̇_max·Δt + L_noise for strokes); the value is held
  back (invalid this tick) until the next sample tells what it was. A ``jump`` alone is not a
  fault;
* ``spike``     — the next sample is back within the rate bound of the level before the jump,
  and nearer to it than to the jumped value: a one-off glitch, confirmed one sample late. The
  returned value itself is valid;
* ``step``      — the next sample stays away from the level before the jump: a change no ram
  can make (a ram moves ≈ 3–9 mm in 10 ms at full valve) and no hydraulics can make, so an
  offset or a slipped sensor, not motion. The value is invalid; the channel follows the new
  level from then on (the fault is reported once, and latches the supervisor's stop). Not a
  step: a next sample that went on the jump's way by more than the noise allowance, the two
  periods' change within twice the one-period bound — the signal kept moving, a ramp just
  over the rate bound (a stick braked from full speed: its rod pressure 24 → 0.7 MPa in 40 ms),
  where a transducer's offset holds its new level. The price: a transducer step in the same
  sample as a change of its chamber the same way by more than the noise allowance passes.
  ``spike`` and ``step`` are sensor faults for the supervisor;
* ``load_step`` — a ``step`` that another chamber's pressure moved with, by at least
  ``load_step_pa`` in the jump's sample or the confirming one, or a step down from the relief
  pressure (`RELIEF_NEAR_FRAC` of the machine's working pressure): the load changed (a bucket
  slipping off a rock, a stuck bucket released, rod pressure falling 8–15 MPa in one 10 ms
  sample on the oil spring), and a load change moves the other cylinders' pressures through
  the linkage, where a transducer's offset or slip moves its own signal only; a stalled
  cylinder's relief lets its pressure fall as fast, on that chamber alone. The value is
  valid; not a fault. The price: a transducer step while the arm's other pressures are
  moving that fast is taken for a load step (`bench/fault_campaign.py` counts what that
  misses). A jump of the same size (in volts, within the noise allowance) on another
  transducer in the same sample makes it a fault however much else moved: one electrical
  fault on several channels;
* ``out_of_range`` — a pressure no chamber can hold: below vacuum (−0.1 MPa gauge) or above
  the circuit's highest relief setting (the machine's port relief, ``holding_pressure_pa``),
  each by more than ``pressure_noise_pa``; a transducer whose offset drifts gets here before
  its output leaves the signal range;
* ``stuck``     — a pressure output bit-identical for more than ``stuck_time_s`` while its ram
  moved more than ``stuck_motion_m`` (a live transducer's noise and load change move it), or
  for more than ``stuck_rest_time_s`` whatever the ram did (a cylinder stalled at relief, or a
  sensor node frozen with its strokes: the transducer's own noise, 0.5 % FS ≈ 16 steps of a
  12-bit converter, moves a live output every sample);
* ``not_assemblable`` — a valid stroke for which the linkage cannot be assembled (joint angle
  NaN from `kinematics.geometry.joint_angle_linkage`).

The link IMUs (`controller.types.IMU_NAMES`; optional) are checked too, with reasons
``where`` = ``"<body>.imu"``, and only once an IMU has delivered a valid sample (an IMU that is
not fitted says nothing): ``missing`` (not valid, or not a number), ``out_of_range`` (a rate
beyond ``max_link_rate_rad_s`` or a specific force beyond ``max_specific_force_m_s2``: no
excavator link moves like that, so the sensor is wrong), ``stale`` (its own stamp has not
advanced for more than ``imu_stale_s``) and ``stuck`` (the rate or the specific force
bit-identical for more than ``stuck_time_s``: a live MEMS sensor's noise moves each of them,
and its gyro and accelerometer are separate elements that can freeze alone; a part delivering
≥ 16 bits, as the ADIS16470's 32-bit burst does, resolves its noise). A failed IMU is out
whole, rate and specific force: keeping a frozen boom accelerometer's gyro measured worse
(loam_mismatch seed 2: 4.9 % of rating with its rate kept and the chain's accelerations
dropped, 8.4 % with the observers' q̈ chained in its place, 3.3 % with the IMU out; 2.0 %
clean). An IMU fault is not a reason to stop: the joint-rate observers fall back to the strokes
(`controller.motion`), and the tick reports it (`controller.loop`'s ``imu_sensor`` fault kind,
not among the supervisor's stop faults).

The measurement is trusted to be what `Measurement.checked` makes of anything (plain floats
and bools, NaN where a value is missing): NaN and ±inf give invalid signals with a reason, and
nothing here raises. Values on the tick path are plain floats.
"""

from __future__ import annotations

import math
from math import isfinite
from dataclasses import dataclass, field
from typing import NamedTuple

from kinematics.geometry import joint_angle_linkage
from kinematics.machine import Machine

from .types import CYLINDER_NAMES, IMU_NAMES, BoolTriple, Measurement, Reason, Triple, record

_NAN = math.nan
_NAN3: Triple = (_NAN, _NAN, _NAN)
_FALSE3: BoolTriple = (False, False, False)

#: ṗ_max of a plausible chamber-pressure change, Pa/s: above the load reversals a digging arm
#: produces (a chamber switching from back pressure to carrying the load within a few control
#: periods: a chamber of V ≈ 5 L under β ≈ 1.4 GPa fed by Q ≈ 0.7 L/s alone rises at
#: β·Q/V ≈ 200 MPa/s, and a load step on the oil spring faster), below a transducer spike
#: (1 V ≈ 10 MPa in one sample on a 40 MPa transducer).
MAX_PRESSURE_RATE_PA_PER_S = 600e6

#: a chamber within this fraction of the main relief pressure is at relief: a step down from
#: there is the relief valve or the load letting go (`load_step`), not a transducer
RELIEF_NEAR_FRAC = 0.9

#: the lowest gauge pressure oil can have (absolute zero, a cavitating chamber), Pa
VACUUM_GAUGE_PA = 0.1e6


@dataclass(frozen=True, slots=True)
class SensingConfig:
    """Limits of the sensor checks (frozen; built once, outside the loop).

    Parameters
    ----------
    machine : kinematics.Machine
        Cylinder areas and strokes, linkage for the joint angles, and the pressure
        transducers' calibrations (``cap_cal``, ``rod_cal``).
    control_period_s : float
        Nominal period between `step` calls, s (the stale limit is counted in these).
    max_pressure_rate_pa_per_s : float
        ṗ_max, Pa/s. Default `MAX_PRESSURE_RATE_PA_PER_S`.
    pressure_noise_pa : float
        Allowance added to the rate limit for sensor noise, Pa. Default 2 MPa = 10σ of a
        0.5 % FS noise on a 40 MPa transducer (7σ of the difference of two samples).
    stale_periods : int
        ``stamp_s`` may repeat this many consecutive ticks before the sample is stale.
    stuck_time_s : float
        A pressure output bit-identical for longer than this is stuck (if its ram moved), s.
        With 0.5 % FS noise ≈ 16 ADC LSB (12 bit) two equal samples happen ~1 in 40; 50 ms at
        1 kHz of identical samples does not happen by chance.
    stuck_motion_m : float
        Ram travel during the identical stretch that makes it suspicious, m (10σ of the
        0.2 mm stroke noise).
    stuck_rest_time_s : float
        A pressure output bit-identical for longer than this is stuck even if its ram did not
        move, s (200 identical samples at 1 kHz; ``math.inf`` for a transducer read coarser
        than its noise, whose output can repeat).
    length_margin_m : float
        Tolerance beyond the stroke ends for the range check, m.
    max_length_rate_m_per_s : float
        L̇_max, m/s; no excavator cylinder moves faster than ~0.5 m/s.
    length_noise_m : float
        Allowance added to the stroke rate limit, m.
    max_link_rate_rad_s : float
        Largest plausible link angular rate, rad/s (an excavator's links turn at < 1.5 rad/s).
    max_specific_force_m_s2 : float
        Largest plausible specific force on a link, m/s² (5 g).
    imu_stale_s : float
        An IMU's stamp may stay unchanged this long before its sample is stale, s (six samples
        of a 200 Hz IMU).
    load_step_pa : float
        A pressure step that another chamber's pressure moves with by at least this much (in
        the jump's sample or the next) is a load step, not a transducer's, Pa (default 1.5 MPa:
        5σ of the difference of two samples at 0.5 % FS noise).
    """

    machine: Machine
    control_period_s: float = 0.001
    max_pressure_rate_pa_per_s: float = MAX_PRESSURE_RATE_PA_PER_S
    pressure_noise_pa: float = 2e6
    stale_periods: int = 3
    stuck_time_s: float = 0.05
    stuck_motion_m: float = 0.002
    stuck_rest_time_s: float = 0.2
    length_margin_m: float = 0.02
    max_length_rate_m_per_s: float = 1.0
    length_noise_m: float = 0.005
    max_link_rate_rad_s: float = 3.0
    max_specific_force_m_s2: float = 49.0
    imu_stale_s: float = 0.03
    load_step_pa: float = 1.5e6
    # derived once for the tick: per cylinder (lowest, highest plausible length, A_cap, A_rod),
    # and per transducer (v_wire_break, v_short, v_zero, full scale, v_full − v_zero) from the
    # machine's calibrations
    _cyl: tuple[tuple[float, float, float, float], ...] = field(init=False, repr=False, compare=False, default=())
    _cap_cal: tuple[tuple[float, ...], ...] = field(init=False, repr=False, compare=False, default=())
    _rod_cal: tuple[tuple[float, ...], ...] = field(init=False, repr=False, compare=False, default=())
    # the IMU checks' limits: |ω|, |f|², stale and stuck times
    _imu_limits: tuple[float, float, float, float] = field(init=False, repr=False, compare=False, default=(0.0, 0.0, 0.0, 0.0))
    # a chamber at or above this is at its relief pressure (90 % of the main relief), Pa
    _relief_near_pa: float = field(init=False, repr=False, compare=False, default=0.0)
    # the pressures a chamber can hold, noise allowance included: (lowest, highest), Pa
    _p_range: tuple[float, float] = field(init=False, repr=False, compare=False, default=(0.0, 0.0))

    def __post_init__(self) -> None:
        for name in (
            "control_period_s",
            "max_pressure_rate_pa_per_s",
            "stuck_time_s",
            "max_length_rate_m_per_s",
            "max_link_rate_rad_s",
            "max_specific_force_m_s2",
            "imu_stale_s",
            "load_step_pa",
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{name}: must be a finite number > 0, got {v!r}")
        v = self.stuck_rest_time_s
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v != v or v <= 0:
            raise ValueError(f"stuck_rest_time_s: must be a number > 0 (inf: never at rest), got {v!r}")
        for name in ("pressure_noise_pa", "stuck_motion_m", "length_margin_m", "length_noise_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"{name}: must be a finite number ≥ 0, got {v!r}")
        if isinstance(self.stale_periods, bool) or not isinstance(self.stale_periods, int) or self.stale_periods < 0:
            raise ValueError(f"stale_periods: must be an integer ≥ 0, got {self.stale_periods!r}")
        object.__setattr__(self, "_cyl", tuple(
            (c.length_min_m - self.length_margin_m, c.length_max_m + self.length_margin_m, c.cap_area_m2, c.rod_area_m2)
            for c in self.machine.cylinders
        ))
        object.__setattr__(self, "_relief_near_pa", RELIEF_NEAR_FRAC * self.machine.working_pressure_pa)
        p_top = max(self.machine.working_pressure_pa, self.machine.holding_pressure_pa)
        object.__setattr__(self, "_p_range", (-VACUUM_GAUGE_PA - self.pressure_noise_pa, p_top + self.pressure_noise_pa))
        object.__setattr__(self, "_imu_limits", (self.max_link_rate_rad_s, self.max_specific_force_m_s2 ** 2,
                                                 self.imu_stale_s, self.stuck_time_s))
        for name, cals in (("_cap_cal", self.machine.cap_cal), ("_rod_cal", self.machine.rod_cal)):
            object.__setattr__(self, name, tuple(
                (c.v_wire_break, c.v_short, c.v_zero, c.full_scale_pa, c.v_full - c.v_zero) for c in cals
            ))


class _Channel(NamedTuple):
    """What the checks remember of one signal (internal; a NamedTuple: immutable, and cheap to
    build nine times a tick)."""

    last: float = math.nan  # last accepted value (Pa or m), NaN before the first
    last_stamp_s: float = math.nan  # its stamp
    raw: float = math.nan  # last raw output (V or m), for the stuck check
    raw_since_s: float = math.nan  # stamp since which ``raw`` has been bit-identical
    length_at_raw_m: float = math.nan  # the ram length when ``raw`` was first seen
    rejected: float = math.nan  # the value held back by a pending jump, NaN if none
    corroborated: bool = False  # another chamber changed with the pending jump (a load step)


_FRESH = _Channel()


class _Imu(NamedTuple):
    """What the checks remember of one IMU (internal)."""

    seen: bool = False  # it has delivered a valid sample: it is fitted
    stamp_s: float = math.nan  # its last stamp
    stamp_since_s: float = math.nan  # measurement stamp when its stamp last advanced
    raw: float = math.nan  # last rate output, for the stuck check
    raw_f: float = math.nan  # last specific force (x) output
    raw_since_s: float = math.nan  # measurement stamp since which the rate has been bit-identical
    raw_f_since_s: float = math.nan  # … and the specific force


_IMU_FRESH = _Imu()
_IMU_NAMES = tuple(f"{n}.imu" for n in IMU_NAMES)
_CAP_NAMES = tuple(f"{n}.cap" for n in CYLINDER_NAMES)
_ROD_NAMES = tuple(f"{n}.rod" for n in CYLINDER_NAMES)
_LENGTH_NAMES = tuple(f"{n}.length" for n in CYLINDER_NAMES)
#: the machine's stop flag (`Measurement.operator_stop`), first among a tick's reasons
_OPERATOR_STOP = Reason("operator", "operator_stop", "the machine reports its stop")


class SensingState(NamedTuple):
    """Memory of the checks between ticks (immutable; `init` builds the first).

    ``cap``, ``rod``, ``length`` hold one `_Channel` per cylinder; ``stamp_s`` is the last
    stamp seen and ``repeats`` how many consecutive ticks it has not advanced.
    """

    stamp_s: float = math.nan
    repeats: int = 0
    cap: tuple[_Channel, _Channel, _Channel] = (_FRESH, _FRESH, _FRESH)
    rod: tuple[_Channel, _Channel, _Channel] = (_FRESH, _FRESH, _FRESH)
    length: tuple[_Channel, _Channel, _Channel] = (_FRESH, _FRESH, _FRESH)
    imu: tuple[_Imu, _Imu, _Imu] = (_IMU_FRESH, _IMU_FRESH, _IMU_FRESH)


def init(config: SensingConfig) -> SensingState:
    """The state before the first measurement (``config`` for the shape every block shares)."""
    return SensingState()


class SensedSample(NamedTuple):
    """Validated sensor values of one tick.

    Attributes
    ----------
    stamp_s : float
        Stamp of the measurement, s (NaN if it was not a number).
    p_cap_pa, p_rod_pa : tuple of 3 float
        Chamber pressures, Pa (gauge); NaN where the signal is invalid.
    length_m : tuple of 3 float
        Ram lengths, m; NaN where invalid.
    ram_force_n : tuple of 3 float
        f = n·(p_cap·A_cap − p_rod·A_rod), N; NaN unless both pressures are valid.
    q_rad : tuple of 3 float
        Joint angles from the strokes (Hemami eq. 11–25), rad; NaN where invalid.
    cap_ok, rod_ok, length_ok : tuple of 3 bool
        Per-signal validity.
    force_ok : tuple of 3 bool
        ``cap_ok and rod_ok`` per cylinder.
    stale : bool
        The whole sample was rejected as stale.
    reasons : tuple of Reason
        One entry per invalid signal, e.g. ``Reason("bucket.cap", "wire_break", "0.05 V < 0.20 V")``.
    imu_rate_rad_s : tuple of 3 float
        Validated link rates (`IMU_NAMES`), rad/s; NaN where the IMU is absent or invalid.
    imu_stamp_s : tuple of 3 float
        When each of those rates was sampled, s.
    imu_ok : tuple of 3 bool
        Per-IMU validity.
    imu_accel_x_m_s2, imu_accel_y_m_s2 : tuple of 3 float
        Their validated specific forces in the sensor axes, m/s² (NaN where invalid).
    """

    stamp_s: float
    p_cap_pa: Triple
    p_rod_pa: Triple
    length_m: Triple
    ram_force_n: Triple
    q_rad: Triple
    cap_ok: BoolTriple
    rod_ok: BoolTriple
    length_ok: BoolTriple
    force_ok: BoolTriple
    stale: bool
    reasons: tuple[Reason, ...]
    imu_rate_rad_s: Triple = _NAN3
    imu_stamp_s: Triple = _NAN3
    imu_ok: BoolTriple = _FALSE3
    imu_accel_x_m_s2: Triple = _NAN3
    imu_accel_y_m_s2: Triple = _NAN3


def _rate_check(
    ch: _Channel, value: float, stamp: float, rate: float, noise: float,
    raw: float, raw_since_s: float, length_at_raw_m: float,
) -> tuple[str, _Channel, float]:
    """Jump/spike/step check of one value; returns (verdict, channel, limit) with verdict "ok",
    "jump" (held back until the next sample), "spike" (the next sample is back within the bound
    of the level before the jump, and nearer to it than to the jumped value: accepted) or "step"
    (it is not: a fault; the channel follows the new level). ``raw``, ``raw_since_s``,
    ``length_at_raw_m`` are the stuck-check memory to keep in the channel."""
    last, last_t = ch.last, ch.last_stamp_s
    accepted = record(_Channel, (value, stamp, raw, raw_since_s, length_at_raw_m, _NAN, False))
    if last != last or not stamp > last_t:  # first value, or no time has passed
        return "ok", accepted, _NAN
    # |Δx| ≤ ẋ_max·Δt + noise, Δt since the last accepted value
    limit = rate * (stamp - last_t) + noise
    back = abs(value - last)
    rejected = ch.rejected
    if rejected != rejected:  # no jump pending
        if back <= limit:
            return "ok", accepted, limit
        return "jump", record(_Channel, (last, last_t, raw, raw_since_s, length_at_raw_m, value, False)), limit
    # the sample after a jump: a glitch if it came back (over two periods the bound alone would
    # also pass a step smaller than twice the one-period bound, so the nearer level decides)
    on = value - rejected
    if back <= limit and back <= abs(on):
        return "spike", accepted, limit
    # a ramp: it went on the jump's way by more than the noise, the two periods within the
    # bound: the signal kept moving (a stick braked from full speed), where a step holds its level
    if back <= limit and on * (rejected - last) > 0.0 and abs(on) > noise:
        return "ok", accepted, limit
    return "step", accepted, limit


def _pressure(
    cfg: SensingConfig, ch: _Channel, name: str, v: float, valid: bool,
    cal: tuple[float, float, float, float, float], stamp: float, fresh: bool, length_now: float,
) -> tuple[float, _Channel, Reason | None]:
    """One pressure signal → (Pa or NaN, new channel, reason or None); ``cal`` is
    (v_wire_break, v_short, v_zero, full_scale_pa, v_full − v_zero) of its transducer."""
    if valid is not True or not isfinite(v):  # missing, NaN or ±inf
        return _NAN, ch, Reason(name, "missing", repr(v))
    lo, hi, v_zero, full_scale, span = cal
    if not fresh:
        # a repeated stamp carries no new information: keep the memory as it is
        if ch.last == ch.last and lo <= v <= hi:
            return ch.last, ch, None
        return _NAN, ch, Reason(name, "missing", "repeated sample")
    if v < lo:
        return _NAN, ch, Reason(name, "wire_break", f"{v:.2f} V < {lo:.2f} V")
    if v > hi:
        return _NAN, ch, Reason(name, "short", f"{v:.2f} V > {hi:.2f} V")
    # p = (v − v0) · p_fs / (v_fs − v0)  (PressureCalibration.to_pa)
    p = (v - v_zero) * full_scale / span
    p_lo, p_hi = cfg._p_range
    if not p_lo <= p <= p_hi:
        return _NAN, ch, Reason(
            name, "out_of_range",
            f"{p / 1e6:.2f} MPa " + (f"below vacuum (< {p_lo / 1e6:.2f} MPa)" if p < p_lo
                                     else f"above the highest relief (> {p_hi / 1e6:.2f} MPa)"),
        )
    # stuck-check memory: since when the raw output has been bit-identical, and where the ram was
    if v == ch.raw:
        raw_since, length_at_raw = ch.raw_since_s, ch.length_at_raw_m
        held = stamp - raw_since
        if held > cfg.stuck_time_s and (abs(length_now - length_at_raw) > cfg.stuck_motion_m
                                        or held > cfg.stuck_rest_time_s):
            return _NAN, ch, Reason(
                name, "stuck",
                f"{v:.4f} V for {held:.3f} s > {cfg.stuck_time_s:.3f} s"
                f" while the ram moved {abs(length_now - length_at_raw) * 1e3:.1f} mm" if held <= cfg.stuck_rest_time_s
                else f"{v:.4f} V for {held:.3f} s > {cfg.stuck_rest_time_s:.3f} s",
            )
    else:
        raw_since, length_at_raw = stamp, length_now
    last, last_t = ch.last, ch.last_stamp_s
    if ch.rejected != ch.rejected and stamp > last_t:
        # fast path of `_rate_check`: no jump pending, and within the bound
        if abs(p - last) <= cfg.max_pressure_rate_pa_per_s * (stamp - last_t) + cfg.pressure_noise_pa:
            return p, record(_Channel, (p, stamp, v, raw_since, length_at_raw, _NAN, False)), None
    verdict, ch, limit = _rate_check(
        ch, p, stamp, cfg.max_pressure_rate_pa_per_s, cfg.pressure_noise_pa, v, raw_since, length_at_raw
    )
    if verdict == "ok":
        return p, ch, None
    if verdict == "jump":
        return _NAN, ch, Reason(name, "jump", f"|Δp| = {abs(p - last) / 1e6:.2f} MPa > {limit / 1e6:.2f} MPa")
    if verdict == "step":
        return _NAN, ch, Reason(
            name, "step", f"stays {abs(p - last) / 1e6:.2f} MPa from {last / 1e6:.2f} MPa > {limit / 1e6:.2f} MPa"
        )
    return p, ch, Reason(name, "spike", f"returned to {p / 1e6:.2f} MPa after a jump")


def step(config: SensingConfig, state: SensingState, measurement: Measurement) -> tuple[SensedSample, SensingState]:
    """Validate one measurement and convert it to pressures, ram forces and joint angles.

    Parameters
    ----------
    config : SensingConfig
    state : SensingState
        From `init` or the previous call.
    measurement : Measurement
        As `Measurement.checked` leaves it (plain floats and bools; NaN where missing).

    Returns
    -------
    sample : SensedSample
    state : SensingState

    Never raises on such a measurement; see the module docstring for the checks and their reasons.
    """
    cyl = config._cyl
    reasons: list[Reason] = [_OPERATOR_STOP] if measurement.operator_stop is True else []
    stamp = measurement.stamp_s
    # stale: the stamp does not advance (or goes back, or is not a number)
    fresh = stamp == stamp and not stamp <= state.stamp_s
    repeats = 0 if fresh else state.repeats + 1
    new_stamp = stamp if fresh else state.stamp_s
    if not fresh and repeats > config.stale_periods:
        reasons.append(Reason("all", "stale", f"stamp {stamp!r} s not advancing for {repeats} periods > {config.stale_periods}"))
        sample = SensedSample(stamp, _NAN3, _NAN3, _NAN3, _NAN3, _NAN3, _FALSE3, _FALSE3, _FALSE3, _FALSE3, True, tuple(reasons))
        return sample, SensingState(new_stamp, repeats, state.cap, state.rod, state.length, state.imu)
    lengths, q, length_ch = _strokes(config, state, measurement, fresh, reasons)
    p_cap, p_rod, cap_ch, rod_ch = _pressures(config, state, measurement, lengths, fresh, reasons)
    if reasons:
        _load_steps(config, state, measurement, reasons, p_cap, p_rod, cap_ch, rod_ch)
    # f = n·(p_cap·A_cap − p_rod·A_rod)  (docs/architecture.md; NaN propagates)
    f = (
        p_cap[0] * cyl[0][2] - p_rod[0] * cyl[0][3],
        p_cap[1] * cyl[1][2] - p_rod[1] * cyl[1][3],
        p_cap[2] * cyl[2][2] - p_rod[2] * cyl[2][3],
    )
    cap_ok = (p_cap[0] == p_cap[0], p_cap[1] == p_cap[1], p_cap[2] == p_cap[2])
    rod_ok = (p_rod[0] == p_rod[0], p_rod[1] == p_rod[1], p_rod[2] == p_rod[2])
    imu_state, rates, imu_stamps, imu_ok, acc_x, acc_y = _imus(config, state, measurement, reasons)
    sample = record(SensedSample, (
        stamp,  # stamp_s
        tuple(p_cap),  # p_cap_pa
        tuple(p_rod),  # p_rod_pa
        tuple(lengths),  # length_m
        f,  # ram_force_n
        tuple(q),  # q_rad
        cap_ok,  # cap_ok
        rod_ok,  # rod_ok
        (q[0] == q[0], q[1] == q[1], q[2] == q[2]),  # length_ok
        (cap_ok[0] and rod_ok[0], cap_ok[1] and rod_ok[1], cap_ok[2] and rod_ok[2]),  # force_ok
        False,  # stale
        tuple(reasons) if reasons else (),  # reasons
        rates,  # imu_rate_rad_s
        imu_stamps,  # imu_stamp_s
        imu_ok,  # imu_ok
        acc_x,  # imu_accel_x_m_s2
        acc_y,  # imu_accel_y_m_s2
    ))
    new_state = record(SensingState, (
        new_stamp,  # stamp_s
        repeats,  # repeats
        tuple(cap_ch),  # cap
        tuple(rod_ch),  # rod
        tuple(length_ch),  # length
        imu_state,  # imu
    ))
    return sample, new_state


def _strokes(config: SensingConfig, state: SensingState, measurement: Measurement, fresh: bool,
             reasons: list[Reason]) -> tuple[list[float], list[float], list[_Channel]]:
    """The checked ram lengths (m), their joint angles (rad; NaN where refused) and the length
    channels' new states; a reason appended for each length refused."""
    cyl = config._cyl
    lk = config.machine.linkage
    q_ref = config.machine.q_ref
    stamp = measurement.stamp_s
    len_m = measurement.length_m
    len_valid = measurement.length_valid
    lengths = [_NAN, _NAN, _NAN]
    q = [_NAN, _NAN, _NAN]
    length_ch = list(state.length)
    for i in range(3):
        name = _LENGTH_NAMES[i]
        x = len_m[i]
        if len_valid[i] is not True or not isfinite(x):  # missing, NaN or ±inf
            reasons.append(Reason(name, "missing", repr(x)))
            continue
        lo, hi = cyl[i][0], cyl[i][1]
        if x < lo:
            reasons.append(Reason(name, "out_of_range", f"{x:.4f} m < {lo:.4f} m"))
            continue
        if x > hi:
            reasons.append(Reason(name, "out_of_range", f"{x:.4f} m > {hi:.4f} m"))
            continue
        if fresh:
            lc = length_ch[i]
            last, last_t = lc.last, lc.last_stamp_s
            if lc.rejected != lc.rejected and stamp > last_t and (
                abs(x - last) <= config.max_length_rate_m_per_s * (stamp - last_t) + config.length_noise_m
            ):
                # fast path of `_rate_check`: no jump pending, and within the bound
                length_ch[i] = record(_Channel, (x, stamp, lc.raw, lc.raw_since_s, lc.length_at_raw_m, _NAN, False))
                verdict = "ok"
            else:
                verdict, length_ch[i], limit = _rate_check(
                    lc, x, stamp, config.max_length_rate_m_per_s, config.length_noise_m,
                    lc.raw, lc.raw_since_s, lc.length_at_raw_m,
                )
            if verdict != "ok":
                if verdict == "jump":
                    reasons.append(Reason(name, "jump", f"|ΔL| = {abs(x - last) * 1e3:.1f} mm > {limit * 1e3:.1f} mm"))
                    continue
                if verdict == "step":
                    reasons.append(Reason(name, "step", f"stays {abs(x - last) * 1e3:.1f} mm from {last:.4f} m > {limit * 1e3:.1f} mm"))
                    continue
                reasons.append(Reason(name, "spike", f"returned to {x:.4f} m after a jump"))
        # Hemami eq. (11)–(25): stroke → joint angle, branch nearest the reference pose
        qi = joint_angle_linkage(lk, i, x, q_ref[i])
        if qi != qi:
            reasons.append(Reason(name, "not_assemblable", f"{x:.4f} m"))
            continue
        lengths[i] = x
        q[i] = qi
    return lengths, q, length_ch


def _pressures(config: SensingConfig, state: SensingState, measurement: Measurement, lengths: list[float],
               fresh: bool, reasons: list[Reason]) -> tuple[list[float], list[float], list[_Channel], list[_Channel]]:
    """The checked cap and rod pressures (Pa; NaN where refused) and their channels' new states;
    a reason appended for each refused."""
    stamp = measurement.stamp_s
    len_m = measurement.length_m
    cap_v, rod_v = measurement.cap_v, measurement.rod_v
    cap_valid, rod_valid = measurement.cap_valid, measurement.rod_valid
    p_cap = [_NAN, _NAN, _NAN]
    p_rod = [_NAN, _NAN, _NAN]
    cap_ch = list(state.cap)
    rod_ch = list(state.rod)
    cap_cal, rod_cal = config._cap_cal, config._rod_cal
    for i in range(3):
        # the stuck check wants the ram's travel: use the raw stroke when it is a number
        lnow = lengths[i] if lengths[i] == lengths[i] else len_m[i]
        p, cap_ch[i], r = _pressure(config, cap_ch[i], _CAP_NAMES[i], cap_v[i], cap_valid[i], cap_cal[i], stamp, fresh, lnow)
        p_cap[i] = p
        if r is not None:
            reasons.append(r)
        p, rod_ch[i], r = _pressure(config, rod_ch[i], _ROD_NAMES[i], rod_v[i], rod_valid[i], rod_cal[i], stamp, fresh, lnow)
        p_rod[i] = p
        if r is not None:
            reasons.append(r)
    return p_cap, p_rod, cap_ch, rod_ch


def _imus(config: SensingConfig, state: SensingState, measurement: Measurement, reasons: list[Reason]):
    """The link IMUs checked (`_imu`): their states, gyro rates (rad/s), stamps, which are good,
    and their specific forces x and y (m/s²; NaN where not good) — all NaN until one is seen."""
    imu_state = state.imu
    valid = measurement.imu_valid
    if not (valid[0] or valid[1] or valid[2] or imu_state[0].seen or imu_state[1].seen or imu_state[2].seen):
        return imu_state, _NAN3, _NAN3, _FALSE3, _NAN3, _NAN3
    stamp = measurement.stamp_s
    gw, gx, gy, gt = measurement.gyro_rad_s, measurement.accel_x_m_s2, measurement.accel_y_m_s2, measurement.imu_stamp_s
    a, ra, sa = _imu(config, imu_state[0], _IMU_NAMES[0], valid[0], gw[0], gx[0], gy[0], gt[0], stamp, reasons)
    b, rb, sb = _imu(config, imu_state[1], _IMU_NAMES[1], valid[1], gw[1], gx[1], gy[1], gt[1], stamp, reasons)
    c, rc, sc = _imu(config, imu_state[2], _IMU_NAMES[2], valid[2], gw[2], gx[2], gy[2], gt[2], stamp, reasons)
    imu_ok = (ra == ra, rb == rb, rc == rc)
    mx, my = measurement.accel_x_m_s2, measurement.accel_y_m_s2
    acc_x = (mx[0] if imu_ok[0] else _NAN, mx[1] if imu_ok[1] else _NAN, mx[2] if imu_ok[2] else _NAN)
    acc_y = (my[0] if imu_ok[0] else _NAN, my[1] if imu_ok[1] else _NAN, my[2] if imu_ok[2] else _NAN)
    return (sa, sb, sc), (ra, rb, rc), (a, b, c), imu_ok, acc_x, acc_y

def _load_steps(
    config: SensingConfig, state: SensingState, measurement: Measurement, reasons: list[Reason],
    p_cap: list[float], p_rod: list[float], cap_ch: list[_Channel], rod_ch: list[_Channel],
) -> None:
    """Tell a load step from a transducer step (module docstring): a pressure ``jump`` is
    marked corroborated, and a ``step`` whose jump or confirming sample was corroborated becomes
    a ``load_step`` with its value valid, when another chamber's pressure moved by at least
    ``load_step_pa`` in the same sample. Edits the lists in place (the tick's own, not shared)."""
    names = _CAP_NAMES + _ROD_NAMES
    flagged = [(k, r) for k, r in enumerate(reasons) if r.kind in ("jump", "step") and r.where in names]
    if not flagged:
        return
    # this sample's change of every pressure channel against its last accepted value
    cals = config._cap_cal + config._rod_cal
    volts = measurement.cap_v + measurement.rod_v
    lasts = [c.last for c in state.cap] + [c.last for c in state.rod]
    delta, dv = [], []
    for j in range(6):
        lo, hi, v_zero, full_scale, span = cals[j]
        v = volts[j]
        step = (v - v_zero) * full_scale / span - lasts[j] if lo <= v <= hi else _NAN
        delta.append(abs(step) if step == step else 0.0)
        dv.append(step * span / full_scale if step == step else _NAN)  # the same step in volts
    chans = (cap_ch, rod_ch)
    olds = (state.cap, state.rod)
    # the one-period rate bound of the jump check (the stamps' spacing, as `_rate_check` has it)
    dt = measurement.stamp_s - state.stamp_s
    bound = config.max_pressure_rate_pa_per_s * (dt if dt > 0.0 else config.control_period_s) + config.pressure_noise_pa
    # the noise allowance in volts per channel (the transducers' full scales may differ)
    noise_v = [config.pressure_noise_pa * c[4] / c[3] for c in cals]
    for k, r in flagged:
        j = names.index(r.where)
        side, i = divmod(j, 3)
        # the same jump on another transducer in the same sample (within the noise allowance, 5σ
        # of the difference of two steps at 0.5 % FS noise, in volts: the larger of the two
        # channels' allowances) is one electrical fault on several
        # channels (a shared supply or ground), not a load: those do not corroborate each other,
        # and one of them makes the step a fault; a chamber that jumped differently (a rock hit
        # loading the stick and the bucket at once) does corroborate
        same = [m != j and delta[m] > bound and abs(dv[m] - dv[j]) <= max(noise_v[m], noise_v[j]) for m in range(6)]
        others = max((d for m, d in enumerate(delta) if m != j and not same[m]), default=0.0)
        common = any(same)
        before = olds[side][i].last
        p = (volts[j] - cals[j][2]) * cals[j][3] / cals[j][4]
        # a chamber at its relief pressure falling back: the relief valve or the load let go
        released = before >= config._relief_near_pa and p < before
        corroborated = (others >= config.load_step_pa or released) and not common
        ch = chans[side][i]
        if r.kind == "jump":
            if corroborated:
                chans[side][i] = ch._replace(corroborated=True)
            continue
        if corroborated or olds[side][i].corroborated:
            # the new level is real: the hydraulics moved with it
            (p_cap if side == 0 else p_rod)[i] = p
            why = (f"from {before / 1e6:.2f} MPa, at relief" if released
                   else f"another chamber moved {others / 1e6:.2f} MPa with it" if corroborated
                   else "another chamber moved with its jump")
            reasons[k] = Reason(r.where, "load_step", f"{r.detail}; {why}")


def _imu(
    config: SensingConfig, ch: _Imu, name: str, valid: bool, w: float, fx: float, fy: float, t: float, now: float,
    reasons: list[Reason],
) -> tuple[float, float, _Imu]:
    """Check one IMU's sample: ``(stamp, rate or NaN, channel)``, appending a reason when a
    fitted IMU (one that has been valid before) fails a check (module docstring); a failed IMU
    is out whole (NaN rate, and its specific force with it)."""
    if valid is not True or not (isfinite(w) and isfinite(fx) and isfinite(fy) and isfinite(t)):
        if ch[0]:
            reasons.append(Reason(name, "missing", f"{w!r} rad/s"))
        return t, _NAN, ch
    seen, stamp, since, raw, raw_f, raw_since, raw_f_since = ch
    # the stamp must advance within imu_stale_s of measurement time; each output must change
    # (a gyro or an accelerometer can freeze alone: they are separate sensing elements)
    if not t <= stamp:
        stamp, since = t, now
    if w != raw:
        raw_since = now
    if fx != raw_f:
        raw_f_since = now
    new = record(_Imu, (True, stamp, since, w, fx, raw_since, raw_f_since))
    w_max, f2_max, stale_s, stuck_s = config._imu_limits
    if (w if w >= 0.0 else -w) <= w_max and fx * fx + fy * fy <= f2_max and (
            not seen or (now - since <= stale_s and now - raw_since <= stuck_s and now - raw_f_since <= stuck_s)):
        return t, w, new
    if abs(w) > w_max:
        reasons.append(Reason(name, "out_of_range", f"|ω| = {abs(w):.2f} rad/s > {config.max_link_rate_rad_s:g} rad/s"))
    elif fx * fx + fy * fy > f2_max:
        reasons.append(Reason(name, "out_of_range", f"|f| = {math.hypot(fx, fy):.1f} m/s² > {config.max_specific_force_m_s2:g} m/s²"))
    elif now - since > stale_s:
        reasons.append(Reason(name, "stale", f"stamp {t!r} s not advancing for {now - since:.3f} s > {stale_s:g} s"))
    elif now - raw_since > stuck_s:
        reasons.append(Reason(name, "stuck", f"rate output unchanged for {now - raw_since:.3f} s > {stuck_s:g} s"))
    else:
        reasons.append(Reason(name, "stuck", f"specific force output unchanged for {now - raw_f_since:.3f} s > {stuck_s:g} s"))
    return t, _NAN, new


__all__ = ["MAX_PRESSURE_RATE_PA_PER_S", "RELIEF_NEAR_FRAC", "VACUUM_GAUGE_PA", "SensedSample", "SensingConfig", "SensingState", "init", "step"]
