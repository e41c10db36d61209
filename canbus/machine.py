"""`CanMachine`: a `controller.types.Machine` on a CAN bus, through the digloop gateway's frames
(`canbus.codec`, ``canbus/digloop_gateway.dbc``).

A receive thread takes every frame off the bus (python-can), decodes it (cantools) and keeps the
latest of each message with the time it arrived (the adapter's ``clock``). `CanMachine.read`
builds a `Measurement` from them through `Measurement.checked`; `CanMachine.write` encodes the
valve command with a fresh alive counter and sends it. What the adapter refuses:

* a frame older than ``stale_cycles`` of its DBC cycle (default 3): its signals invalid (NaN,
  valid False);
* a frame whose counter did not step (the same counter as the one before it of that message) or
  whose checksum is wrong (the CRC of `canbus.codec`): its signals invalid until a good frame
  of the message arrives; counted in `CanMachine.counts`;
* a frame whose counter jumped: the frames between were lost. Up to ``max_lost_frames`` in a
  row (default 2: 20 ms of a 10 ms message, inside the staleness limit) the frame is fresh and
  valid, the loss counted (``lost_frames``); a longer jump means the sequence cannot be trusted
  (a 4-bit counter cannot tell 3 lost frames from 19) and the frame is invalid, counted
  (``sequence_jumps``), until the next frame whose counter steps by one. This is the rule of
  the AUTOSAR E2E profiles' alive counter (``MaxDeltaCounter``);
* a frame from a source address not in ``allowed_sources``: dropped, counted;
* a frame not of the DBC (another PGN), a remote or a standard frame: ignored, counted;
* an error frame on the bus, or an error the interface raises (python-can's `can.CanError`,
  which a bus-off gives), or the gateway's E-stop: the machine stops. `CanMachine.fault` holds
  a `BusFault` (``kind`` one of `BUS_FAULT_KINDS`) from then on; every read after it has
  nothing valid and a NaN stamp (the controller's supervisor stops on it; after the E-stop with
  ``operator_stop`` set, so that the stop says why), and the valves are
  commanded neutral with their enable bits off, at once and on every write after it;
* a command outside [−1, 1], NaN or infinite, or not three values: not encoded. The adapter
  sends neutral with the enable bits off instead and stops the machine (``kind``
  ``"command_refused"``); it does not raise inside the tick;
* a controller that stops writing: ``watchdog_s`` after the last write the receive thread
  sends one frame, neutral with the enable bits off, and the adapter is silent until the next
  write. The adapter sends a valve frame only from `write` (and that one watchdog frame): no
  periodic transmission outlives the loop, and the counter steps only on a fresh write;
* in ``listen_only`` mode (bring-up) `write` sends nothing and raises `ListenOnlyError`.

Each measurement's ``stamp_s`` is the gateway's sample time, from the ``GatewayStatus`` frame
that closes each sample's frames (its ``SampleTime_s``, 0.1 ms per bit, unwrapped past its
2³² wrap); each frame is stamped with the sample time of the status frame that followed it, and
a signal whose frame belongs to another sample than the status frame's is invalid. An IMU's
``imu_stamp_s`` is that sample time less the frame's ``Age_s``. Transducer outputs travel in mV
and are delivered in volts, as `Measurement` wants them.

`read` first waits, up to ``fresh_wait_s`` (wall time), for a status frame newer than the
previous read's, the close of the next sample (a frame missing from that sample is missing:
its signals invalid, without a wait): the loop runs at the frame rate, and a gateway that
steps its plant once per command frame (`canbus.gateway`) runs in lock-step with the
controller.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import NamedTuple

import can

from controller.types import Command, Measurement

from .codec import COMMAND_FRAME, CONTROLLER_SA, CORE_FRAMES, GATEWAY_SA, IMU_FRAMES, FrameCodec

#: What stops the machine (`BusFault.kind`).
BUS_FAULT_KINDS: dict[str, str] = {
    "bus_error": "an error frame on the bus",
    "bus_off": "the interface raised an error (bus-off, a closed or failed interface)",
    "e_stop": "the gateway reports its E-stop pressed",
    "command_refused": "a command outside [-1, 1], not finite or not three values: not encoded",
    "closed": "the adapter was closed",
}

#: The sample time's wrap, s (32 bits at 0.1 ms).
SAMPLE_TIME_WRAP_S = 2**32 * 1e-4
_SUFFIX = ("Boom", "Stick", "Bucket")
_NAN3 = (math.nan, math.nan, math.nan)
_NEUTRAL = {"ValveBoom": 0.0, "ValveStick": 0.0, "ValveBucket": 0.0,
            "EnableBoom": 0, "EnableStick": 0, "EnableBucket": 0}


class ListenOnlyError(RuntimeError):
    """`CanMachine.write` in listen-only mode: nothing was sent."""


class BusFault(NamedTuple):
    """Why the adapter stopped the machine.

    Attributes
    ----------
    kind : str
        One of `BUS_FAULT_KINDS`.
    detail : str
        What was seen, for people.
    at_s : float
        The adapter's clock when it happened, s.
    """

    kind: str
    detail: str
    at_s: float

    def __str__(self) -> str:
        return f"can: {self.kind} ({self.detail})"


class GatewayStatus(NamedTuple):
    """The gateway's latest status frame, as flags.

    Attributes
    ----------
    e_stop, pilot_cutoff : bool
        E-stop pressed; pilot pressure cut off (no valve can move).
    enable_fb : tuple of 3 bool
        The valves' enable feedback, boom, stick, bucket.
    errors : tuple of str
        The error bits set, by signal name (``ErrCmdTimeout`` …).
    """

    e_stop: bool
    pilot_cutoff: bool
    enable_fb: tuple[bool, bool, bool]
    errors: tuple[str, ...]


@dataclass
class _Latest:
    """The latest frame of one message."""

    values: dict[str, float]
    rx_s: float  # the adapter's clock when it arrived
    counter: int  # of the latest frame whose checksum held; -1: none yet
    good: bool  # checksum right and counter stepped
    seq: int  # frames of this message received so far
    sample_s: float = math.nan  # the sample time of the status frame that followed it


@dataclass
class _Counts:
    """Frames the adapter refused, by cause."""

    foreign_source: int = 0
    unknown: int = 0
    bad_checksum: int = 0
    frozen_counter: int = 0
    lost_frames: int = 0
    sequence_jumps: int = 0
    sent: int = 0
    watchdog: int = 0
    polls: int = 0
    refused_commands: int = 0
    by_message: dict[str, int] = field(default_factory=dict)


class CanMachine:
    """The digloop gateway's machine on a python-can bus (module docstring).

    Parameters
    ----------
    bus : can.BusABC
        An open bus (the caller closes it, after `close`).
    imus : tuple of 3 bool
        Which link IMUs (`IMU_NAMES`) are fitted: their frames are awaited and delivered.
    allowed_sources : iterable of int
        Source addresses whose frames are accepted (default the gateway's, 0x80).
    source : int
        This adapter's source address (default 0x81, the DBC's).
    listen_only : bool
        Never send (bring-up): `write` raises `ListenOnlyError`.
    stale_cycles : float
        A frame older than this many of its DBC cycles is stale.
    max_lost_frames : int
        The most frames of one message that may be lost between two good ones, 0–14 (module
        docstring).
    fresh_wait_s : float
        How long `read` waits (wall time) for the status frame that closes the next sample, s;
        0 does not wait.
    watchdog_s : float
        After this long without a write (by ``clock``), s, the adapter sends neutral with the
        enable bits off once.
    clock : callable
        The adapter's time base, s (receive times, staleness, the watchdog); default
        `time.monotonic`. A lock-step simulation passes the plant's time.
    poll_s : float
        The receive thread's longest wait for a frame, s (the watchdog's resolution).
    codec : FrameCodec or None
        The frames; None: the package's DBC.
    """

    def __init__(self, bus: can.BusABC, *, imus: tuple[bool, bool, bool] = (False, False, False),
                 allowed_sources: Iterable[int] = (GATEWAY_SA,), source: int = CONTROLLER_SA,
                 listen_only: bool = False, stale_cycles: float = 3.0, max_lost_frames: int = 2,
                 fresh_wait_s: float = 0.05,
                 watchdog_s: float = 0.05, clock: Callable[[], float] = time.monotonic,
                 poll_s: float = 0.005, codec: FrameCodec | None = None) -> None:
        if not (stale_cycles > 0.0 and fresh_wait_s >= 0.0 and watchdog_s > 0.0 and poll_s > 0.0):
            raise ValueError("stale_cycles, watchdog_s and poll_s must be > 0, fresh_wait_s >= 0")
        if isinstance(max_lost_frames, bool) or not isinstance(max_lost_frames, int) or not 0 <= max_lost_frames <= 14:
            raise ValueError(f"max_lost_frames: must be an integer in 0…14, got {max_lost_frames!r}")
        self.bus = bus
        self.codec = codec if codec is not None else FrameCodec()
        self.imus = tuple(bool(f) for f in imus)
        self.allowed_sources = frozenset(allowed_sources)
        self.source = source
        self.listen_only = listen_only
        self.stale_cycles = stale_cycles
        self.max_lost_frames = max_lost_frames
        self.fresh_wait_s = fresh_wait_s
        self.watchdog_s = watchdog_s
        self.clock = clock
        self.poll_s = poll_s
        self.fault: BusFault | None = None
        self.counts = _Counts()
        self._max_age = {n: stale_cycles * self.codec.cycle_s(n) for n in CORE_FRAMES + IMU_FRAMES}
        self._latest: dict[str, _Latest] = {}
        self._pending: list[_Latest] = []  # frames since the last status frame
        self._seen_at_read: dict[str, int] = {}
        self._epoch_s = 0.0
        self._last_sample_raw = math.nan
        self._reads = 0
        self._counter = 0
        self._last_write_s = math.nan  # armed watchdog: the last write's time; NaN: disarmed
        self._cv = threading.Condition()
        self._tx = threading.Lock()
        self._closing = threading.Event()
        self._thread = threading.Thread(target=self._receive, name="canbus-rx", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ life cycle

    def close(self) -> None:
        """Stop the receive thread (the valves neutral first, unless listen-only or already
        stopped); the bus stays open for its owner to shut down."""
        if self._closing.is_set():
            return
        if self.fault is None:
            self._stop("closed", "close()", send=not self.listen_only)
        self._closing.set()
        self._thread.join(timeout=1.0)

    def __enter__(self) -> CanMachine:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ receive thread

    def _receive(self) -> None:
        """The receive thread: frames off the bus until closed; the watchdog between them."""
        while not self._closing.is_set():
            try:
                msg = self.bus.recv(timeout=self.poll_s)
            except (can.CanError, ValueError, OSError) as e:  # bus-off, a closed or failed interface
                self._stop("bus_off", f"{type(e).__name__}: {e}", send=not self.listen_only)
                return
            if msg is not None:
                self._take(msg)
            self._watchdog()
            self.counts.polls += 1

    def _take(self, msg: can.Message) -> None:
        """One received frame: refused, or kept as its message's latest."""
        if msg.is_error_frame:
            self._stop("bus_error", f"error frame {msg.arbitration_id:#x} {bytes(msg.data).hex()}",
                       send=not self.listen_only)
            return
        if not msg.is_extended_id or msg.is_remote_frame:
            self.counts.unknown += 1
            return
        name = self.codec.name_of(msg.arbitration_id)
        if name is None or name == COMMAND_FRAME:
            self.counts.unknown += 1
            return
        if (msg.arbitration_id & 0xFF) not in self.allowed_sources:
            self.counts.foreign_source += 1
            return
        d = self.codec.decode(msg.arbitration_id, msg.data)
        if d is None:
            self.counts.unknown += 1
            return
        now = self.clock()
        with self._cv:
            prev = self._latest.get(name)
            # the counter's step since the message's last frame: 1 is in sequence, 0 frozen,
            # more the frames lost between (module docstring)
            last = prev.counter if prev is not None else -1  # -1: no frame with a trusted counter yet
            step = (d.counter - last) & 0xF if last >= 0 else 1
            frozen, jumped = step == 0, step > 1 + self.max_lost_frames
            if d.checksum_ok and not frozen and not jumped:
                self.counts.lost_frames += step - 1
            self.counts.bad_checksum += not d.checksum_ok
            self.counts.frozen_counter += frozen and d.checksum_ok
            self.counts.sequence_jumps += jumped and d.checksum_ok
            seq = prev.seq + 1 if prev is not None else 1
            # a frame whose checksum failed has no counter to trust: the next one steps from the last good one
            latest = _Latest(d.values, now, d.counter if d.checksum_ok else last,
                             d.checksum_ok and not frozen and not jumped, seq)
            self.counts.by_message[name] = seq
            self._latest[name] = latest
            if name == "GatewayStatus":
                self._close_sample(latest)
            else:
                self._pending.append(latest)
            self._cv.notify_all()
        if name == "GatewayStatus" and latest.good and d.values["EStop"] == 1.0:
            self._stop("e_stop", "the gateway's E-stop", send=not self.listen_only)

    def _close_sample(self, status: _Latest) -> None:
        """A status frame: its sample time (unwrapped) stamps it and the frames since the last."""
        raw = status.values["SampleTime_s"]
        if status.good and raw == raw:
            if raw < self._last_sample_raw - SAMPLE_TIME_WRAP_S / 2:
                self._epoch_s += SAMPLE_TIME_WRAP_S
            self._last_sample_raw = raw
            t = self._epoch_s + raw
        else:
            t = math.nan
        status.sample_s = t
        for f in self._pending:
            f.sample_s = t
        self._pending.clear()

    def _watchdog(self) -> None:
        """Neutral with the enable bits off, once, when the controller has stopped writing."""
        last = self._last_write_s
        if last == last and self.clock() - last > self.watchdog_s:
            with self._tx:
                if self._last_write_s == last:
                    self._last_write_s = math.nan
                    self._send_neutral()
                    self.counts.watchdog += 1

    def _stop(self, kind: str, detail: str, send: bool) -> None:
        """Stop the machine: the fault kept (the first one), the valves neutral."""
        with self._cv:
            if self.fault is None:
                self.fault = BusFault(kind, detail, self.clock())
            self._cv.notify_all()
        if send:
            with self._tx:
                self._last_write_s = math.nan
                self._send_neutral()

    # ------------------------------------------------------------------ Machine protocol

    def read(self) -> Measurement:
        """The latest frames as a `Measurement` (module docstring); nothing valid after a fault."""
        self._reads += 1
        with self._cv:
            if self.fresh_wait_s > 0.0:
                self._cv.wait_for(self._fresh, timeout=self.fresh_wait_s)
            self._seen_at_read = {n: f.seq for n, f in self._latest.items()}
            latest = dict(self._latest)
            fault = self.fault
        if fault is not None:
            return Measurement.checked(Measurement(self._reads, math.nan, _NAN3, _NAN3, _NAN3,
                                                   (False,) * 3, (False,) * 3, (False,) * 3,
                                                   operator_stop=fault.kind == "e_stop"))
        return Measurement.checked(self._assemble(latest, self.clock()))

    def _fresh(self) -> bool:
        """A status frame newer than the previous read's has closed a sample (or a fault). The
        sample's other frames precede it; one that is missing then is missing from the sample,
        and waiting longer for it would only hold the loop up."""
        if self.fault is not None:
            return True
        status = self._latest.get("GatewayStatus")
        return status is not None and status.seq > self._seen_at_read.get("GatewayStatus", 0)

    def _usable(self, latest: dict[str, _Latest], name: str, now_s: float, stamp_s: float) -> dict[str, float] | None:
        """The values of message ``name`` if its latest frame is good, fresh and of the sample
        ``stamp_s``; None otherwise."""
        f = latest.get(name)
        if f is None or not f.good or now_s - f.rx_s > self._max_age[name] or f.sample_s != stamp_s:
            return None
        return f.values

    def _assemble(self, latest: dict[str, _Latest], now_s: float) -> Measurement:
        """The measurement of the latest frames at the adapter's time ``now_s``."""
        status = latest.get("GatewayStatus")
        stamp = math.nan if status is None else status.sample_s
        if stamp != stamp:
            return Measurement(self._reads, math.nan, _NAN3, _NAN3, _NAN3, (False,) * 3, (False,) * 3, (False,) * 3)
        usable = self._usable
        cap_v, cap_ok = _triple(usable(latest, "CapPressures", now_s, stamp), "Cap", "_mV", 1e-3)
        rod_v, rod_ok = _triple(usable(latest, "RodPressures", now_s, stamp), "Rod", "_mV", 1e-3)
        length_m, length_ok = _triple(usable(latest, "Strokes", now_s, stamp), "Length", "_m", 1.0)
        gyro, ax, ay, t_imu, imu_ok = [], [], [], [], []
        for k, name in enumerate(IMU_FRAMES):
            v = usable(latest, name, now_s, stamp) if self.imus[k] else None
            ok = v is not None and v["Gyro_rad_s"] == v["Gyro_rad_s"] and v["AccelX_m_s2"] == v["AccelX_m_s2"] \
                and v["AccelY_m_s2"] == v["AccelY_m_s2"] and v["Age_s"] == v["Age_s"]
            gyro.append(v["Gyro_rad_s"] if ok else math.nan)  # type: ignore[index]
            ax.append(v["AccelX_m_s2"] if ok else math.nan)  # type: ignore[index]
            ay.append(v["AccelY_m_s2"] if ok else math.nan)  # type: ignore[index]
            t_imu.append(stamp - v["Age_s"] if ok else math.nan)  # type: ignore[index]
            imu_ok.append(ok)
        return Measurement(self._reads, stamp, cap_v, rod_v, length_m, cap_ok, rod_ok, length_ok,
                           tuple(gyro), tuple(ax), tuple(ay), tuple(t_imu), tuple(imu_ok))  # type: ignore[arg-type]

    def write(self, command: Command) -> None:
        """Send ``command`` with a fresh counter and the enable bits on (module docstring: what
        is refused); neutral with the enable bits off once the machine has stopped.

        Parameters
        ----------
        command : Command
            The valve commands, each in [−1, 1].

        Raises
        ------
        ListenOnlyError
            In listen-only mode (nothing is sent).
        """
        if self.listen_only:
            raise ListenOnlyError("listen-only: write() sends nothing")
        problem = _out_of_range(command)
        if problem is not None:
            self.counts.refused_commands += 1
            self._stop("command_refused", problem, send=False)  # the neutral frame follows
        with self._tx:
            if self.fault is not None:
                self._send_neutral()
                self._last_write_s = math.nan
                return
            u = command.valve
            self._send({"ValveBoom": u[0], "ValveStick": u[1], "ValveBucket": u[2],
                        "EnableBoom": 1, "EnableStick": 1, "EnableBucket": 1})
            self._last_write_s = self.clock()

    def _send_neutral(self) -> None:
        """Neutral, enable bits off (the caller holds the transmit lock)."""
        self._send(_NEUTRAL)

    def _send(self, values: dict[str, float]) -> None:
        """One valve frame with the next counter (the caller holds the transmit lock); an
        interface error stops the machine."""
        self._counter = (self._counter + 1) & 0xF
        # the values are checked (`_out_of_range`) or neutral: cantools need not check them again
        fid, data = self.codec.encode(COMMAND_FRAME, values, self._counter, self.source, strict=False)
        try:
            self.bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=True))
            self.counts.sent += 1
        except (can.CanError, ValueError, OSError) as e:
            with self._cv:
                if self.fault is None:
                    self.fault = BusFault("bus_off", f"send: {type(e).__name__}: {e}", self.clock())

    @property
    def status(self) -> GatewayStatus | None:
        """The gateway's latest good status frame as flags (None before one has arrived)."""
        with self._cv:
            f = self._latest.get("GatewayStatus")
        if f is None or not f.good:
            return None
        v = f.values
        errors = tuple(k for k in ("ErrCmdTimeout", "ErrCmdCounter", "ErrCmdChecksum", "ErrCmdSource",
                                   "ErrCmdRange", "ErrSensor") if v[k] == 1.0)
        return GatewayStatus(v["EStop"] == 1.0, v["PilotCutoff"] == 1.0,
                             (v["EnableFbBoom"] == 1.0, v["EnableFbStick"] == 1.0, v["EnableFbBucket"] == 1.0), errors)

    def received(self, name: str) -> int:
        """How many frames of message ``name`` have arrived (refused ones included).

        Parameters
        ----------
        name : str
            The DBC message.
        """
        return self.counts.by_message.get(name, 0)


def _triple(values: dict[str, float] | None, prefix: str, suffix: str, scale: float):
    """``(values, valid flags)`` of a boom/stick/bucket frame in SI (``scale`` per DBC unit)."""
    if values is None:
        return _NAN3, (False, False, False)
    a, b, c = (values[prefix + s + suffix] for s in _SUFFIX)
    return (a * scale, b * scale, c * scale), (a == a, b == b, c == c)


def _out_of_range(command: object) -> str | None:
    """Why ``command`` cannot be encoded, None if it can."""
    valve = getattr(command, "valve", None)
    if not isinstance(valve, tuple) or len(valve) != 3:
        return f"valve: expected 3 values, got {valve!r}"
    for name, u in zip(_SUFFIX, valve):
        if isinstance(u, bool) or not isinstance(u, (int, float)) or not -1.0 <= u <= 1.0:
            return f"{name.lower()}: {u!r} is not in [-1, 1]"
    return None


__all__ = ["BUS_FAULT_KINDS", "SAMPLE_TIME_WRAP_S", "BusFault", "CanMachine", "GatewayStatus", "ListenOnlyError"]
