"""A gateway emulator: the simulator's `sim.plant.SimMachine` behind the digloop gateway's frames
(`canbus.codec`) on a python-can bus, and `LockstepLink`, the closed loop through it in
simulated time.

The emulator does what the gateway of a real machine does: it publishes each sensor sample as
the DBC's frames (``CapPressures``, ``RodPressures``, ``Strokes``, the fitted IMUs' frames, then
``GatewayStatus`` with the sample time), each with its alive counter and checksum, and it takes
valve commands, accepting one only from an allowed source address, with a right checksum, a
counter that stepped and values in [−1, 1]; a valve without its enable bit, and every valve
after a refused command, is driven neutral. The status frame's error bits say what it refused.

Faults on the bus (`BusInjection`, ``injections=``): the emulator can drop a message's frames,
freeze or jump its counter, corrupt it, send it from a foreign source address, lose every other
frame, put an error frame on the bus or set the E-stop, from a plant time on, so that the
adapter's refusals are tested in the closed loop (`bench/can_faults.py`, the fault table in
docs/machines.md).

Lock-step: `Gateway.step` waits for the next valve command frame (wall-time deadline), applies
it, advances the plant one control period and publishes the new sample. `LockstepLink` is a
plant for `controller.runner.run_simulated` whose reads and writes go through a `CanMachine`
and whose ``advance`` is `Gateway.step`: the controller, the adapter and the emulator then run
in the order of the direct loop (read, tick, write, advance), with the adapter's clock the
plant's time, so a run is deterministic and wall time does not matter.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable
from dataclasses import dataclass

import can

from controller.types import Command, Measurement
from sim.plant import SimMachine

from .codec import COMMAND_FRAME, CONTROLLER_SA, CORE_FRAMES, GATEWAY_SA, IMU_FRAMES, FrameCodec
from .machine import CanMachine

_SUFFIX = ("Boom", "Stick", "Bucket")
_NA = "NotAvailable"
_ERRORS = ("ErrCmdTimeout", "ErrCmdCounter", "ErrCmdChecksum", "ErrCmdSource", "ErrCmdRange", "ErrSensor")
#: The largest IMU sample age the frame carries, s (4 bits at 0.5 ms).
MAX_IMU_AGE_S = 0.0075


#: What a `BusInjection` does to the bus while it is active.
INJECTION_KINDS: dict[str, str] = {
    "drop": "the message's frames are not sent (their counter steps on: the frames are lost)",
    "freeze_counter": "the message's counter does not step",
    "counter_jump": "the message's counter skips 3 values, once",
    "corrupt": "one data bit of each frame flipped after encoding (the checksum fails)",
    "foreign_source": f"the message is sent from source address {0x42:#04x} instead of the gateway's",
    "lose_every_other": "every second frame of the message is not sent (one lost frame at a time)",
    "error_frame": "one error frame on the bus (the message is not used)",
    "e_stop": "the E-stop pressed: the status frame's bit set, the valves neutral (the message is not used)",
}
FOREIGN_SA = 0x42


@dataclass(frozen=True, slots=True)
class BusInjection:
    """One fault the gateway emulator puts on the bus (module docstring).

    Parameters
    ----------
    kind : str
        One of `INJECTION_KINDS`.
    start_s : float
        Plant time from which it acts, s (≥ 0).
    message : str
        The DBC message it acts on (its name, e.g. ``"Strokes"``; not the valve command).
    duration_s : float
        How long it acts, s (> 0; default for ever).

    Raises
    ------
    ValueError
        On a field out of range; the message names it.
    """

    kind: str
    start_s: float
    message: str = "Strokes"
    duration_s: float = math.inf

    def __post_init__(self) -> None:
        if self.kind not in INJECTION_KINDS:
            raise ValueError(f"kind: must be one of {', '.join(INJECTION_KINDS)}, got {self.kind!r}")
        if not (isinstance(self.start_s, (int, float)) and math.isfinite(self.start_s) and self.start_s >= 0.0):
            raise ValueError(f"start_s: must be a finite number ≥ 0, got {self.start_s!r}")
        if not (isinstance(self.duration_s, (int, float)) and self.duration_s > 0.0):
            raise ValueError(f"duration_s: must be a number > 0, got {self.duration_s!r}")
        if self.message not in CORE_FRAMES + IMU_FRAMES:
            raise ValueError(f"message: must be a sensor or status message of the DBC, got {self.message!r}")

    def active(self, t_s: float) -> bool:
        """Whether it acts at plant time ``t_s``."""
        return self.start_s <= t_s < self.start_s + self.duration_s


def fitted_imus(plant: SimMachine) -> tuple[bool, bool, bool]:
    """Which link IMUs the plant's scenario fits (boom, stick, rocker).

    Parameters
    ----------
    plant : SimMachine
        The simulated machine.
    """
    imu = plant.scenario.sensors.imu
    return (imu.boom is not None, imu.stick is not None, imu.rocker is not None)


def _value(x: float, ok: bool, lo: float, hi: float) -> float | str:
    """A physical value for cantools, or *not available* when missing or outside the signal."""
    return x if ok and lo <= x <= hi else _NA


class Gateway:
    """The simulated machine's gateway on ``bus`` (module docstring).

    Parameters
    ----------
    plant : SimMachine
        The machine behind the gateway.
    bus : can.BusABC
        An open bus (the caller closes it).
    allowed_sources : iterable of int
        Source addresses whose valve commands are accepted (default the controller's, 0x81).
    command_wait_s : float
        `step`'s longest wait for a valve command, wall time, s.
    codec : FrameCodec or None
        The frames; None: the package's DBC.
    injections : iterable of BusInjection
        Faults to put on the bus (module docstring).
    """

    def __init__(self, plant: SimMachine, bus: can.BusABC, *, allowed_sources: Iterable[int] = (CONTROLLER_SA,),
                 command_wait_s: float = 2.0, codec: FrameCodec | None = None,
                 injections: Iterable[BusInjection] = ()) -> None:
        self.plant = plant
        self.bus = bus
        self.codec = codec if codec is not None else FrameCodec()
        self.allowed_sources = frozenset(allowed_sources)
        self.command_wait_s = command_wait_s
        self.imus = fitted_imus(plant)
        self.e_stop = False
        self.pilot_cutoff = False
        self.enabled = (False, False, False)
        self.errors: dict[str, int] = dict.fromkeys(_ERRORS, 0)
        self.refused = 0
        self._counters: dict[str, int] = {}
        self.injections = tuple(injections)
        for inj in self.injections:
            if not isinstance(inj, BusInjection):
                raise ValueError(f"injections: each must be a BusInjection, got {inj!r}")
        self._injected: set[tuple[int, str]] = set()  # the one-shot injections done, by (index, kind)
        self._sent: dict[str, int] = {}  # frames of each message due so far (sent or lost)
        self._last_command_counter: int | None = None
        self._ranges = {m.name: {s.name: (float(s.minimum), float(s.maximum)) for s in m.signals}
                        for m in self.codec.db.messages}

    # ------------------------------------------------------------------ sensor frames

    def publish(self, meas: Measurement) -> None:
        """Send ``meas`` as the sensor frames, the status frame last.

        Parameters
        ----------
        meas : Measurement
            The plant's sample.
        """
        for name, prefix, unit, vals, oks, scale in (
            ("CapPressures", "Cap", "_mV", meas.cap_v, meas.cap_valid, 1e3),
            ("RodPressures", "Rod", "_mV", meas.rod_v, meas.rod_valid, 1e3),
            ("Strokes", "Length", "_m", meas.length_m, meas.length_valid, 1.0),
        ):
            r = self._ranges[name]
            self._send(name, {prefix + s + unit: _value(v * scale, ok, *r[prefix + s + unit])
                              for s, v, ok in zip(_SUFFIX, vals, oks)})
        for k, name in enumerate(IMU_FRAMES):
            if self.imus[k]:
                self._send(name, self._imu_values(meas, k))
        self._bus_events()
        self._send("GatewayStatus", self._status_values(meas.stamp_s))

    def _active(self, message: str | None = None) -> list[tuple[int, BusInjection]]:
        """The injections acting now (on ``message``, if given), with their index."""
        t = self.plant.time_s
        return [(i, inj) for i, inj in enumerate(self.injections)
                if inj.active(t) and (message is None or inj.message == message)]

    def _bus_events(self) -> None:
        """The injections that are not about one message's frames: an error frame (once), the
        E-stop (set from then on; the valves neutral from the next command on)."""
        active = self._active()
        if any(inj.kind == "e_stop" for _, inj in active):
            self.e_stop = True  # and it stays set: an E-stop is released by hand
        for i, inj in active:
            if inj.kind == "error_frame" and (i, inj.kind) not in self._injected:
                self._injected.add((i, inj.kind))
                self.bus.send(can.Message(is_error_frame=True, arbitration_id=0, data=b"", is_extended_id=True))

    def _imu_values(self, meas: Measurement, k: int) -> dict[str, float | str]:
        """The signals of IMU ``k``'s frame."""
        r = self._ranges[IMU_FRAMES[k]]
        ok = meas.imu_valid[k]
        age = meas.stamp_s - meas.imu_stamp_s[k]
        ok_age = ok and 0.0 <= age <= MAX_IMU_AGE_S
        return {"Gyro_rad_s": _value(meas.gyro_rad_s[k], ok_age, *r["Gyro_rad_s"]),
                "AccelX_m_s2": _value(meas.accel_x_m_s2[k], ok_age, *r["AccelX_m_s2"]),
                "AccelY_m_s2": _value(meas.accel_y_m_s2[k], ok_age, *r["AccelY_m_s2"]),
                "Age_s": age if ok_age else 0.0}

    def _status_values(self, stamp_s: float) -> dict[str, float]:
        """The status frame's signals (the sample time wraps at 2³² · 0.1 ms)."""
        t = stamp_s % (2**32 * 1e-4) if stamp_s == stamp_s else 0.0
        out = {"SampleTime_s": t, "EStop": int(self.e_stop), "PilotCutoff": int(self.pilot_cutoff),
               "EnableFbBoom": int(self.enabled[0]), "EnableFbStick": int(self.enabled[1]),
               "EnableFbBucket": int(self.enabled[2])}
        out.update(self.errors)
        return out

    def _send(self, name: str, values: dict) -> None:
        """One frame of ``name`` with its next counter, as the active injections make it."""
        kinds = {inj.kind: i for i, inj in self._active(name)}
        step = 0 if "freeze_counter" in kinds else 1
        if "counter_jump" in kinds and (kinds["counter_jump"], "counter_jump") not in self._injected:
            self._injected.add((kinds["counter_jump"], "counter_jump"))
            step += 3
        c = self._counters[name] = (self._counters.get(name, 0) + step) & 0xF
        due = self._sent[name] = self._sent.get(name, 0) + 1
        if "drop" in kinds or ("lose_every_other" in kinds and due % 2 == 0):
            return
        fid, data = self.codec.encode(name, values, c, FOREIGN_SA if "foreign_source" in kinds else GATEWAY_SA)
        if "corrupt" in kinds:
            data = bytes(data[:2]) + bytes([data[2] ^ 0x01]) + bytes(data[3:])
        self.bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=True))

    # ------------------------------------------------------------------ valve commands

    def take_command(self, wait_s: float) -> bool:
        """Wait up to ``wait_s`` (wall time) for a valve command frame and apply it, or drive
        the valves neutral if it is refused or none came; True if one was accepted.

        Parameters
        ----------
        wait_s : float
            The longest wait, s.
        """
        deadline = time.monotonic() + wait_s
        for k in ("ErrCmdTimeout", "ErrCmdCounter", "ErrCmdChecksum", "ErrCmdSource", "ErrCmdRange"):
            self.errors[k] = 0
        while True:
            left = deadline - time.monotonic()
            msg = self.bus.recv(timeout=max(left, 0.0))
            if msg is None:
                self.errors["ErrCmdTimeout"] = 1
                return self._apply(None)
            if msg.is_error_frame or not msg.is_extended_id or self.codec.name_of(msg.arbitration_id) != COMMAND_FRAME:
                continue
            if (msg.arbitration_id & 0xFF) not in self.allowed_sources:
                self.errors["ErrCmdSource"] = 1
                continue
            return self._apply(self._check(msg))

    def _check(self, msg: can.Message) -> dict[str, float] | None:
        """The command's values if it is accepted, else None (the error bit set)."""
        d = self.codec.decode(msg.arbitration_id, msg.data)
        if d is None or not d.checksum_ok:
            self.errors["ErrCmdChecksum"] = 1
            return None
        frozen = d.counter == self._last_command_counter
        self._last_command_counter = d.counter
        if frozen:
            self.errors["ErrCmdCounter"] = 1
            return None
        if not all(-1.0 <= d.values["Valve" + s] <= 1.0 for s in _SUFFIX):
            self.errors["ErrCmdRange"] = 1
            return None
        return d.values

    def _apply(self, values: dict[str, float] | None) -> bool:
        """The plant's valves from an accepted command's values; neutral for None."""
        if values is None or self.e_stop or self.pilot_cutoff:
            self.enabled = (False, False, False)
            self.plant.write(Command.stop(self.plant.steps))
            self.refused += values is None
            return False
        self.enabled = tuple(values["Enable" + s] == 1.0 for s in _SUFFIX)  # type: ignore[assignment]
        valve = tuple(values["Valve" + s] if on else 0.0 for s, on in zip(_SUFFIX, self.enabled))
        self.plant.write(Command(self.plant.steps, valve))  # type: ignore[arg-type]
        return True

    def step(self, n_steps: int) -> bool:
        """Lock-step: take the next valve command, advance the plant ``n_steps`` and publish its
        new sample; True if the command was accepted.

        Parameters
        ----------
        n_steps : int
            Plant steps per control period.
        """
        accepted = self.take_command(self.command_wait_s)
        self.plant.advance(n_steps)
        self.publish(self.plant.read())
        return accepted


class LockstepLink:
    """A `SimMachine` behind a `Gateway`, read and written through a `CanMachine`: a plant for
    `controller.runner.run_simulated` (module docstring). Other attributes are the plant's.

    Parameters
    ----------
    plant : SimMachine
        The simulated machine.
    channel : str
        The python-can ``virtual`` channel (unique per run: buses on one channel share frames).
    injections : iterable of BusInjection
        Faults the gateway puts on the bus (`Gateway`).
    """

    def __init__(self, plant: SimMachine, channel: str, injections: Iterable[BusInjection] = ()) -> None:
        self.plant = plant
        self.dt_s = plant.dt_s
        self.gateway_bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self.machine_bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self.gateway = Gateway(plant, self.gateway_bus, injections=injections)
        self.machine = CanMachine(self.machine_bus, imus=self.gateway.imus, clock=lambda: plant.time_s,
                                  fresh_wait_s=2.0, watchdog_s=1.0)
        self.gateway.publish(plant.read())

    def read(self) -> Measurement:
        """The adapter's measurement of the gateway's latest sample."""
        return self.machine.read()

    def write(self, command: Command) -> None:
        """The command through the adapter onto the bus.

        Parameters
        ----------
        command : Command
            The controller's valve commands.
        """
        self.machine.write(command)

    def advance(self, n_steps: int) -> None:
        """The gateway takes the command and steps the plant (`Gateway.step`).

        Parameters
        ----------
        n_steps : int
            Plant steps per control period.
        """
        self.gateway.step(n_steps)

    def __getattr__(self, name: str):
        return getattr(self.plant, name)

    def close(self) -> None:
        """The adapter closed, then both buses shut down."""
        self.machine.close()
        self.machine_bus.shutdown()
        self.gateway_bus.shutdown()


__all__ = ["FOREIGN_SA", "INJECTION_KINDS", "MAX_IMU_AGE_S", "BusInjection", "Gateway", "LockstepLink", "fitted_imus"]
