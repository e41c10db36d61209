"""The digloop gateway's frames: the DBC (``canbus/digloop_gateway.dbc``), J1939 identifiers,
the alive counter and the checksum, and the bus load the frames make.

Every frame is a J1939 proprietary-B parameter group (PDU2 format, PGN 0xFF00–0xFFFF, no
destination address) in a 29-bit identifier::

    identifier = priority << 26 | PGN << 8 | source address

and carries, besides its signals, a 4-bit alive ``Counter`` (bits 48–51, stepped by 1 modulo 16
on each fresh frame) and an 8-bit ``Checksum`` in byte 7:

    Checksum = CRC-8/SAE-J1850 over id[0], id[1], id[2], id[3], data[0], …, data[6]

with id[k] the identifier's bytes least significant first; CRC-8/SAE-J1850 is polynomial 0x1D,
initial value 0xFF, no reflection, final XOR 0xFF (check value 0x4B over ASCII ``123456789``).
Covering the identifier makes a frame that arrives under another PGN or source address fail its
checksum. Raw 0xFFFF (unsigned signals) or −32768 (signed) is J1939's *not available*: the
gateway sends it for a sample it has not got, and `FrameCodec.decode` reports the signal as
missing (NaN).

Encoding and decoding is cantools' (`cantools.database.Message.encode` / ``decode``); this module
only adds the counter and the checksum, which it computes over the bytes cantools produced and
encodes as the ``Checksum`` signal with a second call.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from typing import NamedTuple

import cantools

#: The DBC shipped with the package.
DBC_FILE = "digloop_gateway.dbc"
#: Source addresses of the gateway and of the controller (the DBC's identifiers carry them).
GATEWAY_SA = 0x80
CONTROLLER_SA = 0x81

#: The gateway's sensor frames, in the order a sample publishes them (GatewayStatus last: its
#: sample time stamps the pressures and strokes sent before it).
SENSOR_FRAMES = ("CapPressures", "RodPressures", "Strokes", "ImuBoom", "ImuStick", "ImuRocker", "GatewayStatus")
#: The frames a `Measurement` needs every tick (the IMU frames only where IMUs are fitted).
CORE_FRAMES = ("CapPressures", "RodPressures", "Strokes", "GatewayStatus")
IMU_FRAMES = ("ImuBoom", "ImuStick", "ImuRocker")
COMMAND_FRAME = "ValveCommand"

_COUNTER = "Counter"
_CHECKSUM = "Checksum"


def _crc8_table() -> tuple[int, ...]:
    """The CRC-8/SAE-J1850 table (polynomial 0x1D, MSB first)."""
    out = []
    for byte in range(256):
        c = byte
        for _ in range(8):
            c = ((c << 1) ^ 0x1D) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        out.append(c)
    return tuple(out)


_CRC8 = _crc8_table()


def crc8_j1850(data: bytes | bytearray) -> int:
    """CRC-8/SAE-J1850 of ``data`` (polynomial 0x1D, init 0xFF, final XOR 0xFF).

    Parameters
    ----------
    data : bytes
        The bytes to check.
    """
    c = 0xFF
    table = _CRC8
    for b in data:
        c = table[c ^ b]
    return c ^ 0xFF


def frame_checksum(arbitration_id: int, data: bytes | bytearray) -> int:
    """The ``Checksum`` of a frame (module docstring): CRC-8/SAE-J1850 over the identifier's 4
    bytes (least significant first) and data bytes 0–6.

    Parameters
    ----------
    arbitration_id : int
        The 29-bit identifier.
    data : bytes
        The frame's 8 data bytes (byte 7, the checksum itself, is not covered).
    """
    return crc8_j1850(arbitration_id.to_bytes(4, "little") + bytes(data[:7]))


def j1939_id(priority: int, pgn: int, source: int) -> int:
    """The 29-bit identifier of a PDU2 parameter group.

    Parameters
    ----------
    priority : int
        0 (highest) … 7.
    pgn : int
        Parameter group number, 0xF000–0xFFFF (PDU2: no destination address).
    source : int
        Source address, 0–253.
    """
    if not (0 <= priority <= 7 and 0xF000 <= pgn <= 0xFFFF and 0 <= source <= 253):
        raise ValueError(f"not a PDU2 identifier: priority {priority}, PGN {pgn:#x}, source {source:#x}")
    return priority << 26 | pgn << 8 | source


def split_id(arbitration_id: int) -> tuple[int, int, int]:
    """``(priority, PGN, source address)`` of a 29-bit PDU2 identifier.

    Parameters
    ----------
    arbitration_id : int
        The 29-bit identifier.
    """
    return (arbitration_id >> 26) & 0x7, (arbitration_id >> 8) & 0xFFFF, arbitration_id & 0xFF


class Decoded(NamedTuple):
    """One received frame, decoded.

    Attributes
    ----------
    name : str
        The DBC message.
    source : int
        The sender's source address.
    values : dict
        Signal name → physical value (counter and checksum excluded); NaN where the gateway
        sent *not available*.
    counter : int
        The alive counter.
    checksum_ok : bool
        Whether the checksum matches the frame.
    """

    name: str
    source: int
    values: dict[str, float]
    counter: int
    checksum_ok: bool


@dataclass(frozen=True)
class _Spec:
    """A message of the DBC with what decoding needs precomputed."""

    message: cantools.database.Message
    priority: int
    pgn: int
    cycle_s: float
    ranges: tuple[tuple[str, float, float], ...]  # (signal, minimum, maximum) of the data signals


class FrameCodec:
    """The DBC's messages by name and by PGN, encoded with counter and checksum.

    Parameters
    ----------
    dbc : str or None
        Path of a DBC file; None: the package's ``digloop_gateway.dbc``.
    """

    def __init__(self, dbc: str | None = None) -> None:
        if dbc is None:
            with resources.as_file(resources.files("canbus").joinpath(DBC_FILE)) as path:
                self.db = cantools.database.load_file(str(path))
        else:
            self.db = cantools.database.load_file(dbc)
        self._by_name: dict[str, _Spec] = {}
        self._by_pgn: dict[int, _Spec] = {}
        for m in self.db.messages:
            prio, pgn, _ = split_id(m.frame_id)
            ranges = tuple((s.name, float(s.minimum), float(s.maximum)) for s in m.signals
                           if s.name not in (_COUNTER, _CHECKSUM))
            spec = _Spec(m, prio, pgn, (m.cycle_time or 0) / 1000.0, ranges)
            self._by_name[m.name] = spec
            self._by_pgn[pgn] = spec

    def cycle_s(self, name: str) -> float:
        """The nominal cycle of message ``name``, s (the DBC's ``GenMsgCycleTime``).

        Parameters
        ----------
        name : str
            The DBC message.
        """
        return self._by_name[name].cycle_s

    def name_of(self, arbitration_id: int) -> str | None:
        """The message with the identifier's PGN (any priority and source), None if none.

        Parameters
        ----------
        arbitration_id : int
            A 29-bit identifier.
        """
        spec = self._by_pgn.get((arbitration_id >> 8) & 0xFFFF)
        return None if spec is None else spec.message.name

    def encode(self, name: str, values: dict[str, float | str], counter: int,
               source: int | None = None, strict: bool = True) -> tuple[int, bytes]:
        """``(identifier, data)`` of message ``name`` with ``values``, the counter and its checksum.

        Parameters
        ----------
        name : str
            The DBC message.
        values : dict
            Signal → physical value (or ``"NotAvailable"``), every data signal of the message.
        counter : int
            The alive counter, taken modulo 16.
        source : int or None
            Source address; None: the DBC's (the sender the DBC names).
        strict : bool
            Let cantools check every value against its signal's range (a third of the cost of
            an encoding); False only where the caller has checked them.

        Raises
        ------
        cantools.database.EncodeError
            If a value is outside its signal's range (with ``strict``).
        """
        spec = self._by_name[name]
        m = spec.message
        fid = m.frame_id if source is None else (m.frame_id & ~0xFF) | source
        signals = dict(values)
        signals[_COUNTER] = counter & 0xF
        signals[_CHECKSUM] = 0
        data = m.encode(signals, strict=strict)
        signals[_CHECKSUM] = frame_checksum(fid, data)
        return fid, m.encode(signals, strict=False)

    def decode(self, arbitration_id: int, data: bytes | bytearray) -> Decoded | None:
        """The frame decoded, or None if its PGN is not one of the DBC's or it is too short.

        Parameters
        ----------
        arbitration_id : int
            The frame's 29-bit identifier.
        data : bytes
            Its data bytes.
        """
        spec = self._by_pgn.get((arbitration_id >> 8) & 0xFFFF)
        if spec is None or len(data) != 8:
            return None
        raw = spec.message.decode(bytes(data), decode_choices=False)
        values = {}
        for sig, lo, hi in spec.ranges:
            v = float(raw[sig])
            values[sig] = v if lo <= v <= hi else math.nan
        ok = raw[_CHECKSUM] == frame_checksum(arbitration_id, data)
        return Decoded(spec.message.name, arbitration_id & 0xFF, values, int(raw[_COUNTER]), ok)


#: Bits of an extended data frame with 8 data bytes, before stuffing: SOF 1, identifier 11 + 18,
#: SRR 1, IDE 1, RTR 1, r1/r0 2, DLC 4, data 64, CRC 15; then CRC delimiter 1, ACK 2, EOF 7 and
#: the interframe space 3, which are never stuffed.
_STUFFED_BITS = 1 + 11 + 1 + 1 + 18 + 1 + 2 + 4 + 64 + 15
_FIXED_BITS = 1 + 2 + 7 + 3


def frame_bits(worst_case: bool = True) -> int:
    """Bits one 8-byte extended frame occupies on the wire, interframe space included.

    Parameters
    ----------
    worst_case : bool
        Count the most stuff bits the frame can need (one after every 4 bits of the stuffed
        part after the first), else none.
    """
    stuff = (_STUFFED_BITS - 1) // 4 if worst_case else 0
    return _STUFFED_BITS + stuff + _FIXED_BITS


def bus_load(codec: FrameCodec, bitrate_bit_s: float = 500e3, names: tuple[str, ...] | None = None,
             worst_case: bool = True) -> float:
    """Fraction of the bus's capacity the frames take at their DBC cycles.

    Parameters
    ----------
    codec : FrameCodec
        The frames.
    bitrate_bit_s : float
        The bus's bit rate, bit/s.
    names : tuple of str or None
        The messages on the bus; None: all the DBC's.
    worst_case : bool
        Worst-case bit stuffing (`frame_bits`).
    """
    names = tuple(m.name for m in codec.db.messages) if names is None else names
    bits = frame_bits(worst_case)
    return sum(bits / codec.cycle_s(n) for n in names) / bitrate_bit_s


__all__ = ["COMMAND_FRAME", "CONTROLLER_SA", "CORE_FRAMES", "DBC_FILE", "GATEWAY_SA", "IMU_FRAMES", "SENSOR_FRAMES",
           "Decoded", "FrameCodec", "bus_load", "crc8_j1850", "frame_bits", "frame_checksum", "j1939_id", "split_id"]
