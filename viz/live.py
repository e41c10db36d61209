"""A run logged to Rerun as it goes: an ``on_tick(info, plant)`` like `runlog.RunLogRecorder`.

Each tick becomes the one-row columns a run log has; every ``batch`` ticks they go out with the
same ``send_columns`` code as a finished run (`viz.log.send_rows`), so the live view and a
recording of the run log show the same thing, at a fraction of the cost of logging some 30
entities value by value every tick (``bench/rerun_logging.py`` measures it). What is left of
a batch goes out on `LiveLogger.flush` or when the logger is collected (at the latest when the
interpreter exits). Only what is known at the tick is logged: the whole-run paths of a
finished run are not.
"""

from __future__ import annotations

import math
import uuid
import weakref

import numpy as np
import rerun as rr

import kinematics as K

from runlog import SCHEMA, tick_row

from .layout import SITE, blueprint
from .log import SCALES_TEXT, EventTracker, _log_static, _log_terrain_start, _send_events, _send_terrain, send_rows

# the live runs of one process share a recording, so a viewer shows them side by side
_LIVE_RECORDING_ID = str(uuid.uuid4())


# the run-log columns that are numbers (what the drawing and the series take)
_NUMERIC = frozenset(f.name for f in SCHEMA if f.type == "double")


class _Pending:
    """The ticks not sent yet (a separate object, so the logger's finaliser can send them)."""

    def __init__(self, rec: rr.RecordingStream, machine: K.Machine, root: str) -> None:
        self.rec, self.machine, self.root = rec, machine, root
        self.rows: list[dict[str, object]] = []
        self.terrain_t: list[float] = []
        self.terrain: list[np.ndarray] = []
        self.event_t: list[float] = []
        self.texts: list[str] = []
        self.levels: list[str] = []

    def send(self) -> None:
        if self.rows:
            first = self.rows[0]
            cols = {k: np.array([row[k] for row in self.rows], dtype=float) for k in first if k in _NUMERIC}
            send_rows(self.rec, self.root, self.machine, cols)
        _send_terrain(self.rec, f"{self.root}/{SITE}", self.terrain_t, self.terrain)
        _send_events(self.rec, self.root, self.event_t, self.texts, self.levels)
        for buf in (self.rows, self.terrain_t, self.terrain, self.event_t, self.texts, self.levels):
            buf.clear()


class LiveLogger:
    """Logs a closed-loop dig to Rerun as it runs (``run_dig(..., on_tick=LiveLogger(...))``).

    The runs of one process share one recording (one subtree each); a spawned viewer switches
    to the newest run's layout.

    Parameters
    ----------
    machine : kinematics.Machine
        The machine that digs (to draw it).
    root : str
        The run's entity subtree, e.g. ``runs/seed_0001``.
    spawn : bool
        Start (or connect to) the native Rerun viewer and send the blueprint. False: log to
        ``recording``'s sinks (a file, memory), or buffer until the caller sets one.
    recording : rerun.RecordingStream, optional
        Log here instead of the process's shared live recording.
    batch : int
        Send the ticks in batches of this many (≥ 1): the latency of the view, in ticks.
    terrain_every : int
        Keep the terrain profile every this many ticks (≥ 1).
    """

    def __init__(self, machine: K.Machine, root: str, spawn: bool = True, *, recording: rr.RecordingStream | None = None,
                 batch: int = 10, terrain_every: int = 10) -> None:
        for name, v in (("batch", batch), ("terrain_every", terrain_every)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name}: must be an integer ≥ 1, got {v!r}")
        self.machine = machine
        self.root = root.rstrip("/")
        self.batch = batch
        self.terrain_every = terrain_every
        self.recording = recording if recording is not None else rr.RecordingStream("digloop", recording_id=_LIVE_RECORDING_ID)
        if spawn:
            bp = blueprint([self.root])
            self.recording.spawn(default_blueprint=bp)
            self.recording.send_blueprint(bp, make_active=True, make_default=True)
        self._pending = _Pending(self.recording, machine, self.root)
        self._finalizer = weakref.finalize(self, self._pending.send)
        self._events = EventTracker()
        self._calls = 0

    def _start(self, gt) -> None:
        about = (f"### {self.root} (live)\n\n* machine {self.machine.name}\n\nSide view: machine frame (x forward, y up, "
                 f"m). {SCALES_TEXT} Grey line: the terrain at the start.")
        _log_static(self.recording, self.machine, self.root, about)
        xy = self._terrain(gt)
        if xy is not None:
            _log_terrain_start(self.recording, f"{self.root}/{SITE}", xy)

    @staticmethod
    def _terrain(gt) -> np.ndarray | None:
        h = np.asarray(gt.terrain_heights_m, dtype=float)
        if not h.size or not math.isfinite(gt.terrain_x0_m):
            return None
        return np.stack([gt.terrain_x0_m + gt.terrain_cell_m * np.arange(h.size), h], axis=1)

    def __call__(self, info, plant) -> None:
        """Log one tick.

        Parameters
        ----------
        info : controller.loop.TickInfo
            The controller's record of the tick.
        plant : sim.plant.SimMachine
            The simulator (its ``ground_truth()``).
        """
        gt = plant.ground_truth()
        if self._calls == 0:
            self._start(gt)
        p = self._pending
        p.rows.append(tick_row(info, plant.measurement, gt))
        if self._calls % self.terrain_every == 0:
            xy = self._terrain(gt)
            if xy is not None:
                p.terrain_t.append(info.time_s)
                p.terrain.append(xy)
        lists = {"envelope_events": info.envelope_events, "sensing_reasons": info.sensing_reasons,
                 "safety_reasons": info.safety_reasons, "faults": info.faults}
        for text, level in self._events.feed(info.mode, info.phase, lists):
            p.event_t.append(info.time_s)
            p.texts.append(text)
            p.levels.append(level)
        self._calls += 1
        if len(p.rows) >= self.batch:
            p.send()

    def flush(self) -> None:
        """Send the ticks of a partial batch and wait until everything reached the sinks."""
        self._pending.send()
        self.recording.flush()


__all__ = ["LiveLogger"]
