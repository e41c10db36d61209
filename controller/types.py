"""The message contract between a machine (simulated or real) and the controller.

These are the only types the simulator and the controller share (``docs/architecture.md``): a
`Measurement` comes out of `Machine.read`, a `Command` goes into `Machine.write`. They are built
and read every 1 ms tick, so they are plain frozen dataclasses over tuples of floats, with no
numpy and no validation in their plain constructors. Each is checked once where it crosses the
boundary: `Measurement.checked` on the way in (what an adapter of a real machine builds its
samples with), `Command.clipped` on the way out. Inside the tick a `Measurement` holds exactly
what its annotations say; a NaN is a missing value, not an error.

A measurement carries what the machine sends (volts, metres, flags), not how to read it: the
transducers' calibrations (`PressureCalibration`) are the machine's configuration
(`kinematics.Machine.cap_cal` / ``rod_cal``, the machine file's ``[sensors]`` table).

Cylinders are always three, in the order of `CYLINDER_NAMES` (index 0, 1, 2). Each has a
cap-side and a rod-side pressure transducer and a stroke (ram length) sensor.

A machine whose file says its joints are sensed as link angles (`kinematics.AngleSensors`,
the ``[angle_sensors]`` table) sends what its inclinometers or IMUs read instead of the
strokes: ``link_angle_rad`` (boom, stick, and the bucket joint's sensor on the body the file
names) and ``house_angle_rad`` where the house has one; the tick turns them into ram lengths
before its checks (`controller.link_angles`), and the strokes of such a measurement are not
read.

Link IMUs are optional and three at most, in the order of `IMU_NAMES`: on the boom, on the stick
and on the bucket linkage's rocker (real machines carry the bucket sensor on the linkage, not on
the wear part). Each gives its angular rate about the plane's normal (counter-clockwise
positive, the machine's convention) and the specific force f = a − g along its own x and y
axes (gravity included: a sensor at rest reads +9.81 m/s² along the world's up), with the time
the sample was taken; an IMU that is not fitted is NaN with its valid flag False.

`Reason` is the record every block uses to say why it did something (sensing, residual,
estimator, supervisor, envelope logic): decisions read its ``kind``, one word from
`REASON_KINDS`, people read its ``str``. The tick turns the sensor reasons into the fault kinds
of `FAULT_KINDS` (`controller.loop`), which the supervisor latches.
"""

from __future__ import annotations

import math
from math import isfinite
import numbers
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple, Protocol, runtime_checkable

from kinematics.machine import CYLINDER_NAMES, PressureCalibration

Triple = tuple[float, float, float]
BoolTriple = tuple[bool, bool, bool]

#: The bodies the link IMUs sit on, in the order of the IMU fields of `Measurement`.
IMU_NAMES = ("boom", "stick", "rocker")

_NAN3: Triple = (math.nan, math.nan, math.nan)
_FALSE3: BoolTriple = (False, False, False)


@dataclass(frozen=True, slots=True)
class Measurement:
    """One sample of all sensors, as the acquisition layer delivers it.

    Every field is always present: a missing value is NaN with its valid flag False. The valid
    flags say only what the acquisition layer itself knows (e.g. a sample that did not arrive);
    an out-of-range voltage (broken wire, short) or a frozen ``stamp_s`` is for the consumer to
    detect.

    Attributes
    ----------
    tick : int
        Index of the read that produced this measurement.
    stamp_s : float
        Time the samples were taken, s. A stale sample repeats an earlier stamp.
    cap_v, rod_v : tuple of 3 float
        Cap-side and rod-side transducer outputs, V, ordered boom, stick, bucket.
    length_m : tuple of 3 float
        Ram pin-to-pin lengths, m, as the stroke sensors deliver them.
    cap_valid, rod_valid, length_valid : tuple of 3 bool
        Whether each sample arrived.
    gyro_rad_s : tuple of 3 float
        Angular rate of each link IMU (`IMU_NAMES`) about the plane's normal, rad/s.
    accel_x_m_s2, accel_y_m_s2 : tuple of 3 float
        Specific force a − g along each IMU's own x and y axes, m/s².
    imu_stamp_s : tuple of 3 float
        Time each IMU's latest sample was taken, s (it lags ``stamp_s`` by the IMU's latency
        and sample period; a stale IMU repeats an earlier stamp).
    imu_valid : tuple of 3 bool
        Whether each IMU is fitted and its sample arrived.
    operator_stop : bool
        The machine's stop is on (an E-stop its adapter reads, `canbus`): the tick latches a
        safe stop with the ``operator_stop`` fault. `checked` fails safe: anything but False
        (or a numpy false) is a stop.
    link_angle_rad : tuple of 3 float
        What the joints' angle sensors read, rad, ordered boom, stick, bucket (pitch relative to
        gravity plus the mounting offset, `kinematics.AngleSensors`); NaN on a machine sensed by
        strokes.
    link_angle_valid : tuple of 3 bool
        Whether each angle sample arrived.
    house_angle_rad : float
        What the house's angle sensor reads, rad (NaN where none is fitted).
    house_angle_valid : bool
        Whether it arrived.

    The plain constructor trusts its input (the simulator builds it from floats); build from
    untrusted values with `checked`.
    """

    tick: int
    stamp_s: float
    cap_v: Triple
    rod_v: Triple
    length_m: Triple
    cap_valid: BoolTriple
    rod_valid: BoolTriple
    length_valid: BoolTriple
    gyro_rad_s: Triple = _NAN3
    accel_x_m_s2: Triple = _NAN3
    accel_y_m_s2: Triple = _NAN3
    imu_stamp_s: Triple = _NAN3
    imu_valid: BoolTriple = _FALSE3
    operator_stop: bool = False
    link_angle_rad: Triple = _NAN3
    link_angle_valid: BoolTriple = _FALSE3
    house_angle_rad: float = math.nan
    house_angle_valid: bool = False

    @classmethod
    def checked(cls, raw: object) -> Measurement:
        """``raw`` as a `Measurement` the tick can trust; never raises.

        Every value becomes a plain float (numpy scalars included) or NaN where it is not a
        real number, every flag a bool that is True only for ``True`` (or a numpy true), every
        triple exactly three entries (missing ones NaN / False); a ``raw`` that is not a
        `Measurement` at all, or a stamp that is not a number, gives a sample with nothing
        valid (the tick then stops the machine with a reason).

        Parameters
        ----------
        raw : object
            What the acquisition layer delivered (normally a `Measurement`).
        """
        if not isinstance(raw, Measurement):
            return cls(_int(getattr(raw, "tick", 0)), math.nan, _NAN3, _NAN3, _NAN3, _FALSE3, _FALSE3, _FALSE3)
        return cls(
            _int(raw.tick), _real(raw.stamp_s),
            _reals(raw.cap_v), _reals(raw.rod_v), _reals(raw.length_m),
            _flags(raw.cap_valid), _flags(raw.rod_valid), _flags(raw.length_valid),
            _reals(raw.gyro_rad_s), _reals(raw.accel_x_m_s2), _reals(raw.accel_y_m_s2),
            _reals(raw.imu_stamp_s), _flags(raw.imu_valid), not _false(raw.operator_stop),
            _reals(raw.link_angle_rad), _flags(raw.link_angle_valid), _real(raw.house_angle_rad),
            _true(raw.house_angle_valid),
        )

    def cap_pa(self, cal: Sequence[PressureCalibration]) -> Triple:
        """Cap-side pressures through the calibrations ``cal`` (one per cylinder), Pa (NaN
        stays NaN; validity not applied)."""
        v = self.cap_v
        return (cal[0].to_pa(v[0]), cal[1].to_pa(v[1]), cal[2].to_pa(v[2]))

    def rod_pa(self, cal: Sequence[PressureCalibration]) -> Triple:
        """Rod-side pressures through the calibrations ``cal`` (one per cylinder), Pa (NaN
        stays NaN; validity not applied)."""
        v = self.rod_v
        return (cal[0].to_pa(v[0]), cal[1].to_pa(v[1]), cal[2].to_pa(v[2]))


def _real(v: object) -> float:
    """``v`` as a plain float; NaN unless it is a real number (bools are not)."""
    if type(v) is float:
        return v
    if isinstance(v, bool) or not isinstance(v, numbers.Real):
        return math.nan
    return float(v)


def _int(v: object) -> int:
    if isinstance(v, bool) or not isinstance(v, numbers.Integral):
        return 0
    return int(v)


def _entries(seq: object) -> tuple[object, object, object]:
    """The first three entries of a tuple, list or 1-d array (``None`` where absent)."""
    if isinstance(seq, (tuple, list)) or (hasattr(seq, "ndim") and getattr(seq, "ndim", 0) == 1):
        items = list(seq)[:3]  # type: ignore[call-overload]
        return tuple(items + [None] * (3 - len(items)))  # type: ignore[return-value]
    return (None, None, None)


def _reals(seq: object) -> Triple:
    a, b, c = _entries(seq)
    return (_real(a), _real(b), _real(c))


def _flags(seq: object) -> BoolTriple:
    a, b, c = _entries(seq)
    return (_true(a), _true(b), _true(c))


def _true(v: object) -> bool:
    # a numpy boolean (numpy.bool_) counts as the bool it is; nothing else is a flag
    return v is True or (getattr(getattr(v, "dtype", None), "kind", "") == "b" and getattr(v, "ndim", 1) == 0 and bool(v))


def _false(v: object) -> bool:
    # the stop flag fails safe: only False (or a numpy false) is no stop
    return v is False or (getattr(getattr(v, "dtype", None), "kind", "") == "b" and getattr(v, "ndim", 1) == 0 and not bool(v))


def _clip_unit(u: float) -> float:
    """``u`` clipped to [−1, 1]; NaN becomes 0.0 (no motion)."""
    if u != u:
        return 0.0
    return -1.0 if u < -1.0 else (1.0 if u > 1.0 else float(u))


@dataclass(frozen=True, slots=True)
class Command:
    """Normalised valve commands for one tick.

    Attributes
    ----------
    tick : int
        Tick the command was computed for.
    valve : tuple of 3 float
        Valve commands in [−1, 1], ordered boom, stick, bucket; positive extends the cylinder.
        The plain constructor trusts its input; build from untrusted numbers with `clipped`.
    """

    tick: int
    valve: Triple

    @classmethod
    def clipped(cls, tick: int, valve: Sequence[float]) -> Command:
        """Command with each value clipped to [−1, 1] and NaN mapped to 0.0.

        Parameters
        ----------
        tick : int
            Tick the command was computed for.
        valve : sequence of 3 float
            Raw valve commands (any real values, NaN and ±inf allowed).

        Raises
        ------
        ValueError
            If ``valve`` does not have exactly 3 elements.
        """
        if len(valve) != 3:
            raise ValueError(f"valve: expected 3 values (boom, stick, bucket), got {len(valve)}")
        return cls(tick, (_clip_unit(valve[0]), _clip_unit(valve[1]), _clip_unit(valve[2])))

    @classmethod
    def stop(cls, tick: int) -> Command:
        """All valves closed (0.0)."""
        return cls(tick, (0.0, 0.0, 0.0))


class Reason(NamedTuple):
    """Why a block did something: where, what kind, and the figures (for people).

    Attributes
    ----------
    where : str
        The signal or part, e.g. ``"bucket.cap"``, ``"all"`` (the whole sample), ``"stick"``
        (a cylinder), ``"supervisor"``.
    kind : str
        What happened, one word a decision can read, from `REASON_KINDS`: ``"wire_break"``,
        ``"jump"``, ``"watchdog"``, ``"e_fence_floor"`` …
    detail : str
        The figures behind it, e.g. ``"0.05 V < 0.20 V"``.
    text : str
        The full sentence for people (`str` returns it); empty means ``"<where>: <kind> (<detail>)"``.
    """

    where: str
    kind: str
    detail: str = ""
    text: str = ""

    def __str__(self) -> str:
        if self.text:
            return self.text
        return f"{self.where}: {self.kind} ({self.detail})" if self.detail else f"{self.where}: {self.kind}"


@runtime_checkable
class Machine(Protocol):
    """What the controller talks to: the simulator's `SimMachine` or a real-machine adapter."""

    def read(self) -> Measurement:
        """Latest sample of all sensors."""
        ...

    def write(self, command: Command) -> None:
        """Apply valve commands until the next write."""
        ...


#: Every ``Reason.kind`` a block of the tick emits, with its meaning: one word (letters and
#: underscores) that a decision can compare. ``where`` says which signal or part: a transducer
#: ``"<cylinder>.<cap|rod>"``, a stroke ``"<cylinder>.length"``, an IMU ``"<body>.imu"``, the whole
#: sample ``"all"``, a cylinder or joint by name, ``"pressures"``, ``"estimator"``, ``"supervisor"``,
#: ``"safe stop"``, ``"envelope"``.
REASON_KINDS: dict[str, str] = {
    # the sensor checks (controller.sensing), per signal
    "missing": "no value: not valid, NaN or infinite, or a repeated sample",
    "wire_break": "transducer voltage below its live-zero band",
    "short": "transducer voltage above its span",
    "out_of_range": "a value the part cannot have (a pressure below vacuum or above relief, a stroke off its cylinder, an IMU beyond its range)",
    "stuck": "an output bit-identical for longer than a live signal can be",
    "jump": "a change faster than the physics allows: held back one sample, not yet a fault",
    "spike": "the value came back after a jump: a fault",
    "step": "the value stayed after a jump, with nothing to corroborate it: a fault",
    "load_step": "a step the other chambers moved with: a real load change, not a fault",
    "stale": "the sample's time stamp does not advance",
    "not_assemblable": "ram lengths with which the linkage cannot close",
    "operator_stop": "the machine reports its stop (an E-stop): a latched safe stop",
    # the valve-velocity residual (controller.residuals)
    "drift": "a stroke that disagrees with what the valves did",
    # the force estimator (controller.estimator)
    "implausible": "measurements the estimator's checks refuse (an IMU's parity or gyro bias, the carry's horizontal force or weight)",
    "non_finite": "an update that would leave NaN or infinity in the filter: dropped, the prediction kept",
    # the supervisor (controller.safety)
    "invalid_input": "NaN or infinite input: a safe stop",
    "watchdog": "no fresh sample within the watchdog time: a safe stop",
    "fault": "a latched safe stop for a fault of FAULT_KINDS",
    "clipped": "a valve command clipped to [-1, 1]",
    "stroke_end_margin": "a ram within its margin of a stroke end: motion towards it stopped",
    "joint_speed_limit": "a joint's predicted speed over its limit: the commands scaled down",
    "e_fence_floor": "the tool would cross the virtual floor within the look-ahead: the joints driving through it stopped",
    "e_fence_wall": "the tool would cross a virtual wall within the look-ahead: the joints driving through it stopped",
    # the envelope logic (controller.envelope_logic)
    "above": "the force rose over the band's upper edge: backing off, the cut raised",
    "resume": "a back-off ended: on along the path",
    "below": "the force fell under the band's lower edge: the cut deepened",
    "inside": "the force is back inside the band",
    "follow": "a back-off timed out with the bucket ahead of the path: the path moves on to it",
}

#: The fault kinds the tick makes of its reasons (`controller.loop`; ``operator_stop`` from the
#: machine's own flag, `Measurement.operator_stop`). The supervisor latches a safe stop for those
#: in its ``stop_faults`` (all but ``imu_sensor``, which degrades the estimate to the strokes' rates).
FAULT_KINDS: dict[str, str] = {
    "pressure_sensor": "a chamber-pressure transducer failed a check (or the carry check refused the pressures)",
    "length_sensor": "a stroke sensor failed a check, or drifts against the valves",
    "estimator_diverged": "the estimator's normalised innovation stayed above its 99.9 % bound",
    "imu_sensor": "a link IMU failed a check: the joint rates fall back to the strokes",
    "operator_stop": "the machine reports its stop (Measurement.operator_stop, e.g. the gateway's E-stop over CAN)",
}

def finite3(a: float, b: float, c: float) -> bool:
    """All three are finite (none NaN or ±inf): the tick's test of a triple."""
    return isfinite(a) and isfinite(b) and isfinite(c)


#: ``record(Cls, (f1, f2, …))`` builds the NamedTuple ``Cls`` from a tuple of its fields in
#: their order, without the generated ``__new__``: a third of the cost of a positional call and a
#: sixth of a keyword one (the tick builds dozens of records). Write one field per line with its
#: name beside it; off the tick, build records by keyword.
record = tuple.__new__

__all__ = ["CYLINDER_NAMES", "IMU_NAMES", "BoolTriple", "Command", "Machine", "Measurement", "PressureCalibration", "Reason", "Triple", "record", "finite3", "REASON_KINDS", "FAULT_KINDS"]
