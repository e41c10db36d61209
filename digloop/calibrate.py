"""Calibration from a free-motion run: ``digloop excite``, ``digloop calibrate`` and the fit of a log.

``digloop excite -o LOG`` records a scripted free-motion run in the simulator (the arm moving in
the air through its range, no soil: `digloop.excitation`); ``digloop calibrate LOG --machine
FILE -o CALIB`` identifies from such a log — by linear least squares (`kinematics.identify`:
the model, the filters, the weighting) — what the force estimator needs and a machine file gets
only approximately right: the gravity of boom, stick and bucket (mass × CoG, lumped), their
inertia, and each cylinder's seal friction, and writes them as a calibration file
(`controller.calibration`: the format and how it is applied). ``digloop dig --calibration
CALIB`` digs with it.

This module holds the commands and the glue between a log and a calibration:
`read_free_motion_log` reads a log for `kinematics.identify.fit_arrays`, `calibrate_log` fits it
and builds the `controller.calibration.Calibration`.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np

import kinematics as K
from controller.calibration import Calibration, calibration_from_fit
from kinematics.identify import (
    CUTOFF_HZ, GRAVITY_KEYS, INERTIA_KEYS, JOINTS, STICTION_BAND_M_S, WINDOW_S, CalibrationError, Fit, fit_arrays,
)

from . import excitation
from ._args import seed as _seed_arg
from .excitation import EXCITE_DURATION_S, EXCITE_MAX_DURATION_S, EXCITE_MIN_DURATION_S


def read_free_motion_log(path: str | Path, machine: K.Machine):
    """The time, strokes and pressures (Pa) of a log for `fit_arrays` (`digloop.offline.read_log`:
    CSV or Parquet, Pa or V columns). A run log (`runlog`) must be of ``machine`` and
    not of a dig (the soil loads the bucket there).

    Returns
    -------
    tuple
        ``(time_s, lengths_m, p_cap_pa, p_rod_pa)``, arrays of shape (N,) and (N, 3).

    Raises
    ------
    CalibrationError
        For a log of another machine, of a dig, or of an excitation shorter than
        `digloop.excitation.EXCITE_MIN_DURATION_S`; `digloop.offline.LogError` for a log that
        cannot be read (naming file, column and row).
    """
    from . import offline
    from runlog import table_meta

    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"{path}: no such file")
    log = offline.read_log(path)
    if path.suffix.lower() == ".parquet":
        import pyarrow.parquet as pq

        schema = pq.read_schema(path)
        meta = table_meta(schema.empty_table())
        if meta.get("machine") not in (None, machine.name):
            raise CalibrationError(f"{path}: machine: the log was recorded on {meta['machine']!r}, not {machine.name!r}")
        if meta.get("format") == "digloop-runlog" and meta.get("run") != "excitation" and "summary" in meta:
            raise CalibrationError(f"{path}: a dig's run log (the soil loads the bucket): a calibration needs a "
                                   f"free-motion run (digloop excite)")
        length = (meta.get("excitation") or {}).get("duration_s") if meta.get("run") == "excitation" else None
        if isinstance(length, (int, float)) and length < EXCITE_MIN_DURATION_S:
            raise CalibrationError(f"{path}: an excitation of {length:g} s: a calibration needs one of at least "
                                   f"{EXCITE_MIN_DURATION_S:g} s (digloop excite --duration)")
    cap, rod = log.cap, log.rod
    if log.pressure_unit == "V":
        cap = np.stack([machine.cap_cal[i].to_pa(log.cap[:, i]) for i in range(3)], axis=1)
        rod = np.stack([machine.rod_cal[i].to_pa(log.rod[:, i]) for i in range(3)], axis=1)
    return log.time_s, log.lengths_m, cap, rod


def calibrate_log(
    path: str | Path,
    machine: K.Machine,
    *,
    cutoff_hz: float = CUTOFF_HZ,
    window_s: float = WINDOW_S,
    stiction_band_m_s: float = STICTION_BAND_M_S,
    date: str | None = None,
) -> tuple[Calibration, Fit]:
    """Calibrate ``machine`` from the free-motion log at ``path`` (`kinematics.identify`).

    Parameters
    ----------
    path : str or pathlib.Path
        The log (`read_free_motion_log`).
    machine : kinematics.Machine
        The nominal machine the log was recorded on.
    cutoff_hz, window_s, stiction_band_m_s : float
        The fit's settings (`fit_arrays`).
    date : str, optional
        When it was fitted (ISO 8601); default now (UTC).

    Returns
    -------
    calibration : Calibration
    fit : Fit
        The fit behind it (all 18 parameters and their covariance).

    Raises
    ------
    CalibrationError
        For a log that does not excite what is identified, or does not fit the model (the
        message names the file and what is missing); `digloop.offline.LogError` for a log that
        cannot be read.
    """
    t, L, pc, pr = read_free_motion_log(path, machine)
    fit = fit_arrays(machine, t, L, pc, pr, cutoff_hz=cutoff_hz, window_s=window_s, stiction_band_m_s=stiction_band_m_s,
                     source=str(path))
    return calibration_from_fit(fit, machine, str(path), date), fit


# ---------------------------------------------------------------------------------------------
# The command line: ``digloop excite`` and ``digloop calibrate``


def add_parsers(subparsers) -> None:
    """Register ``excite`` and ``calibrate`` on a CLI's subparsers (``digloop.cli.build_parser``).

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        What ``ArgumentParser.add_subparsers`` returned.
    """
    from ._args import add_out, number

    p = subparsers.add_parser("excite", help="a scripted free-motion run in the simulator, for a calibration",
                              description="Drive the simulated arm through its range in the air (multi-sine ram-length "
                                          "references, the controller's servo loops) and record the run log a "
                                          "calibration is fitted to.")
    p.add_argument("--scenario", default="free_motion",
                   help="scenario with the soil disabled (default: free_motion)")
    p.add_argument("--machine", help="machine TOML file or shipped machine name (default: the scenario's)")
    p.add_argument("--seed", type=_seed_arg, help="replaces the scenario's seed (an integer from 0 to 2³² − 1)")
    p.add_argument("--duration", type=number(EXCITE_MIN_DURATION_S, EXCITE_MAX_DURATION_S, "seconds"),
                   default=EXCITE_DURATION_S,
                   help=f"simulated seconds, {EXCITE_MIN_DURATION_S:g} (the shortest a calibration takes) to "
                        f"{EXCITE_MAX_DURATION_S:g} (default: {EXCITE_DURATION_S:g})")
    add_out(p, "the run log to write (.parquet)", required=True, old="--output")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.set_defaults(func=cmd_excite)
    p = subparsers.add_parser("calibrate", help="gravity, inertia and seal friction from a free-motion log",
                              description="Identify the mass × CoG lumps, inertia and cylinder friction (Coulomb + "
                                          "viscous) from a free-motion log by least squares, with their "
                                          "uncertainties, and write them as a calibration file (TOML).")
    p.add_argument("log", help="the free-motion log: a run log of digloop excite, or a .csv/.parquet log of "
                               "strokes and pressures (digloop estimate's columns)")
    p.add_argument("--machine", help="machine TOML file or shipped machine name (default: the log's, else the "
                                     "embedded default)")
    add_out(p, "the calibration file to write (.toml)", required=True, old="--output")
    p.add_argument("--json", action="store_true", help="print the calibration as one JSON object")
    p.set_defaults(func=cmd_calibrate)


def cmd_excite(args: argparse.Namespace) -> int:
    """Run ``digloop excite``: 0 on success; 2 with one line on stderr for a bad scenario,
    machine or output.

    Parameters
    ----------
    args : argparse.Namespace
        ``scenario``, ``machine``, ``seed``, ``duration``, ``out``, ``quiet``, ``json`` (`add_parsers`).
    """
    from tqdm import tqdm

    from sim.scenario import ScenarioError, load_scenario

    from ._args import fail, out_file_error
    from runlog.jsonout import dumps
    from runlog import write_run_log

    out = Path(args.out)
    if (e := out_file_error(args.out)) is not None:
        return fail(e)
    try:
        sc = load_scenario(args.scenario)
        excitation.check_free_motion(sc)  # before the progress bar: a bad scenario is one line
        m = None if args.machine is None else K.find_machine(args.machine)
        source = args.machine if args.machine is not None else (sc.machine if isinstance(sc.machine, str) else str(sc.machine))
        with tqdm(total=args.duration, desc="excitation", unit="s", disable=args.quiet or args.json) as bar:
            table, s = excitation.run_excitation(sc, m, args.seed, args.duration, machine_source=source, progress=bar.update)
        write_run_log(table, out)
    except (ScenarioError, CalibrationError, K.MachineError) as e:
        return fail(e)
    except OSError as e:
        return fail(ValueError(f"-o/--out: cannot write {str(out)!r} ({e.strerror or e})"))
    if args.json:
        print(dumps({**s._asdict(), "output": str(out)}))
        return 0
    end = "stopped by the supervisor: " + ", ".join(s.stop_reasons) if s.stopped else "done"
    print(f"excite: scenario {s.scenario}, machine {s.machine}, seed {s.seed} — {end} at t = {s.duration_s:.1f} s "
          f"({s.wall_s:.1f} s wall); run log {out}")
    for i, j in enumerate(JOINTS):
        print(f"  {j:<7} range {s.range_frac[i] * 100:5.1f} % of the joint's, fastest {s.speed_max_m_s[i] * 1e3:4.0f} mm/s, "
              f"tracking RMS {s.tracking_rms_m[i] * 1e3:4.1f} mm")
    print(f"next: digloop calibrate {out} -o CALIB.toml")
    return 0


def _log_machine_source(log: str) -> str | None:
    """The shipped name or file of the machine a run log was recorded on, if it says."""
    if Path(log).suffix.lower() != ".parquet" or not Path(log).is_file():
        return None
    import pyarrow as pa
    import pyarrow.parquet as pq

    from runlog import table_meta

    try:
        return table_meta(pq.read_schema(log).empty_table()).get("machine_source")
    except (OSError, pa.ArrowException):  # an unreadable file is read_log's to report
        return None


def cmd_calibrate(args: argparse.Namespace) -> int:
    """Run ``digloop calibrate``: 0 on success; 2 with one line on stderr for a log that cannot
    be read or calibrated from, a bad machine or output.

    Parameters
    ----------
    args : argparse.Namespace
        ``log``, ``machine``, ``out``, ``json`` (`add_parsers`).
    """
    from . import offline
    from ._args import fail, out_file_error
    from runlog.jsonout import dumps

    out = Path(args.out)
    if (e := out_file_error(args.out)) is not None:
        return fail(e)
    t0 = time.perf_counter()
    try:
        m = K.find_machine(args.machine if args.machine is not None else _log_machine_source(args.log))
        cal, _ = calibrate_log(args.log, m)
        cal.save(out)
    except (CalibrationError, offline.LogError, K.MachineError) as e:
        return fail(e)
    except OSError as e:
        return fail(ValueError(f"-o/--out: cannot write {str(out)!r} ({e.strerror or e})"))
    wall = time.perf_counter() - t0
    if args.json:
        print(dumps({**dataclasses.asdict(cal), "output": str(out), "seconds": wall}))
        return 0
    _print_calibration(cal, out, wall)
    return 0


def _print_calibration(cal: Calibration, out: Path, wall: float) -> None:
    print(f"calibrate: {cal.samples} rows of {cal.log} (machine {cal.machine_name}) in {wall:.1f} s, "
          f"condition number {cal.condition_number:.0f}; written to {out}")
    print("  gravity (mass × CoG lumps, kg·m)")
    for k, v, s in zip(GRAVITY_KEYS, cal.gravity_kgm, cal.gravity_sigma_kgm):
        print(f"    {k:<15} {v:10.1f} ± {s:.1f}")
    print("  inertia about the joints (kg·m²)")
    for k, v, s in zip(INERTIA_KEYS, cal.inertia_kgm2, cal.inertia_sigma_kgm2):
        print(f"    {k:<15} {v:10.1f} ± {s:.1f}")
    print("  seal friction: Coulomb (N), viscous (N·s/m); residual RMS (N·m)")
    for i, j in enumerate(JOINTS):
        print(f"    {j:<7} {cal.coulomb_n[i]:8.0f} ± {cal.coulomb_sigma_n[i]:<6.0f} {cal.viscous_n_s_per_m[i]:9.0f} ± "
              f"{cal.viscous_sigma_n_s_per_m[i]:<7.0f} residual {cal.rms_residual_nm[i]:7.0f}")


__all__ = ["add_parsers", "calibrate_log", "cmd_calibrate", "cmd_excite", "read_free_motion_log"]
