"""Sensor models and fault injection: true chamber pressures and ram lengths → `Measurement`.

Each cylinder has a cap-side and a rod-side ratiometric pressure transducer and a stroke sensor
(``docs/sources.md``, "Sensors"). One sample of a pressure channel is

    y_k = a y_{k−1} + w₀ p_{k−1} + w₁ p_k                      first-order lag τ ẏ = p − y,
    a = exp(−Δt/τ),  w₁ = 1 − τ(1 − a)/Δt,  w₀ = 1 − a − w₁     exact for p linear over Δt
    v   = v_zero + (y_k + b + σ_p n_k) · (v_full − v_zero) / p_fs
    out = q(clip(v, 0, v_max)),  q(v) = lsb · round(v / lsb),  lsb = supply_v / 2^bits

with ``b`` a fixed per-run offset drawn uniformly in ±``offset_frac``·p_fs, σ_p =
``noise_frac``·p_fs and n_k standard normal; v_max is the top ADC code. A stroke channel is
``res · round((L + σ_L n_k) / res)`` (no lag). The first sample starts the lag settled on its
input.

Faults (`Fault`) act on the analog signal or on the digitised sample, in this order:
``drift`` and ``spike`` add to the analog signal before clipping and quantisation; then
``stuck`` < ``short`` < ``wire_break`` < ``dropout`` each replace the sample (a later one in that
list wins when two overlap); ``stale`` finally repeats the whole previous `Measurement`,
``stamp_s`` included. A fault is active for ``start_s ≤ t < start_s + duration_s``; a window
shorter than one sample period is widened to one period so that it hits exactly one sample.

The link IMUs (``SensorSettings.imu``) are modelled in `sim.imu`; the faults on their signals
(``gyro``, ``accel``, ``imu``) act there, on the IMU samples; ``stale`` repeats their fields too.
`SensorModel.sample` only copies an `sim.imu.ImuReading` into the `Measurement`.

Random numbers come from ``numpy.random.default_rng(seed)`` split into three independent
streams (offsets, measurement noise, fault noise) and are drawn in blocks. Every sample consumes
the same number of measurement-noise draws whatever faults are active, so a run with faults
shows the same noise on its healthy channels as the same run without them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from controller.types import CYLINDER_NAMES, IMU_NAMES, Measurement
from kinematics.machine import PressureCalibration
from sim.imu import ImuReading, ImuSettings
from sim._checks import finite as _check_finite
from sim._checks import number as _check_number
from sim._faults import TIME_EPS_S as _TIME_EPS_S
from sim._faults import FaultSlot

FAULT_KINDS = ("dropout", "stuck", "wire_break", "short", "spike", "drift", "stale")
FAULT_SIGNALS = ("cap", "rod", "length", "all", "gyro", "accel", "imu")
#: The signals of the link IMUs (`sim.imu`): a fault on them names its IMU with ``imu``.
IMU_SIGNALS = ("gyro", "accel", "imu")

# A broken wire floats near ground, a short sits near the supply (both beyond the 0.2 V / 4.8 V
# signal-range limits); they pick up a little noise and stay inside these bounds.
WIRE_BREAK_V = 0.05
SHORT_V = 4.95
FAULT_NOISE_V = 0.01
_WIRE_BREAK_BOUNDS_V = (0.0, 0.15)
_SHORT_BOUNDS_V = (4.85, 5.0)


_N_CHANNELS = 9  # cap 0–2, rod 3–5, length 6–8
_NOISE_BLOCK = _N_CHANNELS * 512  # measurement-noise draws per block: whole samples only
_FAULT_NOISE_BLOCK = 1024
_SIGNAL_CHANNEL0 = {"cap": 0, "rod": 3, "length": 6}
# Replacing faults in increasing precedence.
_REPLACE_ORDER = ("stuck", "short", "wire_break", "dropout")
_ALL_VALID = (True, True, True)

CalibrationTriple = tuple[PressureCalibration, PressureCalibration, PressureCalibration]


@dataclass(frozen=True, slots=True)
class SensorSettings:
    """How the sensors of one run behave (one sample rate for all of them but the IMUs).

    Parameters
    ----------
    full_scale_pa : tuple of 3 float
        Full scale of the cap- and rod-side transducers of each cylinder (boom, stick, bucket),
        Pa. Default 40e6: a 400 bar transducer on a 35 MPa machine.
    noise_frac : float
        Pressure noise, 1σ, as a fraction of full scale (0.005 = 0.5 % FS). ≥ 0.
    offset_frac : float
        Bound of the fixed per-run offset of each transducer, fraction of full scale; the
        offset is drawn uniformly in ±``offset_frac``·FS. ≥ 0.
    adc_bits : int
        ADC resolution over 0…``supply_v``; 1–24.
    supply_v : float
        Transducer supply and ADC range, V; outputs are clipped to it. > 0.
    lag_s : float
        Time constant of the transducers' first-order lag, s; 0 disables it. ≥ 0.
    length_noise_m : float
        Stroke sensor noise, 1σ, m. ≥ 0.
    length_resolution_m : float
        Stroke sensor resolution, m; 0 delivers unquantised lengths. ≥ 0.
    sample_period_s : float
        Period at which all sensors are sampled, s (the caller calls `SensorModel.sample` at
        this period; it is also the shortest fault window). > 0.
    imu : sim.imu.ImuSettings
        The link IMUs, at their own rate (`sim.imu`); default none fitted.

    Raises
    ------
    ValueError
        If a value is of the wrong type or out of range; the message names the field.
    """

    full_scale_pa: tuple[float, float, float] = (40e6, 40e6, 40e6)
    noise_frac: float = 0.005
    offset_frac: float = 0.005
    adc_bits: int = 12
    supply_v: float = 5.0
    lag_s: float = 0.002
    length_noise_m: float = 0.2e-3
    length_resolution_m: float = 0.1e-3
    sample_period_s: float = 0.001
    imu: ImuSettings = ImuSettings()

    def __post_init__(self) -> None:
        fs = self.full_scale_pa
        if isinstance(fs, (str, bytes)) or not isinstance(fs, Sequence) or len(fs) != 3:
            raise ValueError(f"full_scale_pa: expected 3 values (boom, stick, bucket), got {fs!r}")
        object.__setattr__(self, "full_scale_pa", tuple(
            _check_finite(f"full_scale_pa[{i}]", x, minimum=0.0, strict=True)
            for i, x in enumerate(fs)))
        for name in ("noise_frac", "offset_frac", "lag_s", "length_noise_m",
                     "length_resolution_m"):
            object.__setattr__(self, name, _check_finite(name, getattr(self, name), minimum=0.0))
        for name in ("supply_v", "sample_period_s"):
            object.__setattr__(self, name, _check_finite(name, getattr(self, name), minimum=0.0,
                                                         strict=True))
        bits = self.adc_bits
        if isinstance(bits, bool) or not isinstance(bits, int):
            raise ValueError(f"adc_bits: must be an integer, got {bits!r}")
        if not 1 <= bits <= 24:
            raise ValueError(f"adc_bits: must be in 1…24, got {bits!r}")
        if not isinstance(self.imu, ImuSettings):
            raise ValueError(f"imu: must be an ImuSettings, got {type(self.imu).__name__}")

    @property
    def lsb_v(self) -> float:
        """ADC quantisation step, V (``supply_v / 2**adc_bits``)."""
        return self.supply_v / (1 << self.adc_bits)

    def calibrations(self) -> tuple[CalibrationTriple, CalibrationTriple]:
        """Standard 0.5–4.5 V calibrations ``(cap_cal, rod_cal)`` for ``full_scale_pa``."""
        cals = tuple(PressureCalibration(fs) for fs in self.full_scale_pa)
        return cals, cals


def _cylinder_index(value: object) -> int | None:
    if value is None:
        return None
    if isinstance(value, str):
        if value not in CYLINDER_NAMES:
            raise ValueError(f"cylinder: must be one of {', '.join(CYLINDER_NAMES)} or 0–2, "
                             f"got {value!r}")
        return CYLINDER_NAMES.index(value)
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 2:
        raise ValueError(f"cylinder: must be one of {', '.join(CYLINDER_NAMES)} or 0–2, "
                         f"got {value!r}")
    return value


def _imu_index(value: object) -> int | None:
    if value is None:
        return None
    if isinstance(value, str) and value in IMU_NAMES:
        return IMU_NAMES.index(value)
    if not isinstance(value, str) and not isinstance(value, bool) and isinstance(value, int) \
            and 0 <= value <= 2:
        return value
    raise ValueError(f"imu: must be one of {', '.join(IMU_NAMES)} or 0–2, got {value!r}")


@dataclass(frozen=True, slots=True, kw_only=True)
class Fault:
    """One injected sensor fault.

    Parameters
    ----------
    kind : str
        One of `FAULT_KINDS`:

        - ``"dropout"``: the sample does not arrive: NaN and valid False.
        - ``"stuck"``: the sample holds ``value`` (V for cap/rod, m for length, rad/s for gyro,
          m/s² for accel: both axes), by default the sample delivered at the fault start.
        - ``"wire_break"``: the transducer output floats at ``WIRE_BREAK_V`` (< 0.2 V) ± noise.
        - ``"short"``: the output sits at ``SHORT_V`` (> 4.8 V) ± noise.
        - ``"spike"``: ``magnitude`` (V for cap/rod, m for length, rad/s for gyro, m/s² for
          accel: both axes) is added over the window.
        - ``"drift"``: ``magnitude``·(t − ``start_s``) is added (V/s, m/s, rad/s², m/s³).
        - ``"stale"``: the whole previous `Measurement` is repeated, its ``stamp_s`` frozen.
    start_s : float
        Start of the fault, s of simulation time; ≥ 0.
    duration_s : float
        Length of the window, s; > 0, ``math.inf`` for a permanent fault.
    signal : str
        ``"cap"``, ``"rod"``, ``"length"``, or ``"all"``: every signal of the cylinder(s)
        (cap and rod only for wire_break/short; not the IMUs). ``"stale"`` requires ``"all"``;
        ``"all"`` is rejected where ``value``/``magnitude`` carry units of one signal.
        `IMU_SIGNALS`: ``"gyro"``, ``"accel"`` (both axes) or ``"imu"`` (all three channels) of
        the link IMU(s) named by ``imu`` (dropout, stuck, spike, drift; ``"imu"`` takes no
        ``value``/``magnitude``); the window is compared with the IMU samples' times.
    cylinder : str or int or None
        ``"boom"``, ``"stick"``, ``"bucket"`` or 0–2, stored as the index; None for all three
        (the only choice for ``"stale"``). Not for the IMU signals.
    imu : str or int or None
        IMU signals only: ``"boom"``, ``"stick"``, ``"rocker"`` (`IMU_NAMES`) or 0–2, stored as
        the index; None for every fitted IMU.
    value : float or None
        ``"stuck"`` only.
    magnitude : float or None
        Required for ``"spike"`` and ``"drift"``, finite and non-zero; not allowed otherwise.

    Raises
    ------
    ValueError
        If a field is of the wrong type, out of range or does not fit the kind; the message
        names the field.
    """

    kind: str
    start_s: float
    duration_s: float = math.inf
    signal: str = "all"
    cylinder: int | str | None = None
    imu: int | str | None = None
    value: float | None = None
    magnitude: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"kind: must be one of {', '.join(FAULT_KINDS)}, got {self.kind!r}")
        if self.signal not in FAULT_SIGNALS:
            raise ValueError(f"signal: must be one of {', '.join(FAULT_SIGNALS)}, "
                             f"got {self.signal!r}")
        object.__setattr__(self, "cylinder", _cylinder_index(self.cylinder))
        object.__setattr__(self, "imu", _imu_index(self.imu))
        object.__setattr__(self, "start_s", _check_finite("start_s", self.start_s, minimum=0.0))
        duration = _check_number("duration_s", self.duration_s)
        if not duration > 0.0:
            raise ValueError(f"duration_s: must be > 0, got {self.duration_s!r}")
        object.__setattr__(self, "duration_s", duration)

        kind, signal = self.kind, self.signal
        if kind == "stale":
            if signal != "all":
                raise ValueError(f"signal: stale applies to the whole sample, must be 'all', "
                                 f"got {signal!r}")
            if self.cylinder is not None:
                raise ValueError("cylinder: stale applies to the whole sample; leave it unset")
        if kind in ("wire_break", "short") and signal not in ("cap", "rod", "all"):
            raise ValueError(f"signal: {kind} applies to a pressure transducer (cap, rod or "
                             f"all), got {signal!r}")
        if signal in IMU_SIGNALS:
            if self.cylinder is not None:
                raise ValueError(f"cylinder: an IMU fault (signal {signal!r}) names its IMU "
                                 f"with imu, not cylinder")
        elif self.imu is not None:
            raise ValueError(f"imu: only for the IMU signals ({', '.join(IMU_SIGNALS)}), "
                             f"not {signal!r}")
        one = ("needs one signal (gyro or accel), not 'imu'" if signal == "imu" else
               "needs one signal (cap, rod or length), not 'all'")
        if self.value is not None:
            if kind != "stuck":
                raise ValueError(f"value: only for kind 'stuck', not {kind!r}")
            if signal in ("all", "imu"):
                raise ValueError(f"value: {one}")
            object.__setattr__(self, "value", _check_finite("value", self.value))
        if kind in ("spike", "drift"):
            if self.magnitude is None:
                raise ValueError(f"magnitude: required for kind {kind!r}")
            if signal in ("all", "imu"):
                raise ValueError(f"magnitude: {one}")
            magnitude = _check_finite("magnitude", self.magnitude)
            if magnitude == 0.0:
                raise ValueError("magnitude: must be non-zero")
            object.__setattr__(self, "magnitude", magnitude)
        elif self.magnitude is not None:
            raise ValueError(f"magnitude: only for kinds 'spike' and 'drift', not {kind!r}")

    @property
    def end_s(self) -> float:
        """End of the window, s (exclusive)."""
        return self.start_s + self.duration_s

    def channels(self) -> tuple[int, ...]:
        """Sample channels it acts on: cap 0–2, rod 3–5, length 6–8 (empty for stale and the
        IMU signals)."""
        if self.kind == "stale" or self.signal in IMU_SIGNALS:
            return ()
        if self.signal == "all":
            signals = ("cap", "rod") if self.kind in ("wire_break", "short") else (
                "cap", "rod", "length")
        else:
            signals = (self.signal,)
        cylinders = range(3) if self.cylinder is None else (self.cylinder,)
        return tuple(_SIGNAL_CHANNEL0[s] + c for s in signals for c in cylinders)

    def imu_channels(self) -> tuple[int, ...]:
        """IMU channels it acts on, 3·imu + (0 gyro, 1 accel x, 2 accel y) with imu the index
        of `IMU_NAMES` (every IMU if ``imu`` is None); empty unless an IMU signal."""
        if self.signal not in IMU_SIGNALS:
            return ()
        parts = {"gyro": (0,), "accel": (1, 2), "imu": (0, 1, 2)}[self.signal]
        imus = range(3) if self.imu is None else (self.imu,)
        return tuple(3 * i + p for i in imus for p in parts)


class SensorModel:
    """Sensors of one run: turns true pressures and ram lengths into `Measurement` samples.

    Parameters
    ----------
    settings : SensorSettings
        Noise, offsets, lag, resolution and sample period.
    faults : sequence of Fault
        Faults to inject.
    seed : int
        Seed of ``numpy.random.default_rng``; ≥ 0.
    cap_cal, rod_cal : tuple of 3 PressureCalibration, optional
        Characteristics of the transducers, used to produce volts (the controller reads them
        with the machine's calibrations, `kinematics.Machine.cap_cal` / ``rod_cal``). Default:
        `SensorSettings.calibrations`. Their ``full_scale_pa`` must equal
        ``settings.full_scale_pa``.

    Raises
    ------
    ValueError
        On an invalid argument; the message names it.
    """

    def __init__(self, settings: SensorSettings, faults: Sequence[Fault] = (), seed: int = 0,
                 *, cap_cal: Sequence[PressureCalibration] | None = None,
                 rod_cal: Sequence[PressureCalibration] | None = None) -> None:
        if not isinstance(settings, SensorSettings):
            raise ValueError(f"settings: must be a SensorSettings, got {type(settings).__name__}")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed: must be an integer ≥ 0, got {seed!r}")
        default_cap, default_rod = settings.calibrations()
        cap = self._check_cals("cap_cal", default_cap if cap_cal is None else cap_cal, settings)
        rod = self._check_cals("rod_cal", default_rod if rod_cal is None else rod_cal, settings)
        faults = tuple(faults)
        for i, f in enumerate(faults):
            if not isinstance(f, Fault):
                raise ValueError(f"faults[{i}]: must be a Fault, got {type(f).__name__}")

        self._settings = settings
        self._faults = faults
        self._seed = seed
        self._cap_cal = cap
        self._rod_cal = rod
        cals = cap + rod

        offset_rng, noise_rng, fault_rng = np.random.default_rng(seed).spawn(3)
        draws = offset_rng.uniform(-1.0, 1.0, size=6)
        self._offset_pa = [float(d) * settings.offset_frac * c.full_scale_pa
                           for d, c in zip(draws, cals)]
        self._noise_rng = noise_rng
        self._fault_rng = fault_rng

        # Per pressure channel: volts = v_zero + (p + offset + σ·n) · gain
        self._v_zero = [c.v_zero for c in cals]
        self._gain_v_per_pa = [(c.v_full - c.v_zero) / c.full_scale_pa for c in cals]
        self._sigma_pa = [settings.noise_frac * c.full_scale_pa for c in cals]
        self._sigma_length_m = settings.length_noise_m
        self._res_m = settings.length_resolution_m
        self._inv_res = 1.0 / settings.length_resolution_m if settings.length_resolution_m else 0.0
        self._lsb_v = settings.lsb_v
        self._inv_lsb = 1.0 / self._lsb_v
        self._v_max = ((1 << settings.adc_bits) - 1) * self._lsb_v
        self._tau_s = settings.lag_s

        self._additive: list[FaultSlot] = []
        replace: list[FaultSlot] = []
        self._stale: list[tuple[float, float]] = []
        period = settings.sample_period_s
        for f in faults:
            end_s = f.start_s + max(f.duration_s, period)
            if f.kind == "stale":
                self._stale.append((f.start_s - _TIME_EPS_S, end_s - _TIME_EPS_S))
                continue
            for ch in f.channels():
                value = None if f.value is None else self._digitise(ch, f.value)
                slot = FaultSlot(f.kind, ch, f.start_s, end_s, value, f.magnitude or 0.0)
                (self._additive if f.kind in ("spike", "drift") else replace).append(slot)
        replace.sort(key=lambda s: _REPLACE_ORDER.index(s.kind))  # stable: list order in a kind
        self._replace = replace

        self._noise: list[float] = []
        self._k = 0
        self._fault_noise: list[float] = []
        self._fk = 0
        self._lag_pa: list[float] | None = None
        self._p_prev_pa: tuple[float, ...] = ()
        self._last_time_s = 0.0
        self._lag_dt_s = math.nan
        self._lag_weights = (0.0, 0.0, 1.0)
        self._out = [0.0] * _N_CHANNELS
        self._last: Measurement | None = None

    @staticmethod
    def _check_cals(name: str, cals: Sequence[PressureCalibration],
                    settings: SensorSettings) -> tuple[PressureCalibration, ...]:
        cals = tuple(cals)
        if len(cals) != 3:
            raise ValueError(f"{name}: expected 3 calibrations (boom, stick, bucket), "
                             f"got {len(cals)}")
        for i, c in enumerate(cals):
            if not isinstance(c, PressureCalibration):
                raise ValueError(f"{name}[{i}]: must be a PressureCalibration, "
                                 f"got {type(c).__name__}")
            if c.full_scale_pa != settings.full_scale_pa[i]:
                raise ValueError(f"{name}[{i}].full_scale_pa: must equal "
                                 f"settings.full_scale_pa[{i}] = {settings.full_scale_pa[i]!r}, "
                                 f"got {c.full_scale_pa!r}")
        return cals

    @property
    def settings(self) -> SensorSettings:
        return self._settings

    @property
    def faults(self) -> tuple[Fault, ...]:
        return self._faults

    @property
    def seed(self) -> int:
        return self._seed

    @property
    def cap_cal(self) -> tuple[PressureCalibration, ...]:
        return self._cap_cal

    @property
    def rod_cal(self) -> tuple[PressureCalibration, ...]:
        return self._rod_cal

    @property
    def offsets_pa(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """The drawn transducer offsets ``(cap, rod)``, Pa (ground truth, not for controllers)."""
        return tuple(self._offset_pa[:3]), tuple(self._offset_pa[3:])

    def _lag_coefficients(self, dt_s: float) -> tuple[float, float, float]:
        """``(a, w0, w1)`` of the lag update over ``dt_s`` (see the module docstring)."""
        tau = self._tau_s
        if tau == 0.0:
            return (0.0, 0.0, 1.0)
        if dt_s <= 0.0:  # time did not advance: hold
            return (1.0, 0.0, 0.0)
        x = dt_s / tau
        a = math.exp(-x)
        one_minus_a = -math.expm1(-x)
        w1 = 1.0 - one_minus_a / x
        return (a, one_minus_a - w1, w1)

    def _digitise(self, ch: int, x: float) -> float:
        """What the acquisition delivers for analog value ``x`` on channel ``ch``."""
        if ch >= 6:
            return round(x * self._inv_res) * self._res_m if self._res_m else x
        x = 0.0 if x < 0.0 else (self._v_max if x > self._v_max else x)
        return round(x * self._inv_lsb) * self._lsb_v

    def _fault_normal(self) -> float:
        if self._fk == len(self._fault_noise):
            self._fault_noise = self._fault_rng.standard_normal(_FAULT_NOISE_BLOCK).tolist()
            self._fk = 0
        z = self._fault_noise[self._fk]
        self._fk += 1
        return z

    def sample(self, tick: int, time_s: float, p_cap_pa: Sequence[float],
               p_rod_pa: Sequence[float], length_m: Sequence[float],
               imu: ImuReading | None = None) -> Measurement:
        """Sample all sensors at ``time_s``.

        Parameters
        ----------
        tick : int
            Read index, copied into the `Measurement`.
        time_s : float
            Simulation time of the sample, s; should increase from call to call (a repeated or
            earlier time holds the lag state).
        p_cap_pa, p_rod_pa : sequence of 3 float
            True cap- and rod-side chamber pressures, Pa (boom, stick, bucket).
        length_m : sequence of 3 float
            True ram pin-to-pin lengths, m.
        imu : sim.imu.ImuReading, optional
            The link IMUs' fields (`sim.imu.ImuModel.sample`, faults applied), copied into the
            `Measurement`; absent: no IMUs (NaN, valid False).

        Returns
        -------
        Measurement
            Volts clipped to the supply and quantised, lengths at the stroke resolution, with
            the active faults applied. A NaN input gives NaN with valid False.
        """
        out = self._out
        self._analogue(time_s, p_cap_pa, p_rod_pa, length_m, out)
        invalid = self._quantise(out)
        invalid = self._replace_faults(time_s, out) or invalid
        if self._stale and self._last is not None:
            for start_s, end_s in self._stale:
                if start_s <= time_s < end_s:
                    last = self._last
                    return Measurement(tick, last.stamp_s, last.cap_v, last.rod_v, last.length_m,
                                       last.cap_valid, last.rod_valid, last.length_valid,
                                       last.gyro_rad_s, last.accel_x_m_s2, last.accel_y_m_s2,
                                       last.imu_stamp_s, last.imu_valid)
        if invalid:
            ok = [x == x for x in out]
            cap_valid = (ok[0], ok[1], ok[2])
            rod_valid = (ok[3], ok[4], ok[5])
            length_valid = (ok[6], ok[7], ok[8])
        else:
            cap_valid = rod_valid = length_valid = _ALL_VALID
        if imu is None:
            m = Measurement(tick, time_s, (out[0], out[1], out[2]), (out[3], out[4], out[5]),
                            (out[6], out[7], out[8]), cap_valid, rod_valid, length_valid)
        else:
            m = Measurement(tick, time_s, (out[0], out[1], out[2]), (out[3], out[4], out[5]),
                            (out[6], out[7], out[8]), cap_valid, rod_valid, length_valid, *imu)
        self._last = m
        return m

    def _analogue(self, time_s: float, p_cap_pa: Sequence[float], p_rod_pa: Sequence[float],
                  length_m: Sequence[float], out: list[float]) -> None:
        """The transducers' analogue outputs into ``out``: the pressures through their lag, with
        zero offset, gain and noise (volts), the lengths with their noise (m), and the additive
        faults (spike, drift) active at ``time_s``."""
        p = (p_cap_pa[0], p_cap_pa[1], p_cap_pa[2], p_rod_pa[0], p_rod_pa[1], p_rod_pa[2])
        lag = self._lag_pa
        if lag is None:  # settled on the first input
            lag = self._lag_pa = list(p)
            self._p_prev_pa = p
        else:
            dt = time_s - self._last_time_s
            if dt != self._lag_dt_s:
                self._lag_dt_s = dt
                self._lag_weights = self._lag_coefficients(dt)
        a, w0, w1 = self._lag_weights
        p_prev = self._p_prev_pa
        self._p_prev_pa = p
        self._last_time_s = time_s

        k = self._k
        if k == len(self._noise):
            self._noise = self._noise_rng.standard_normal(_NOISE_BLOCK).tolist()
            k = 0
        self._k = k + _N_CHANNELS
        z = self._noise

        v_zero, gain, offset, sigma = self._v_zero, self._gain_v_per_pa, self._offset_pa, \
            self._sigma_pa
        for j in range(6):
            y = a * lag[j] + w0 * p_prev[j] + w1 * p[j]
            lag[j] = y
            out[j] = v_zero[j] + (y + offset[j] + sigma[j] * z[k + j]) * gain[j]
        sigma_l = self._sigma_length_m
        out[6] = length_m[0] + sigma_l * z[k + 6]
        out[7] = length_m[1] + sigma_l * z[k + 7]
        out[8] = length_m[2] + sigma_l * z[k + 8]

        for s in self._additive:
            if s.start_s <= time_s < s.end_s:
                if s.kind == "spike":
                    out[s.ch] += s.magnitude
                else:  # drift
                    out[s.ch] += s.magnitude * (time_s - s.t0_s)

    def _quantise(self, out: list[float]) -> bool:
        """The ADC in ``out``: volts clipped to the supply and quantised, lengths at the stroke
        resolution; True if a channel is NaN."""
        invalid = False
        inv_lsb, lsb, v_max = self._inv_lsb, self._lsb_v, self._v_max
        for j in range(6):
            v = out[j]
            if v != v:
                invalid = True
            else:
                out[j] = round((0.0 if v < 0.0 else (v_max if v > v_max else v)) * inv_lsb) * lsb
        if self._res_m:
            inv_res, res = self._inv_res, self._res_m
            for j in range(6, 9):
                x = out[j]
                if x != x:
                    invalid = True
                elif math.isfinite(x):
                    out[j] = round(x * inv_res) * res
        return invalid

    def _replace_faults(self, time_s: float, out: list[float]) -> bool:
        """The faults that replace a channel's reading (stuck, wire break, short, dropout) active
        at ``time_s``, in ``out``; True if one dropped a channel out."""
        invalid = False
        for s in self._replace:
            if s.start_s <= time_s < s.end_s:
                kind = s.kind
                if kind == "stuck":
                    if s.hold is None:
                        s.hold = out[s.ch] if s.value is None else s.value
                    out[s.ch] = s.hold
                elif kind == "wire_break":
                    lo, hi = _WIRE_BREAK_BOUNDS_V
                    v = WIRE_BREAK_V + FAULT_NOISE_V * self._fault_normal()
                    out[s.ch] = self._digitise(s.ch, lo if v < lo else (hi if v > hi else v))
                elif kind == "short":
                    lo, hi = _SHORT_BOUNDS_V
                    v = SHORT_V + FAULT_NOISE_V * self._fault_normal()
                    out[s.ch] = self._digitise(s.ch, lo if v < lo else (hi if v > hi else v))
                else:  # dropout
                    out[s.ch] = math.nan
                    invalid = True
        return invalid
