"""Campaigns: many closed-loop digs of one scenario, seeds S, S + 1, …, in a process pool.

`run_campaign` runs the digs (optionally with a force envelope), writes a run log per dig
(`runlog`, ``run_{seed:04d}.parquet``) and ``summary.json`` into the output folder,
and returns the summaries in seed order. The controller configuration is built once, not per
dig, with the servo design and the working range kept between runs (`digloop.design_cache`).
The runs are independent and seeded, so the results do not depend on the number of processes.

The summary (`summary_dict`; ``summary.json``, and what ``digloop dig --json`` prints for one
dig or many) is strict JSON — a figure a run does not have (NaN) is null — of one shape::

    {"format": "digloop-campaign", "version": 2,
     "scenario": NAME, "machine": NAME, "envelope": FILE or null, "calibration": FILE or null,
     "runs": [RUN, …],          # one per dig, in seed order
     "mean": {FIELD: number or null, …}}

``calibration`` is the calibration file the estimator used (`controller.calibration`). Each RUN
(`RUN_FIELDS`, in this order) has every figure of `digloop.experiment.DigSummary` but the
scenario and machine (they are the campaign's) and the controller tick's median and p99
(figures of the computer, not of the run; the text printout and the run log's summary have
them): ``seed``; ``finished``, ``stopped``; ``stop_reasons`` (the fault kinds that latched
the stop), ``stop_causes`` (the checks' reasons behind them, as text, e.g. ``"stick.cap:
wire_break (0.05 V < 0.20 V)"``), ``sensor_faults`` (``[time_s, "<where>: <kind>"]`` of each
fault the checks reported, first seen first); ``sim_time_s``, ``dig_time_s``; ``fill_frac``,
``fill_m3``, ``payload_kg`` (the simulator's), ``payload_est_kg`` and ``payload_sigma_kg``
(the estimator's weighing of the carried bucket and its σ; null for a run that never
carried), ``carried_s``; ``peak_digging_force_n``, ``peak_digging_force_est_n``,
``estimator_rms_error_n``, ``estimator_rms_error_frac``, ``direction_error_deg``;
``tracking_rms_m``, ``tracking_max_m``; ``safety_interventions``, ``intervention_reasons``;
``relief_time_s``, ``peak_cap_pressure_pa``; ``time_above_band_s``, ``time_below_band_s``,
``adjustments``, ``envelope`` (the file, or null); ``log`` (the run log's file name, or null
where no logs are kept). ``mean`` holds the numbers averaged over the runs that have them
(``finished`` and ``stopped`` as fractions; null where no run has the figure).

Processes are forked (Linux): each inherits the configuration built in the parent. With
``engine="ray"`` the same digs run as Ray tasks (`digloop.ray_engine`, an optional extra),
locally or on a cluster, with the same results.
"""

from __future__ import annotations

import contextlib
import dataclasses
import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import kinematics as K
from controller.loop import ControllerConfig
from envelope import Envelope
from envelope.store import atomic_write
from sim.scenario_records import Scenario

from .experiment import DigSummary, run_dig
from runlog.jsonout import dumps, strict_json
from .design_cache import controller_config

FORMAT = "digloop-campaign"
VERSION = 2
#: where the digs run: a process pool on this machine, or Ray tasks (`digloop.ray_engine`)
ENGINES = ("process", "ray")
#: what a dig's controller may talk to its plant over instead of calling it: python-can's
#: virtual bus, the plant behind the digloop gateway's frames (`canbus.gateway`, lock-step)
BUSES = ("virtual",)

#: the per-run record of the summary (module docstring), in this order: the DigSummary
#: fields but the campaign's and the computer's, with ``fill_m3`` and ``log``
RUN_FIELDS = (
    "seed", "finished", "stopped", "stop_reasons", "stop_causes", "sensor_faults", "sim_time_s", "dig_time_s",
    "fill_frac", "fill_m3", "payload_kg", "payload_est_kg", "payload_sigma_kg", "carried_s",
    "peak_digging_force_n", "peak_digging_force_est_n", "estimator_rms_error_n", "estimator_rms_error_frac",
    "direction_error_deg", "tracking_rms_m", "tracking_max_m", "safety_interventions", "intervention_reasons",
    "relief_time_s", "peak_cap_pressure_pa", "time_above_band_s", "time_below_band_s", "adjustments", "envelope", "log",
)
_NOT_RUN_FIELDS = ("scenario", "machine", "tick_median_us", "tick_p99_us")  # DigSummary fields left out


# what a forked worker inherits from the parent (set by `run_campaign` before the pool starts)
_JOB: dict = {}


@dataclasses.dataclass(frozen=True)
class _Job:
    scenario: Scenario
    machine: K.Machine
    config: ControllerConfig
    out_dir: Path | None
    meta: dict
    bus: str | None = None


def dig_one(job: _Job, seed: int, table: bool = False):
    """The dig of ``seed``: its summary, with its run log written to ``job.out_dir`` (if any);
    with ``table``, ``(summary, the run log's table or None)`` and nothing written (the Ray
    engine's workers: the driver writes, `digloop.ray_engine`)."""
    sc = dataclasses.replace(job.scenario, seed=seed)
    if job.out_dir is None:  # no log kept: no recorder, and no pyarrow to import
        with _bus_link(job.bus, seed) as link:
            s = run_dig(sc, job.machine, None, config=job.config, link=link)
        return (s, None) if table else s
    from runlog import RunLogRecorder, write_run_log

    rec = RunLogRecorder()
    with _bus_link(job.bus, seed) as link:
        s = run_dig(sc, job.machine, None, on_tick=rec, config=job.config, link=link)
    log = rec.table({**job.meta, "seed": seed, "summary": s.as_dict()})
    if not table:
        write_run_log(log, job.out_dir / log_name(seed))
    return (s, log) if table else s


@contextlib.contextmanager
def _bus_link(bus: str | None, seed: int) -> Iterator[Callable | None]:
    """`run_dig`'s ``link`` for ``bus`` (None: the controller calls the plant itself): the plant
    behind the digloop gateway on a virtual bus of its own (`canbus.gateway.LockstepLink`),
    closed when the dig is done."""
    if bus is None:
        yield None
        return
    from canbus.gateway import LockstepLink

    opened: list[LockstepLink] = []

    def link(plant):
        opened.append(LockstepLink(plant, f"digloop-{os.getpid()}-{seed}-{len(opened)}"))
        return opened[-1]

    try:
        yield link
    finally:
        for lk in opened:
            lk.close()


def _dig_table(job: _Job, seed: int):
    return dig_one(job, seed, table=True)


def _one(seed: int) -> DigSummary:
    return dig_one(_JOB["job"], seed)


def forked_map(fn: Callable, items: Sequence, jobs: int) -> Iterator:
    """``fn`` over ``items``, results in order as they come: in this process for ``jobs`` 1 (or
    one item), else in a pool of ``jobs`` forked processes, which inherit what the parent set up
    (a campaign's job, its servo design). ``fn`` must be a module-level function."""
    if jobs == 1 or len(items) <= 1:
        yield from map(fn, items)
        return
    ctx = multiprocessing.get_context("fork")
    with ProcessPoolExecutor(max_workers=min(jobs, len(items)), mp_context=ctx) as pool:
        yield from pool.map(fn, items)


def log_name(seed: int) -> str:
    """The run log's file name for ``seed``."""
    return f"run_{seed:04d}.parquet"


def run_campaign(
    scenario: Scenario,
    machine: K.Machine,
    seeds: Sequence[int],
    envelope: Envelope | None = None,
    out_dir: str | Path | None = None,
    jobs: int = 1,
    progress: Callable[[int], object] | None = None,
    envelope_label: str | None = None,
    machine_source: str | None = None,
    calibration=None,
    calibration_label: str | None = None,
    engine: str = "process",
    address: str | None = None,
    bus: str | None = None,
) -> list[DigSummary]:
    """Dig ``scenario`` once per seed; write the run logs and ``summary.json`` to ``out_dir``.

    Parameters
    ----------
    scenario : sim.scenario_records.Scenario
    machine : kinematics.Machine
    seeds : sequence of int
        One dig per seed, in this order.
    envelope : envelope.Envelope, optional
        Dig with the envelope logic on this envelope.
    out_dir : str or pathlib.Path, optional
        Where the run logs and ``summary.json`` go (created if missing); None writes nothing.
    jobs : int
        Processes (1: in this one).
    progress : callable, optional
        Called with 1 after each dig (e.g. a progress bar's ``update``).
    envelope_label : str, optional
        What the summaries and logs call the envelope (its file).
    machine_source : str, optional
        The machine's shipped name or file, recorded in the logs for tools that redraw it.
    calibration : controller.calibration.Calibration, optional
        Dig with the force estimator on this calibration (`ControllerConfig.build`).
    calibration_label : str, optional
        What the logs and ``summary.json`` call the calibration (its file).
    engine : str
        ``"process"`` (a process pool of ``jobs`` on this machine) or ``"ray"`` (Ray tasks,
        `digloop.ray_engine`: a local cluster of ``jobs`` CPUs, or the one at ``address``).
        The summaries and logs are the same.
    address : str, optional
        With ``engine="ray"``: the cluster to connect to (``ray.init(address=…)``).
    bus : str, optional
        One of `BUSES`: each dig's controller talks to its plant over that bus (the `can`
        extra), not with ``engine="ray"``; None: it calls the plant itself.
    """
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs: must be an integer ≥ 1, got {jobs!r}")
    if engine not in ENGINES:
        raise ValueError(f"engine: must be one of {', '.join(ENGINES)}, got {engine!r}")
    if address is not None and engine != "ray":
        raise ValueError("address: a cluster address needs engine='ray'")
    if bus is not None and (bus not in BUSES or engine == "ray"):
        raise ValueError(f"bus: must be one of {', '.join(BUSES)}, on engine='process'; got {bus!r} on {engine!r}")
    out = None if out_dir is None else Path(out_dir)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    config = controller_config(machine, scenario.control_period_s, envelope=envelope, calibration=calibration)
    if calibration is not None and calibration_label is None:
        calibration_label = f"{calibration.log} ({calibration.date})"
    label = envelope_label if envelope_label is not None else (
        None if envelope is None else f"{envelope.meta.soil} ({len(envelope.meta.runs)} runs)")
    meta = {"scenario": scenario.name, "machine": machine.name, "machine_source": machine_source,
            "control_period_s": scenario.control_period_s, "envelope": label, "calibration": calibration_label}
    if bus is not None:
        meta["bus"] = bus
    _JOB["job"] = _Job(scenario, machine, config, out, meta, bus)
    try:
        summaries: list[DigSummary] = []
        if engine == "ray":
            from .ray_engine import run_on_ray

            summaries = run_on_ray(_JOB["job"], seeds, _dig_table, lambda seed: out / log_name(seed),  # type: ignore[operator]
                                   progress, workers=jobs, address=address)
        else:
            for s in forked_map(_one, seeds, jobs):
                summaries.append(s)
                if progress is not None:
                    progress(1)
    finally:
        _JOB.clear()
    summaries = [dataclasses.replace(s, envelope=label) for s in summaries]
    if out is not None:
        write_summary(out / "summary.json", summaries, machine, scenario.name, label, logs=True,
                      calibration=calibration_label)
    return summaries


def is_nominal(s: DigSummary) -> bool:
    """A dig an envelope may learn from on the job: it finished with no adjustment by the
    envelope logic (no obstacle above the band, no shallow cut below it), no supervisor stop
    and no sensor fault reported."""
    return s.finished and not s.stopped and s.adjustments == 0 and not s.sensor_faults


def run_refining(
    scenario: Scenario,
    machine: K.Machine,
    seeds: Sequence[int],
    envelope: Envelope,
    envelope_path: str | Path,
    out_dir: str | Path,
    progress: Callable[[int], object] | None = None,
    machine_source: str | None = None,
    calibration=None,
    calibration_label: str | None = None,
) -> tuple[list[DigSummary], list[int]]:
    """Learning on the job (Hemami's envelope is learned from repeated runs): dig ``scenario``
    once per seed, in order, with ``envelope`` (the one saved in ``envelope_path``, loaded and
    checked by the caller before any dig); each dig that `is_nominal`
    is added to the envelope (from its run log, `digloop.envelopes.run_from_log`) and the file is
    written again, atomically, before the next dig, which digs with the refined envelope. The
    digs run one at a time (each learns from those before it). Returns the summaries and the
    seeds added. ``summary.json`` in ``out_dir`` covers every dig.

    Raises
    ------
    envelope.EnvelopeError
        The envelope cannot learn on (a sample-indexed one).
    """
    from envelope import EnvelopeLearner, save

    from .envelopes import run_from_log
    from runlog import read_run_log

    out = Path(out_dir)
    label = str(envelope_path)
    env = envelope
    learner = EnvelopeLearner.from_envelope(env)
    summaries: list[DigSummary] = []
    added: list[int] = []
    for seed in seeds:
        (s,) = run_campaign(scenario, machine, [seed], env, out, 1, progress, label, machine_source, calibration,
                            calibration_label)
        summaries.append(s)
        if is_nominal(s):
            table, _ = read_run_log(out / log_name(seed))
            learner.add(run_from_log(table), seed)
            env = learner.envelope(env.meta.machine, env.meta.plan, env.meta.soil)
            save(env, envelope_path)
            added.append(seed)
    write_summary(out / "summary.json", summaries, machine, scenario.name, label, logs=True, calibration=calibration_label)
    return summaries, added


def run_record(s: DigSummary, machine: K.Machine, log: str | None) -> dict:
    """One dig's record in the summary (`RUN_FIELDS`; the module docstring), ``log`` its run
    log's file name."""
    d = {f.name: getattr(s, f.name) for f in dataclasses.fields(s) if f.name not in _NOT_RUN_FIELDS}
    d.update(fill_m3=s.fill_frac * machine.bucket_capacity_m3, log=log)
    return strict_json({f: d[f] for f in RUN_FIELDS})  # type: ignore[return-value]


# the figures ``mean`` averages: the numbers (and booleans) of a run
_MEAN_FIELDS = tuple(f for f in RUN_FIELDS if f not in (
    "seed", "stop_reasons", "stop_causes", "sensor_faults", "intervention_reasons", "envelope", "log"))


def _mean(runs: list[dict]) -> dict:
    """Each of `_MEAN_FIELDS` averaged over the runs that have it (booleans as fractions; None
    where no run has it, e.g. the weighing of runs that never carried)."""
    mean = {}
    for f in _MEAN_FIELDS:
        have = [float(r[f]) for r in runs if r[f] is not None]
        mean[f] = sum(have) / len(have) if have else None
    return mean


def summary_dict(summaries: Sequence[DigSummary], machine: K.Machine, scenario: str, envelope: str | None,
                 logs: bool = False, calibration: str | None = None) -> dict:
    """The summary of the digs (module docstring; strict JSON as it is); ``logs``: the runs
    have log files; ``calibration``: the calibration file the estimator used."""
    runs = [run_record(s, machine, log_name(s.seed) if logs else None) for s in summaries]
    return {"format": FORMAT, "version": VERSION, "scenario": scenario, "machine": machine.name, "envelope": envelope,
            "calibration": calibration, "runs": runs, "mean": _mean(runs)}


def write_summary(path: str | Path, summaries: Sequence[DigSummary], machine: K.Machine, scenario: str,
                  envelope: str | None, logs: bool = False, calibration: str | None = None) -> None:
    """Write ``summary.json`` atomically (temporary file, fsync, rename)."""
    path = Path(path)
    text = dumps(summary_dict(summaries, machine, scenario, envelope, logs, calibration), indent=1) + "\n"
    atomic_write(path, lambda f: f.write(text.encode("utf-8")))


__all__ = ["ENGINES", "FORMAT", "RUN_FIELDS", "VERSION", "dig_one", "forked_map", "log_name", "run_campaign", "run_record",
           "summary_dict", "write_summary"]
