"""Sensor validation and conversion: `Measurement` → pressures, ram forces and joint angles.

One pure step per control tick (STYLE.md items 2, 7, 12)::

    sample, state = convert(config, state, measurement)

Every signal goes through these checks, first failing one wins and is named in
``SensedSample.reasons`` as ``"<cylinder>.<signal>: <kind> (<detail>)"``:

* ``missing``   — the acquisition layer marked the sample invalid, or it is not a finite number;
* ``stale``     — ``stamp_s`` has not advanced for more than ``stale_periods`` control periods
  (every signal of the tick is then invalid);
* ``wire_break`` / ``short`` — transducer output below ``cal.v_wire_break`` / above
  ``cal.v_short`` (Bosch Rexroth PR4 signal-range check, `PressureCalibration`);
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
  level from then on (the fault is reported once, and latches the supervisor's stop).
  ``spike`` and ``step`` are sensor faults for the supervisor;
* ``stuck``     — a pressure output bit-identical for more than ``stuck_time_s`` while its ram
  moved more than ``stuck_motion_m`` (a live transducer's noise and load change move it);
* ``not_assemblable`` — a valid stroke for which the linkage cannot be assembled (joint angle
  NaN from `kinematics.geometry.joint_angle_linkage`).

Nothing here raises: garbage (NaN, ±inf, wrong types inside the tuples) gives invalid signals
with a reason. Values on the tick path are plain floats.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

from kinematics.geometry import joint_angle_linkage
from kinematics.machine import Machine

from .types import CYLINDER_NAMES, BoolTriple, Measurement, Triple

_NAN3: Triple = (math.nan, math.nan, math.nan)
_FALSE3: BoolTriple = (False, False, False)


@dataclass(frozen=True, slots=True)
class SensingConfig:
    """Limits of the sensor checks (frozen; built once, outside the loop).

    Parameters
    ----------
    machine : kinematics.Machine
        Cylinder areas and strokes, linkage for the joint angles.
    control_period_s : float
        Nominal period between `convert` calls, s (the stale limit is counted in these).
    max_pressure_rate_pa_per_s : float
        ṗ_max, Pa/s. Default 200 MPa/s: a chamber of V ≈ 5 L under β ≈ 1.4 GPa fed by
        Q ≈ 0.7 L/s (≈ 40 L/min) rises at β·Q/V ≈ 200 MPa/s.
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
    length_margin_m : float
        Tolerance beyond the stroke ends for the range check, m.
    max_length_rate_m_per_s : float
        L̇_max, m/s; no excavator cylinder moves faster than ~0.5 m/s.
    length_noise_m : float
        Allowance added to the stroke rate limit, m.
    """

    machine: Machine
    control_period_s: float = 0.001
    max_pressure_rate_pa_per_s: float = 200e6
    pressure_noise_pa: float = 2e6
    stale_periods: int = 3
    stuck_time_s: float = 0.05
    stuck_motion_m: float = 0.002
    length_margin_m: float = 0.02
    max_length_rate_m_per_s: float = 1.0
    length_noise_m: float = 0.005
    # derived once for the tick: per cylinder (lowest, highest plausible length, A_cap, A_rod)
    _cyl: tuple[tuple[float, float, float, float], ...] = field(init=False, repr=False, compare=False, default=())

    def __post_init__(self) -> None:
        for name in (
            "control_period_s",
            "max_pressure_rate_pa_per_s",
            "stuck_time_s",
            "max_length_rate_m_per_s",
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{name}: must be a finite number > 0, got {v!r}")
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


class _Channel(NamedTuple):
    """What the checks remember of one signal (internal; a NamedTuple: immutable, and cheap to
    build nine times a tick)."""

    last: float = math.nan  # last accepted value (Pa or m), NaN before the first
    last_stamp_s: float = math.nan  # its stamp
    raw: float = math.nan  # last raw output (V or m), for the stuck check
    raw_since_s: float = math.nan  # stamp since which ``raw`` has been bit-identical
    length_at_raw_m: float = math.nan  # the ram length when ``raw`` was first seen
    rejected: float = math.nan  # the value held back by a pending jump, NaN if none


_FRESH = _Channel()
_CAP_NAMES = tuple(f"{n}.cap" for n in CYLINDER_NAMES)
_ROD_NAMES = tuple(f"{n}.rod" for n in CYLINDER_NAMES)
_LENGTH_NAMES = tuple(f"{n}.length" for n in CYLINDER_NAMES)


class SensingState(NamedTuple):
    """Memory of the checks between ticks (immutable; `sensing_init` builds the first).

    ``cap``, ``rod``, ``length`` hold one `_Channel` per cylinder; ``stamp_s`` is the last
    stamp seen and ``repeats`` how many consecutive ticks it has not advanced.
    """

    stamp_s: float = math.nan
    repeats: int = 0
    cap: tuple[_Channel, _Channel, _Channel] = (_FRESH, _FRESH, _FRESH)
    rod: tuple[_Channel, _Channel, _Channel] = (_FRESH, _FRESH, _FRESH)
    length: tuple[_Channel, _Channel, _Channel] = (_FRESH, _FRESH, _FRESH)


def sensing_init() -> SensingState:
    """The state before the first measurement."""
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
    reasons : tuple of str
        One entry per invalid signal, e.g. ``"bucket.cap: wire_break (0.05 V < 0.20 V)"``.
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
    reasons: tuple[str, ...]


def _num(v: object) -> float:
    """``v`` as a plain float (numpy scalars converted), NaN if it is not a real number (no raise)."""
    if type(v) is float:
        return v
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        try:
            return float(v)  # numpy scalars
        except Exception:  # noqa: BLE001 - garbage in, NaN out
            return math.nan
    return float(v)


def _as3(seq: object) -> tuple:
    """``seq`` as a 3-tuple of whatever it holds, ``None`` where it has no entry (no raise)."""
    if type(seq) is tuple and len(seq) == 3:
        return seq
    out = []
    for i in range(3):
        try:
            out.append(seq[i])  # type: ignore[index]
        except Exception:  # noqa: BLE001
            out.append(None)
    return tuple(out)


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
    if last != last or not stamp > last_t:  # first value, or no time has passed
        return "ok", _Channel(value, stamp, raw, raw_since_s, length_at_raw_m), math.nan
    pending = ch.rejected == ch.rejected  # a jump is waiting for this sample
    # |Δx| ≤ ẋ_max·Δt + noise, Δt since the last accepted value
    limit = rate * (stamp - last_t) + noise
    back = abs(value - last)
    accepted = _Channel(value, stamp, raw, raw_since_s, length_at_raw_m)
    if not pending:
        if back <= limit:
            return "ok", accepted, limit
        return "jump", _Channel(last, last_t, raw, raw_since_s, length_at_raw_m, value), limit
    # the sample after a jump: a glitch if it came back (over two periods the bound alone would
    # also pass a step smaller than twice the one-period bound, so the nearer level decides)
    if back <= limit and back <= abs(value - ch.rejected):
        return "spike", accepted, limit
    return "step", accepted, limit


def _pressure(
    cfg: SensingConfig,
    ch: _Channel,
    name: str,
    v_raw: object,
    valid: object,
    cal: object,
    stamp: float,
    fresh: bool,
    length_now: float,
) -> tuple[float, _Channel, str | None]:
    """One pressure signal → (Pa or NaN, new channel, reason or None)."""
    v = v_raw if type(v_raw) is float else _num(v_raw)
    if valid is not True or not v - v == 0.0:  # missing, NaN or ±inf
        return math.nan, ch, f"{name}: missing ({v_raw!r})"
    try:
        lo, hi = cal.v_wire_break, cal.v_short  # type: ignore[union-attr]
        # p = (v − v0) · p_fs / (v_fs − v0)  (PressureCalibration.to_pa, inlined)
        p = (v - cal.v_zero) * cal.full_scale_pa / (cal.v_full - cal.v_zero)  # type: ignore[union-attr]
    except Exception:  # noqa: BLE001
        return math.nan, ch, f"{name}: missing (no calibration)"
    if not fresh:
        # a repeated stamp carries no new information: keep the memory as it is
        if ch.last == ch.last and lo <= v <= hi:
            return ch.last, ch, None
        return math.nan, ch, f"{name}: missing (repeated sample)"
    if v < lo:
        return math.nan, ch, f"{name}: wire_break ({v:.2f} V < {lo:.2f} V)"
    if v > hi:
        return math.nan, ch, f"{name}: short ({v:.2f} V > {hi:.2f} V)"
    # stuck-check memory: since when the raw output has been bit-identical, and where the ram was
    if v == ch.raw:
        raw_since, length_at_raw = ch.raw_since_s, ch.length_at_raw_m
        if stamp - raw_since > cfg.stuck_time_s and abs(length_now - length_at_raw) > cfg.stuck_motion_m:
            return (
                math.nan,
                ch,
                f"{name}: stuck ({v:.4f} V for {stamp - raw_since:.3f} s > {cfg.stuck_time_s:.3f} s"
                f" while the ram moved {abs(length_now - length_at_raw) * 1e3:.1f} mm)",
            )
    else:
        raw_since, length_at_raw = stamp, length_now
    last = ch.last
    verdict, ch, limit = _rate_check(
        ch, p, stamp, cfg.max_pressure_rate_pa_per_s, cfg.pressure_noise_pa, v, raw_since, length_at_raw
    )
    if verdict == "ok":
        return p, ch, None
    if verdict == "jump":
        return math.nan, ch, f"{name}: jump (|Δp| = {abs(p - last) / 1e6:.2f} MPa > {limit / 1e6:.2f} MPa)"
    if verdict == "step":
        return math.nan, ch, f"{name}: step (stays {abs(p - last) / 1e6:.2f} MPa from {last / 1e6:.2f} MPa > {limit / 1e6:.2f} MPa)"
    return p, ch, f"{name}: spike (returned to {p / 1e6:.2f} MPa after a jump)"


def convert(config: SensingConfig, state: SensingState, measurement: Measurement) -> tuple[SensedSample, SensingState]:
    """Validate one measurement and convert it to pressures, ram forces and joint angles.

    Parameters
    ----------
    config : SensingConfig
    state : SensingState
        From `sensing_init` or the previous call.
    measurement : Measurement

    Returns
    -------
    sample : SensedSample
    state : SensingState

    Never raises; see the module docstring for the checks and their reasons.
    """
    m = config.machine
    cyl = config._cyl
    lk = m.linkage
    q_ref = m.q_ref
    reasons: list[str] = []
    stamp = _num(getattr(measurement, "stamp_s", math.nan))
    # stale: the stamp does not advance (or goes back, or is not a number)
    fresh = stamp == stamp and not stamp <= state.stamp_s
    repeats = 0 if fresh else state.repeats + 1
    new_stamp = stamp if fresh else state.stamp_s
    if not fresh and repeats > config.stale_periods:
        reasons.append(
            f"all: stale (stamp {stamp!r} s not advancing for {repeats} periods > {config.stale_periods})"
        )
        sample = SensedSample(stamp, _NAN3, _NAN3, _NAN3, _NAN3, _NAN3, _FALSE3, _FALSE3, _FALSE3, _FALSE3, True, tuple(reasons))
        return sample, SensingState(new_stamp, repeats, state.cap, state.rod, state.length)

    cap_v = _as3(getattr(measurement, "cap_v", None))
    rod_v = _as3(getattr(measurement, "rod_v", None))
    len_m = _as3(getattr(measurement, "length_m", None))
    cap_valid = _as3(getattr(measurement, "cap_valid", None))
    rod_valid = _as3(getattr(measurement, "rod_valid", None))
    len_valid = _as3(getattr(measurement, "length_valid", None))
    cap_cal = _as3(getattr(measurement, "cap_cal", None))
    rod_cal = _as3(getattr(measurement, "rod_cal", None))

    lengths = [math.nan, math.nan, math.nan]
    q = [math.nan, math.nan, math.nan]
    length_ch = list(state.length)
    raw_len = [math.nan, math.nan, math.nan]
    for i in range(3):
        name = _LENGTH_NAMES[i]
        raw = len_m[i]
        x = raw if type(raw) is float else _num(raw)
        raw_len[i] = x
        if len_valid[i] is not True or not x - x == 0.0:  # missing, NaN or ±inf
            reasons.append(f"{name}: missing ({raw!r})")
            continue
        lo, hi = cyl[i][0], cyl[i][1]
        if x < lo:
            reasons.append(f"{name}: out_of_range ({x:.4f} m < {lo:.4f} m)")
            continue
        if x > hi:
            reasons.append(f"{name}: out_of_range ({x:.4f} m > {hi:.4f} m)")
            continue
        if fresh:
            last = length_ch[i].last
            lc = length_ch[i]
            verdict, ch, limit = _rate_check(
                lc, x, stamp, config.max_length_rate_m_per_s, config.length_noise_m,
                lc.raw, lc.raw_since_s, lc.length_at_raw_m,
            )
            length_ch[i] = ch
            if verdict == "jump":
                reasons.append(f"{name}: jump (|ΔL| = {abs(x - last) * 1e3:.1f} mm > {limit * 1e3:.1f} mm)")
                continue
            if verdict == "step":
                reasons.append(f"{name}: step (stays {abs(x - last) * 1e3:.1f} mm from {last:.4f} m > {limit * 1e3:.1f} mm)")
                continue
            if verdict == "spike":
                reasons.append(f"{name}: spike (returned to {x:.4f} m after a jump)")
        # Hemami eq. (11)–(25): stroke → joint angle, branch nearest the reference pose
        qi = joint_angle_linkage(lk, i, x, q_ref[i])
        if qi != qi:
            reasons.append(f"{name}: not_assemblable ({x:.4f} m)")
            continue
        lengths[i] = x
        q[i] = qi

    p_cap = [math.nan, math.nan, math.nan]
    p_rod = [math.nan, math.nan, math.nan]
    cap_ch = list(state.cap)
    rod_ch = list(state.rod)
    for i in range(3):
        # the stuck check wants the ram's travel: use the raw stroke when it is a number
        lnow = lengths[i] if lengths[i] == lengths[i] else raw_len[i]
        p, cap_ch[i], r = _pressure(
            config, cap_ch[i], _CAP_NAMES[i], cap_v[i], cap_valid[i], cap_cal[i], stamp, fresh, lnow
        )
        p_cap[i] = p
        if r is not None:
            reasons.append(r)
        p, rod_ch[i], r = _pressure(
            config, rod_ch[i], _ROD_NAMES[i], rod_v[i], rod_valid[i], rod_cal[i], stamp, fresh, lnow
        )
        p_rod[i] = p
        if r is not None:
            reasons.append(r)

    # f = n·(p_cap·A_cap − p_rod·A_rod)  (ARCHITECTURE.md; NaN propagates)
    f = (
        p_cap[0] * cyl[0][2] - p_rod[0] * cyl[0][3],
        p_cap[1] * cyl[1][2] - p_rod[1] * cyl[1][3],
        p_cap[2] * cyl[2][2] - p_rod[2] * cyl[2][3],
    )
    cap_ok = (p_cap[0] == p_cap[0], p_cap[1] == p_cap[1], p_cap[2] == p_cap[2])
    rod_ok = (p_rod[0] == p_rod[0], p_rod[1] == p_rod[1], p_rod[2] == p_rod[2])
    sample = SensedSample(
        stamp_s=stamp,
        p_cap_pa=(p_cap[0], p_cap[1], p_cap[2]),
        p_rod_pa=(p_rod[0], p_rod[1], p_rod[2]),
        length_m=(lengths[0], lengths[1], lengths[2]),
        ram_force_n=f,
        q_rad=(q[0], q[1], q[2]),
        cap_ok=cap_ok,
        rod_ok=rod_ok,
        length_ok=(q[0] == q[0], q[1] == q[1], q[2] == q[2]),
        force_ok=(cap_ok[0] and rod_ok[0], cap_ok[1] and rod_ok[1], cap_ok[2] and rod_ok[2]),
        stale=False,
        reasons=tuple(reasons),
    )
    new_state = SensingState(
        new_stamp,
        repeats,
        (cap_ch[0], cap_ch[1], cap_ch[2]),
        (rod_ch[0], rod_ch[1], rod_ch[2]),
        (length_ch[0], length_ch[1], length_ch[2]),
    )
    return sample, new_state


__all__ = ["SensedSample", "SensingConfig", "SensingState", "convert", "sensing_init"]
