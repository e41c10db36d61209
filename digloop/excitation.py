"""The free-motion excitation: a scripted run of the simulated arm in the air, for a calibration.

``digloop excite`` records it (`digloop.calibrate`: the command line); ``digloop calibrate``
fits to its log what `kinematics.identify` identifies (gravity lumps, inertia, seal friction:
what a log must excite is in that module's docstring) and writes the calibration file
(`controller.calibration`). Its errors are `kinematics.identify.CalibrationError`.

`run_excitation` drives the simulator with the controller's tick itself (`controller.loop.step`,
with its sensor checks, servo loops, residual, force estimator, fault rule and supervisor; no
virtual floor: the soil is off), whose path block follows the design instead of a dig plan
(`controller.path`, ``reference``), along multi-sine ram-length references: per cylinder a sweep of
one period over the run (±28 % of the stroke about its middle: the range) plus three faster
sines at harmonics no other cylinder uses (accelerations, and speeds in both directions at many
levels), with random phases from the seed, all within 15–85 % of each stroke and the peak ram
speed within half the valve's (`EXCITE_SPEED_FRAC`). The references start from rest (a 3 s
raised-cosine fade-in). The loop runs at the sensors' sample period (1 ms: every sample is
recorded). The run is recorded as a standard run log (`runlog`, every column; ``mode``
and ``phase`` are ``"excite"``, ``s`` the fraction of the run done) whose metadata has
``run = "excitation"``, the references' design (``excitation``) and the run's summary
(``excitation_summary``).
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

import kinematics as K
from kinematics.identify import JOINTS, CalibrationError

if TYPE_CHECKING:
    from controller.loop import ControllerConfig
    from sim.plant import SimMachine
    from sim.scenario_records import Scenario

#: length of the excitation run, s (simulated)
EXCITE_DURATION_S = 40.0
#: the shortest excitation a calibration takes, s: `excitation_design` holds the sweep to half
#: the speed budget, so a shorter run sweeps less of each stroke, and
#: `kinematics.identify.fit_arrays` wants `MIN_RANGE_FRAC` of every joint's range. Runs of 18 s
#: and more pass on both shipped machines (16 s leaves the default machine's bucket at 28 %);
#: tests/test_calibrate.py calibrates from one of this length. ``digloop excite`` refuses a
#: shorter ``--duration``, ``digloop calibrate`` a shorter excitation's log.
EXCITE_MIN_DURATION_S = 20.0
#: the longest, s: the run log is built in memory (≈ 6 MB per simulated second at the 1 ms
#: sample period: ≈ 1.8 GB) and 0.3 M rows stay well inside what the readers take
#: (`runlog.MAX_ROWS`, `digloop.offline.MAX_LOG_ROWS`)
EXCITE_MAX_DURATION_S = 300.0
#: peak planned ram speed, as a fraction of the valve's extending speed at full opening
EXCITE_SPEED_FRAC = 0.5
#: the strokes' band the references stay in, fractions of each stroke
EXCITE_STROKE_BAND = (0.15, 0.85)
#: harmonics of 1/duration per cylinder: a sweep (1) and three no other cylinder shares
EXCITE_HARMONICS = ((1, 3, 8, 17), (1, 5, 11, 19), (1, 6, 13, 23))
#: amplitude of the sweep, fraction of the stroke
EXCITE_SWEEP_FRAC = 0.28
#: raised-cosine fade-in of the references, s
EXCITE_FADE_S = 3.0


class ExcitationDesign(NamedTuple):
    """Multi-sine ram-length references (module docstring).

    L_i(t) = c_i + d_i(0) + e(t) (d_i(t) − d_i(0)),  d_i(t) = Σ_k a_ik sin(2π n_ik t / T + φ_ik),
    e(t) the fade-in from 0 to 1 over ``fade_s``.

    Attributes
    ----------
    duration_s : float
        T, s.
    harmonics : tuple of 3 tuples of int
        n_ik per cylinder.
    amplitude_m : tuple of 3 tuples of float
        a_ik, m.
    phase_rad : tuple of 3 tuples of float
        φ_ik, rad.
    centre_m : tuple of 3 float
        c_i, m.
    fade_s : float
    """

    duration_s: float
    harmonics: tuple[tuple[int, ...], ...]
    amplitude_m: tuple[tuple[float, ...], ...]
    phase_rad: tuple[tuple[float, ...], ...]
    centre_m: tuple[float, float, float]
    fade_s: float

    def reference(self, t_s: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Ram-length references L (m) and their rates L̇ (m/s) at ``t_s``."""
        T, tf = self.duration_s, self.fade_s
        u = min(max(t_s / tf, 0.0), 1.0) if tf > 0.0 else 1.0
        e = 0.5 - 0.5 * math.cos(math.pi * u)
        de = 0.5 * math.pi / tf * math.sin(math.pi * u) if 0.0 < u < 1.0 else 0.0
        L, Ld = [], []
        for i in range(3):
            d0 = d = dd = 0.0
            for n, a, ph in zip(self.harmonics[i], self.amplitude_m[i], self.phase_rad[i]):
                w = 2.0 * math.pi * n / T
                d0 += a * math.sin(ph)
                d += a * math.sin(w * t_s + ph)
                dd += a * w * math.cos(w * t_s + ph)
            L.append(self.centre_m[i] + d0 + e * (d - d0))
            Ld.append(de * (d - d0) + e * dd)
        return (L[0], L[1], L[2]), (Ld[0], Ld[1], Ld[2])

    def as_dict(self) -> dict:
        return {k: (list(map(list, v)) if k in ("harmonics", "amplitude_m", "phase_rad") else v)
                for k, v in self._asdict().items()}


def excitation_design(m: K.Machine, duration_s: float = EXCITE_DURATION_S, seed: int = 0) -> ExcitationDesign:
    """The references of `run_excitation` for machine ``m`` (module docstring), phases from ``seed``.

    Per cylinder: the sweep's amplitude is `EXCITE_SWEEP_FRAC` of the stroke (or less, in a run
    so short that it would take more than half the speed budget), the three faster sines share
    the rest of the speed budget (`EXCITE_SPEED_FRAC` of the valve's extending
    speed, the supervisor's joint-speed limit allowing) equally; then the whole deviation is
    scaled down, if need be, until the reference stays within `EXCITE_STROKE_BAND` and under
    the speed budget on a 10 ms grid.
    """
    from controller.safety import SafetyConfig

    if isinstance(duration_s, bool) or not isinstance(duration_s, (int, float)) or not (
            EXCITE_MIN_DURATION_S <= duration_s <= EXCITE_MAX_DURATION_S):
        raise CalibrationError(f"duration_s: must be a number of seconds from {EXCITE_MIN_DURATION_S:g} to "
                               f"{EXCITE_MAX_DURATION_S:g} (a calibration needs {EXCITE_MIN_DURATION_S:g}), got {duration_s!r}")
    safety = SafetyConfig.for_machine(m)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 7]))
    lo_f, hi_f = EXCITE_STROKE_BAND
    grid = np.arange(0.0, duration_s + 1e-9, 0.01)
    amps, phases, centres = [], [], []
    for i, c in enumerate(m.cylinders):
        # the slowest ram speed a joint-speed limit allows over the band (shortest moment arm)
        arm = min(abs(K.moment_arms(m, _q_at_length(m, i, c.length_min_m + f * c.stroke_m))[i])
                  for f in np.linspace(lo_f, hi_f, 15))
        v_plan = min(EXCITE_SPEED_FRAC * safety.valve_speed_mps[i], 0.6 * safety.joint_speed_max_radps[i] * arm)
        ws = [2.0 * math.pi * n / duration_s for n in EXCITE_HARMONICS[i]]
        a = [EXCITE_SWEEP_FRAC * c.stroke_m]
        if a[0] * ws[0] > 0.5 * v_plan:
            a[0] = 0.5 * v_plan / ws[0]
        rest = (v_plan - a[0] * ws[0]) / (len(ws) - 1)
        a += [rest / w for w in ws[1:]]
        ph = rng.uniform(0.0, 2.0 * math.pi, len(ws))
        # this cylinder's sines on all three channels, about 0: its range and speeds on the grid
        design = ExcitationDesign(duration_s, (EXCITE_HARMONICS[i],) * 3, (tuple(a),) * 3, (tuple(ph),) * 3,
                                  (0.0, 0.0, 0.0), EXCITE_FADE_S)
        ref = np.array([design.reference(t) for t in grid])  # (n, 2, 3)
        x, xd = ref[:, 0, i], ref[:, 1, i]
        k = min(1.0, (hi_f - lo_f) * c.stroke_m / max(x.max() - x.min(), 1e-12), v_plan / max(np.abs(xd).max(), 1e-12))
        a = [v * k for v in a]
        amps.append(tuple(a))
        phases.append(tuple(float(p) for p in ph))
        centres.append(c.length_min_m + 0.5 * (lo_f + hi_f) * c.stroke_m - 0.5 * k * (x.max() + x.min()))
    return ExcitationDesign(float(duration_s), EXCITE_HARMONICS, tuple(amps), tuple(phases), tuple(centres),
                            EXCITE_FADE_S)


def _q_at_length(m: K.Machine, i: int, length: float) -> tuple[float, float, float]:
    """The reference pose with joint i at the angle of ram length ``length``."""
    from kinematics.geometry import joint_angle_linkage

    q = list(m.q_ref)
    q[i] = joint_angle_linkage(m.linkage, i, length, m.q_ref[i])
    return (q[0], q[1], q[2])


class ExcitationSummary(NamedTuple):
    """What `run_excitation` did (SI).

    Attributes
    ----------
    scenario, machine : str
    seed : int
    duration_s : float
        Simulated time run, s.
    stopped : bool
        The supervisor stopped the machine (a latched fault): the log ends there.
    stop_reasons : tuple of str
    tracking_rms_m : tuple of 3 float
        RMS ram-length tracking error per cylinder, m.
    range_frac : tuple of 3 float
        Fraction of each joint's range covered.
    speed_max_m_s : tuple of 3 float
        Fastest ram speed reached per cylinder, m/s (from the strokes: 20 ms means, 50 ms apart).
    wall_s : float
        Wall time of the run, s.
    """

    scenario: str
    machine: str
    seed: int
    duration_s: float
    stopped: bool
    stop_reasons: tuple[str, ...]
    tracking_rms_m: tuple[float, float, float]
    range_frac: tuple[float, float, float]
    speed_max_m_s: tuple[float, float, float]
    wall_s: float


def check_free_motion(sc) -> None:
    """Raise `CalibrationError` if scenario ``sc`` is no place for an excitation: the soil
    enabled, or probes (the arm must move in the air, without an external wrench)."""
    if sc.soil.enabled:
        raise CalibrationError(f"{sc.name}: the soil is enabled: an excitation moves the arm in the air "
                               f"(use free_motion, or a scenario with [soil] enabled = false)")
    if sc.probes:
        raise CalibrationError(f"{sc.name}: the scenario has probes: an excitation needs free motion (no external wrench)")



class _Rig(NamedTuple):
    """An excitation ready to run: the scenario, the machine, the design, the tick's config
    following it, and the plant at the design's start."""

    sc: Scenario
    m: K.Machine
    period: float  # of the loop and the log's rows, s
    design: ExcitationDesign
    cfg: ControllerConfig
    plant: SimMachine
    n_sub: int  # plant steps per tick


def _rig(scenario, machine: K.Machine | None, seed: int | None, duration_s: float,
         control_period_s: float | None) -> _Rig:
    """Load and check the scenario, design the references, and build the tick and the plant."""
    from controller.loop import ControllerConfig
    from sim.plant import SimMachine
    from sim.scenario import load_scenario
    from sim.scenario_records import Scenario

    from .design_cache import servo_gains
    from .experiment import scenario_machine

    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if seed is not None:
        sc = dataclasses.replace(sc, seed=seed)
    check_free_motion(sc)
    m = machine if machine is not None else scenario_machine(sc)
    period = sc.sensors.sample_period_s if control_period_s is None else control_period_s
    design = excitation_design(m, duration_s, sc.seed)
    # the tick itself, following the design instead of a dig plan (controller.path), with no
    # floor: the soil is off and the bucket may pass the ground
    cfg = dataclasses.replace(ControllerConfig.build(m, period, floor_y_m=-math.inf, servo=servo_gains(m, period)),
                              reference=design)
    l0, _ = design.reference(0.0)
    q0 = tuple(_q_at_length(m, i, l0[i])[i] for i in range(3))
    plant = SimMachine(sc, m, q0=q0)
    n_sub = round(period / plant.dt_s)
    if n_sub < 1 or abs(n_sub * plant.dt_s - period) > 1e-9:
        raise CalibrationError(f"{sc.name}: control period {period} s is not a whole multiple of the plant step {plant.dt_s} s")
    return _Rig(sc, m, period, design, cfg, plant, n_sub)


def _drive(rig: _Rig, duration_s: float, progress):
    """Run the tick on the plant for ``duration_s`` or until the supervisor latches a fault:
    the recorder of the run and the controller's last state."""
    from controller.loop import controller_init, step
    from runlog import RunLogRecorder

    cfg, plant, n_sub = rig.cfg, rig.plant, rig.n_sub
    ticks = max(1, round(duration_s / rig.period))
    per_second = max(1, round(1.0 / rig.period))
    rec = RunLogRecorder(terrain_every=ticks)
    state = controller_init(cfg)
    for k in range(ticks):
        cmd, state, info = step(cfg, state, plant.read())
        plant.write(cmd)
        rec(info, plant)
        if state.safety.latched:
            break
        plant.advance(n_sub)
        if progress is not None and (k + 1) % per_second == 0:
            progress(1.0)
    return rec, state


def _summary(rig: _Rig, table, safety, wall0: float) -> ExcitationSummary:
    """The run's summary from its record: truth for the range, strokes (20 ms means) for the speeds."""
    sc, m, period = rig.sc, rig.m, rig.period
    col = {n: table.column(n).to_numpy(zero_copy_only=False) for n in table.column_names}
    rng_q = np.array(m.q_max) - np.array(m.q_min)
    q_true = np.stack([col[f"true_{j}_q_rad"] for j in JOINTS], axis=1)
    lengths_all = np.stack([col[f"{j}_length_m"] for j in JOINTS], axis=1)
    refs = np.stack([col[f"ref_{j}_length_m"] for j in JOINTS], axis=1)
    err = refs - lengths_all
    err = err[np.isfinite(err).all(1)]
    k = max(1, round(0.02 / period))
    lag = max(1, round(0.05 / period))
    v_max = []
    for i in range(3):
        x = lengths_all[:, i]
        x = np.convolve(np.where(np.isfinite(x), x, np.nanmean(x)), np.ones(k) / k, mode="valid")
        v_max.append(float(np.max(np.abs(x[lag:] - x[:-lag])) / (lag * period)) if x.size > lag else 0.0)
    return ExcitationSummary(
        sc.name, m.name, sc.seed, rig.plant.time_s, safety.latched, safety.latch_reasons,
        tuple(float(v) for v in np.sqrt(np.mean(err**2, axis=0))) if err.size else (math.nan,) * 3,
        tuple(float(v) for v in (q_true.max(0) - q_true.min(0)) / rng_q),
        tuple(v_max), time.perf_counter() - wall0)


def run_excitation(scenario="free_motion", machine: K.Machine | None = None, seed: int | None = None,
                   duration_s: float = EXCITE_DURATION_S, machine_source: str | None = None,
                   control_period_s: float | None = None, progress=None):
    """Run the scripted free-motion excitation (module docstring) and record it.

    Parameters
    ----------
    scenario : str or path-like or sim.scenario.Scenario
        A scenario with the soil disabled and no probes (default: the shipped ``free_motion``).
    machine : kinematics.Machine, optional
        Default: the scenario's.
    seed : int, optional
        Replaces the scenario's seed (sensor noise, and the references' phases).
    duration_s : float
        Simulated time, s.
    machine_source : str, optional
        The machine's shipped name or file, recorded in the log.
    control_period_s : float, optional
        Period of the loop and of the log's rows, s; default the sensors' sample period (every
        sample is recorded: the fit's precision grows with the samples, and a dig's 10 ms
        control period would use a tenth of them).
    progress : callable, optional
        Called with 1.0 after each simulated second (e.g. a progress bar's ``update``).

    Returns
    -------
    table : pyarrow.Table
        The run log (`runlog`), ``run = "excitation"`` in its metadata.
    summary : ExcitationSummary

    Raises
    ------
    CalibrationError
        If the scenario has the soil enabled or probes (the arm must move in the air).
    sim.scenario.ScenarioError
        If the scenario does not load.
    """
    wall0 = time.perf_counter()
    rig = _rig(scenario, machine, seed, duration_s, control_period_s)
    rec, state = _drive(rig, duration_s, progress)
    sc, m = rig.sc, rig.m
    summary = _summary(rig, rec.table({"scenario": sc.name, "machine": m.name, "seed": sc.seed}), state.safety, wall0)
    meta = {"scenario": sc.name, "machine": m.name, "machine_source": machine_source, "seed": sc.seed,
            "control_period_s": rig.period, "envelope": None, "run": "excitation", "excitation": rig.design.as_dict(),
            "excitation_summary": summary._asdict()}
    return rec.table(meta), summary


__all__ = [
    "EXCITE_DURATION_S", "EXCITE_FADE_S", "EXCITE_HARMONICS", "EXCITE_MAX_DURATION_S", "EXCITE_MIN_DURATION_S",
    "EXCITE_SPEED_FRAC", "EXCITE_STROKE_BAND", "EXCITE_SWEEP_FRAC",
    "ExcitationDesign", "ExcitationSummary", "check_free_motion", "excitation_design", "run_excitation",
]
