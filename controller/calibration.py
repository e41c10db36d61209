"""The calibration file: an identified machine, written, read back checked, and applied.

A `Calibration` holds what `kinematics.identify` fitted to a free-motion log (the gravity lumps
β_g, the inertia β_J, the seal friction and the force offsets, each with its 1σ, and the fit's
figures); `calibration_from_fit` builds one from a `kinematics.identify.Fit`, `load_calibration`
reads one from its file and `Calibration.save` writes it. Applied, it yields the machine and the
seal friction the force estimator uses (`Calibration.machine`, `Calibration.friction`;
`controller.loop.ControllerConfig.build`'s ``calibration``). The log is recorded by ``digloop
excite`` (`digloop.excitation`) and fitted by ``digloop calibrate`` (`digloop.calibrate`).

File format (TOML, schema 1)
----------------------------
Written atomically (`envelope.store.atomic_write`), read with `load_calibration`, which checks
every key (unknown or missing keys, non-numbers, non-finite values, negative σ or friction,
non-positive inertia, another schema, and, given the machine, its name) and names the file and
the key; no pickle, no code. Each value has its 1σ beside it as ``<key>_sigma``::

    schema = 1
    machine = "20-t class backhoe (Caterpillar 320 figures)"   # Machine.name it was fitted for
    log = "runs/excite.parquet"                                # the free-motion log
    date = "2026-12-16T09:30:00Z"                              # when it was fitted (UTC)

    [gravity]                   # kg·m, mass × CoG lumps β_g (kinematics.identify), D-H body frames
    boom_mx_kgm = 15269.3
    boom_mx_kgm_sigma = 228.0
    boom_my_kgm = 324.4         # … and boom_my_kgm_sigma, stick_mx_kgm, stick_my_kgm,
                                # bucket_mx_kgm, bucket_my_kgm, each with its _sigma
    [inertia]                   # kg·m², β_J about each joint (distal masses at the next joint)
    boom_kgm2 = 76750.6         # … boom_kgm2_sigma, stick_kgm2(_sigma), bucket_kgm2(_sigma)

    [friction.boom]             # likewise [friction.stick], [friction.bucket]
    coulomb_n = 3442.7          # F_c, N (≥ 0)
    coulomb_n_sigma = 115.3
    viscous_n_s_per_m = 13816.0 # b, N·s/m (≥ 0)
    viscous_n_s_per_m_sigma = 1460.0

    [offset]                    # N, δ: the transducers' zero error as a ram force (diagnostic:
    boom_n = -265.0             #  identified so it does not bias the rest, not applied)
    boom_n_sigma = 2753.0       # … stick_n(_sigma), bucket_n(_sigma)

    [fit]
    samples = 68397             # regression rows used (all joints)
    condition_number = 158.7    # of the column-scaled weighted regressor
    boom_rms_nm = 479.5         # RMS residual per joint, N·m (stick_rms_nm, bucket_rms_nm)
    boom_inflation = 112.9      # κ per joint (stick_inflation, bucket_inflation)
    cutoff_hz = 5.0             # the settings of the fit
    window_s = 0.301
    stiction_band_m_s = 0.02

Applying it: `Calibration.machine` is the nominal machine with the boom, stick and bucket CoGs
moved so that its lumps equal the identified β_g (masses kept), and rotational inertias
(`MassModel.inertia_kgm2`) such that `kinematics.dynamics.Inertia.of` reproduces β_J;
`Calibration.friction` the three `CylinderFriction` (Coulomb + viscous). The controller uses
both in its force estimator only (`controller.loop.ControllerConfig.build`'s ``calibration``).
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from envelope.store import atomic_write
from kinematics.dynamics import Inertia
from kinematics.friction import CylinderFriction
from kinematics.identify import GRAVITY_KEYS, INERTIA_KEYS, JOINTS, N_RIGID_BODY, CalibrationError, Fit
from kinematics.machine import Machine, TextFileError, read_toml_file, with_mass_model

SCHEMA = 1
#: Largest calibration file `load_calibration` reads, bytes (one is ≈ 2 kB).
MAX_FILE_BYTES = 1024 * 1024
#: Largest magnitude of a calibration's numbers (SI; a 20-t machine's lumps are ≈ 1e4): beyond
#: it applying one (`Calibration.machine`: CoG², inertia) could overflow.
MAX_ABS_VALUE = 1e12

_FRICTION_KEYS = ("coulomb_n", "viscous_n_s_per_m")
_FIT_KEYS = ("samples", "condition_number", *(f"{j}_rms_nm" for j in JOINTS), *(f"{j}_inflation" for j in JOINTS),
             "cutoff_hz", "window_s", "stiction_band_m_s")
_TOP_KEYS = ("schema", "machine", "log", "date", "gravity", "inertia", "friction", "offset", "fit")
Triple = tuple[float, float, float]


def _finite(field: str, v: object, *, lo: float | None = None, strict: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"{field}: expected a number, got {v!r}")
    x = float(v)
    if not math.isfinite(x):
        raise ValueError(f"{field}: must be finite, got {v!r}")
    if abs(x) > MAX_ABS_VALUE:
        raise ValueError(f"{field}: must be within ±{MAX_ABS_VALUE:g}, got {v!r}")
    if lo is not None and (x <= lo if strict else x < lo):
        raise ValueError(f"{field}: must be {'>' if strict else '≥'} {lo:g}, got {v!r}")
    return x


@dataclass(frozen=True, slots=True)
class Calibration:
    """An identified machine (module docstring; SI). Build with `calibration_from_fit`
    (`digloop.calibrate.calibrate_log`: from a log) or `load_calibration`; apply with `machine`
    and `friction`.

    Parameters
    ----------
    machine_name : str
        `kinematics.Machine.name` of the machine it was fitted for.
    log : str
        The free-motion log it came from.
    date : str
        When it was fitted (ISO 8601, UTC).
    gravity_kgm, gravity_sigma_kgm : tuple of 6 float
        β_g (`GRAVITY_KEYS` order) and 1σ, kg·m.
    inertia_kgm2, inertia_sigma_kgm2 : tuple of 3 float
        β_J (`INERTIA_KEYS` order) and 1σ, kg·m² (β_J > 0).
    coulomb_n, coulomb_sigma_n : tuple of 3 float
        F_c per cylinder (boom, stick, bucket) and 1σ, N (≥ 0).
    viscous_n_s_per_m, viscous_sigma_n_s_per_m : tuple of 3 float
        b per cylinder and 1σ, N·s/m (≥ 0).
    offset_n, offset_sigma_n : tuple of 3 float
        δ per cylinder and 1σ, N (diagnostic, not applied).
    samples : int
        Regression rows used.
    condition_number : float
    rms_residual_nm : tuple of 3 float
        Per joint, N·m.
    inflation : tuple of 3 float
        κ per joint (≥ 1).
    cutoff_hz, window_s, stiction_band_m_s : float
        The settings of the fit.

    Raises
    ------
    ValueError
        If a value is not finite or out of range (the message names the field).
    """

    machine_name: str
    log: str
    date: str
    gravity_kgm: tuple[float, float, float, float, float, float]
    gravity_sigma_kgm: tuple[float, float, float, float, float, float]
    inertia_kgm2: Triple
    inertia_sigma_kgm2: Triple
    coulomb_n: Triple
    coulomb_sigma_n: Triple
    viscous_n_s_per_m: Triple
    viscous_sigma_n_s_per_m: Triple
    offset_n: Triple
    offset_sigma_n: Triple
    samples: int
    condition_number: float
    rms_residual_nm: Triple
    inflation: Triple
    cutoff_hz: float
    window_s: float
    stiction_band_m_s: float

    def __post_init__(self) -> None:
        for name in ("machine_name", "log", "date"):
            if not isinstance(getattr(self, name), str):
                raise ValueError(f"{name}: expected a string, got {getattr(self, name)!r}")
        sizes = {"gravity_kgm": 6, "gravity_sigma_kgm": 6}
        lows = {"gravity_sigma_kgm": 0.0, "inertia_kgm2": 0.0, "inertia_sigma_kgm2": 0.0, "coulomb_n": 0.0,
                "coulomb_sigma_n": 0.0, "viscous_n_s_per_m": 0.0, "viscous_sigma_n_s_per_m": 0.0, "offset_sigma_n": 0.0,
                "rms_residual_nm": 0.0, "inflation": 1.0}
        for name in ("gravity_kgm", "gravity_sigma_kgm", "inertia_kgm2", "inertia_sigma_kgm2", "coulomb_n",
                     "coulomb_sigma_n", "viscous_n_s_per_m", "viscous_sigma_n_s_per_m", "offset_n", "offset_sigma_n",
                     "rms_residual_nm", "inflation"):
            v = getattr(self, name)
            n = sizes.get(name, 3)
            if isinstance(v, (str, bytes)) or not hasattr(v, "__len__") or len(v) != n:
                raise ValueError(f"{name}: expected {n} numbers, got {v!r}")
            strict = name == "inertia_kgm2"
            object.__setattr__(self, name, tuple(_finite(f"{name}[{k}]", x, lo=lows.get(name), strict=strict)
                                                 for k, x in enumerate(v)))
        s = self.samples
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 1:
            raise ValueError(f"samples: expected an integer ≥ 1, got {s!r}")
        object.__setattr__(self, "samples", int(s))
        object.__setattr__(self, "condition_number", _finite("condition_number", self.condition_number, lo=1.0))
        object.__setattr__(self, "cutoff_hz", _finite("cutoff_hz", self.cutoff_hz, lo=0.0, strict=True))
        object.__setattr__(self, "window_s", _finite("window_s", self.window_s, lo=0.0, strict=True))
        object.__setattr__(self, "stiction_band_m_s", _finite("stiction_band_m_s", self.stiction_band_m_s, lo=0.0))

    # -- applying it

    @property
    def friction(self) -> tuple[CylinderFriction, CylinderFriction, CylinderFriction]:
        """The seal friction per cylinder (boom, stick, bucket): Coulomb + viscous
        (`kinematics.friction.CylinderFriction`, stiction = Coulomb, v_ε its default)."""
        return tuple(CylinderFriction(c, b) for c, b in zip(self.coulomb_n, self.viscous_n_s_per_m))  # type: ignore[return-value]

    def machine(self, nominal: Machine) -> Machine:
        """``nominal`` with the identified gravity and inertia (module docstring).

        The masses stay nominal; the boom, stick and bucket CoGs move so that the lumps equal
        β_g, and their rotational inertias about the CoGs (`MassModel.inertia_kgm2`) are set
        so that `kinematics.dynamics.Inertia.of` gives β_J. Those are effective values: with a
        nominal mass that is not the true one, the CoG that carries the lump is not the true CoG
        either, and the inertia about it may even come out negative; what the estimator uses,
        g(q) and M(q), is exactly what was identified (M is checked positive definite).

        Raises
        ------
        CalibrationError
            If ``nominal`` is not the machine the calibration was fitted for (by name), a body
            has no mass to carry its lump, or M(q) would not be positive definite somewhere in
            the joint range.
        """
        if nominal.name != self.machine_name:
            raise CalibrationError(f"machine: the calibration is for {self.machine_name!r}, not {nominal.name!r}")
        ms, lk = nominal.mass, nominal.linkage
        m1, m2, m3 = ms.boom_kg, ms.stick_kg, ms.bucket_kg
        for name, mk in zip(JOINTS, (m1, m2, m3)):
            if not mk > 0.0:
                raise CalibrationError(f"machine: the {name} has no mass in {nominal.name!r}: its CoG cannot carry the "
                                       f"identified gravity")
        g = self.gravity_kgm
        c1 = ((g[0] - (m2 + m3) * lk.a1) / m1, g[1] / m1)
        c2 = ((g[2] - m3 * lk.a2) / m2, g[3] / m2)
        c3 = (g[4] / m3, g[5] / m3)
        J = self.inertia_kgm2
        inertia = (
            J[0] - m1 * (c1[0] ** 2 + c1[1] ** 2) - (m2 + m3) * lk.a1 ** 2,
            J[1] - m2 * (c2[0] ** 2 + c2[1] ** 2) - m3 * lk.a2 ** 2,
            J[2] - m3 * (c3[0] ** 2 + c3[1] ** 2),
        )
        mass = dataclasses.replace(ms, boom_x=c1[0], boom_y=c1[1], stick_x=c2[0], stick_y=c2[1], bucket_x=c3[0],
                                   bucket_y=c3[1], inertia_kgm2=inertia)
        out = with_mass_model(nominal, mass)
        out = dataclasses.replace(out, source=f"{nominal.source} (calibrated: {self.log})" if nominal.source
                                  else f"calibrated: {self.log}")
        # M(q) = Sᵀ D(q2, q3) S must stay positive definite over the joint range
        from kinematics.dynamics import mass_matrix

        c = Inertia.of(out)
        for q2 in np.linspace(nominal.q_min[1], nominal.q_max[1], 13):
            for q3 in np.linspace(nominal.q_min[2], nominal.q_max[2], 13):
                if not np.linalg.eigvalsh(np.array(mass_matrix(c, (0.0, q2, q3))))[0] > 0.0:
                    raise CalibrationError(
                        f"inertia: the identified inertia ({', '.join(f'{v:.6g}' for v in J)} kg·m²) with the gravity "
                        f"lumps makes the mass matrix indefinite at q2 = {math.degrees(q2):.0f}°, q3 = {math.degrees(q3):.0f}°")
        return out

    # -- the file

    def to_toml(self) -> str:
        """The file's text (module docstring: file format)."""
        def num(v: float) -> str:
            return repr(float(v))

        def pair(key: str, v: float, s: float) -> list[str]:
            return [f"{key} = {num(v)}", f"{key}_sigma = {num(s)}"]

        lines = [
            "# digloop calibration (digloop.calibrate): identified from a free-motion log",
            f"schema = {SCHEMA}",
            f"machine = {json.dumps(self.machine_name, ensure_ascii=False)}",
            f"log = {json.dumps(self.log, ensure_ascii=False)}",
            f"date = {json.dumps(self.date)}",
            "",
            "[gravity]   # kg·m, mass × CoG lumps in the D-H body frames",
        ]
        for k, v, s in zip(GRAVITY_KEYS, self.gravity_kgm, self.gravity_sigma_kgm):
            lines += pair(k, v, s)
        lines += ["", "[inertia]   # kg·m², about each joint, the distal masses at the next joint"]
        for k, v, s in zip(INERTIA_KEYS, self.inertia_kgm2, self.inertia_sigma_kgm2):
            lines += pair(k, v, s)
        for i, j in enumerate(JOINTS):
            lines += ["", f"[friction.{j}]"]
            lines += pair("coulomb_n", self.coulomb_n[i], self.coulomb_sigma_n[i])
            lines += pair("viscous_n_s_per_m", self.viscous_n_s_per_m[i], self.viscous_sigma_n_s_per_m[i])
        lines += ["", "[offset]    # N, the transducers' zero error as a ram force (diagnostic, not applied)"]
        for i, j in enumerate(JOINTS):
            lines += pair(f"{j}_n", self.offset_n[i], self.offset_sigma_n[i])
        lines += ["", "[fit]", f"samples = {self.samples}", f"condition_number = {num(self.condition_number)}"]
        lines += [f"{j}_rms_nm = {num(v)}" for j, v in zip(JOINTS, self.rms_residual_nm)]
        lines += [f"{j}_inflation = {num(v)}" for j, v in zip(JOINTS, self.inflation)]
        lines += [f"cutoff_hz = {num(self.cutoff_hz)}", f"window_s = {num(self.window_s)}",
                  f"stiction_band_m_s = {num(self.stiction_band_m_s)}", ""]
        return "\n".join(lines)

    def save(self, path: str | Path) -> None:
        """Write the file atomically (`envelope.store.atomic_write`)."""
        text = self.to_toml().encode("utf-8")
        atomic_write(path, lambda f: f.write(text))


def calibration_from_dict(data: dict, src: str = "<calibration>") -> Calibration:
    """Build and check a `Calibration` from a parsed file (module docstring: file format).

    Raises
    ------
    CalibrationError
        Naming ``src`` and the dotted key: unknown or missing keys, wrong types, non-finite
        values, negative σ or friction, non-positive inertia, another schema.
    """
    def err(key: str, problem: str) -> CalibrationError:
        return CalibrationError(f"{src}: {key}: {problem}")

    def table(t: object, where: str, keys: tuple[str, ...]) -> dict:
        if not isinstance(t, dict):
            raise err(where, f"expected a table, got {t!r}")
        for k in t:
            if k not in keys:
                raise err(f"{where}.{k}" if where else k, f"unknown key (allowed: {', '.join(keys)})")
        for k in keys:
            if k not in t:
                raise err(f"{where}.{k}" if where else k, "missing")
        return t

    def number(t: dict, where: str, key: str, lo: float | None = None, strict: bool = False) -> float:
        try:
            return _finite(key, t[key], lo=lo, strict=strict)
        except ValueError as e:
            raise err(f"{where}.{key}", str(e).partition(": ")[2]) from None

    def valued(keys: tuple[str, ...]) -> tuple[str, ...]:
        return tuple(x for k in keys for x in (k, f"{k}_sigma"))

    table(data, "", _TOP_KEYS)
    schema = data["schema"]
    if isinstance(schema, bool) or schema != SCHEMA:
        raise err("schema", f"only schema {SCHEMA} is supported, got {schema!r}")
    for k in ("machine", "log", "date"):
        if not isinstance(data[k], str):
            raise err(k, f"expected a string, got {data[k]!r}")
    g = table(data["gravity"], "gravity", valued(GRAVITY_KEYS))
    gravity = tuple(number(g, "gravity", k) for k in GRAVITY_KEYS)
    gravity_s = tuple(number(g, "gravity", f"{k}_sigma", 0.0) for k in GRAVITY_KEYS)
    t = table(data["inertia"], "inertia", valued(INERTIA_KEYS))
    inertia = tuple(number(t, "inertia", k, 0.0, True) for k in INERTIA_KEYS)
    inertia_s = tuple(number(t, "inertia", f"{k}_sigma", 0.0) for k in INERTIA_KEYS)
    fr = table(data["friction"], "friction", JOINTS)
    fric = {}
    for j in JOINTS:
        where = f"friction.{j}"
        t = table(fr[j], where, valued(_FRICTION_KEYS))
        fric[j] = tuple(number(t, where, k, 0.0) for k in valued(_FRICTION_KEYS))
    off_keys = tuple(f"{j}_n" for j in JOINTS)
    t = table(data["offset"], "offset", valued(off_keys))
    offset = tuple(number(t, "offset", k) for k in off_keys)
    offset_s = tuple(number(t, "offset", f"{k}_sigma", 0.0) for k in off_keys)
    t = table(data["fit"], "fit", _FIT_KEYS)
    samples = t["samples"]
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise err("fit.samples", f"expected an integer ≥ 1, got {samples!r}")
    return Calibration(
        machine_name=data["machine"], log=data["log"], date=data["date"],
        gravity_kgm=gravity, gravity_sigma_kgm=gravity_s,  # type: ignore[arg-type]
        inertia_kgm2=inertia, inertia_sigma_kgm2=inertia_s,  # type: ignore[arg-type]
        coulomb_n=tuple(fric[j][0] for j in JOINTS), coulomb_sigma_n=tuple(fric[j][1] for j in JOINTS),  # type: ignore[arg-type]
        viscous_n_s_per_m=tuple(fric[j][2] for j in JOINTS),  # type: ignore[arg-type]
        viscous_sigma_n_s_per_m=tuple(fric[j][3] for j in JOINTS),  # type: ignore[arg-type]
        offset_n=offset, offset_sigma_n=offset_s,  # type: ignore[arg-type]
        samples=samples,
        condition_number=number(t, "fit", "condition_number", 1.0),
        rms_residual_nm=tuple(number(t, "fit", f"{j}_rms_nm", 0.0) for j in JOINTS),  # type: ignore[arg-type]
        inflation=tuple(number(t, "fit", f"{j}_inflation", 1.0) for j in JOINTS),  # type: ignore[arg-type]
        cutoff_hz=number(t, "fit", "cutoff_hz", 0.0, True),
        window_s=number(t, "fit", "window_s", 0.0, True),
        stiction_band_m_s=number(t, "fit", "stiction_band_m_s", 0.0),
    )


def load_calibration(path: str | Path, machine: Machine | None = None) -> Calibration:
    """Read a calibration file (module docstring: file format).

    Parameters
    ----------
    path : str or pathlib.Path
    machine : kinematics.Machine, optional
        If given, the calibration must be for it (by name), and must apply to it
        (`Calibration.machine`).

    Raises
    ------
    CalibrationError
        Naming the file and the key or line at fault (or the machine); a file larger than
        `MAX_FILE_BYTES` is refused while it is read.
    """
    path = Path(path)
    try:
        data = read_toml_file(path, MAX_FILE_BYTES, "calibration file")
    except TextFileError as e:
        raise CalibrationError(f"{path}: {e}") from None
    cal = calibration_from_dict(data, str(path))
    if machine is not None:
        try:
            cal.machine(machine)
        except CalibrationError as e:
            raise CalibrationError(f"{path}: {e}") from None
    return cal


def calibration_from_fit(fit: Fit, machine: Machine, log: str, date: str | None = None) -> Calibration:
    """The `Calibration` of a fit: friction that came out negative within 3σ of 0 is 0.

    Raises
    ------
    CalibrationError
        If a friction coefficient is negative beyond 3σ (the log does not fit the model), or
        the inertia does not apply to ``machine`` (`Calibration.machine`).
    """
    th, sd = fit.theta, fit.sigma
    fr = []
    for i, j in enumerate(JOINTS):
        vals = []
        for k, (word, unit) in enumerate((("Coulomb friction", "N"), ("viscous friction", "N·s/m"))):
            v, s = float(th[N_RIGID_BODY + 3 * i + k]), float(sd[N_RIGID_BODY + 3 * i + k])
            if v < 0.0:
                if v < -3.0 * s:
                    raise CalibrationError(
                        f"{log}: the {j} cylinder's {word} came out negative ({v:.4g} ± {s:.2g} {unit}): the log does "
                        f"not fit the free-motion model (soil, a probe or an end stop loading the arm?)")
                v = 0.0
            vals.append((v, s))
        fr.append(vals)
    if date is None:
        date = datetime.datetime.now(datetime.timezone.utc).replace(microsecond=0).isoformat().replace("+00:00", "Z")
    g = slice(0, 6)
    cal = Calibration(
        machine_name=machine.name, log=log, date=date,
        gravity_kgm=tuple(float(v) for v in th[g]), gravity_sigma_kgm=tuple(float(v) for v in sd[g]),  # type: ignore[arg-type]
        inertia_kgm2=tuple(float(v) for v in th[6:9]), inertia_sigma_kgm2=tuple(float(v) for v in sd[6:9]),  # type: ignore[arg-type]
        coulomb_n=tuple(f[0][0] for f in fr), coulomb_sigma_n=tuple(f[0][1] for f in fr),  # type: ignore[arg-type]
        viscous_n_s_per_m=tuple(f[1][0] for f in fr), viscous_sigma_n_s_per_m=tuple(f[1][1] for f in fr),  # type: ignore[arg-type]
        offset_n=tuple(float(th[N_RIGID_BODY + 3 * i + 2]) for i in range(3)),  # type: ignore[arg-type]
        offset_sigma_n=tuple(float(sd[N_RIGID_BODY + 3 * i + 2]) for i in range(3)),  # type: ignore[arg-type]
        samples=int(sum(fit.rows)), condition_number=fit.condition_number, rms_residual_nm=fit.rms_residual_nm,
        inflation=fit.inflation, cutoff_hz=fit.cutoff_hz, window_s=fit.window_s, stiction_band_m_s=fit.stiction_band_m_s,
    )
    try:
        cal.machine(machine)
    except CalibrationError as e:
        raise CalibrationError(f"{log}: {e}") from None
    return cal


__all__ = [
    "MAX_ABS_VALUE", "MAX_FILE_BYTES", "SCHEMA",
    "Calibration", "calibration_from_dict", "calibration_from_fit", "load_calibration",
]
