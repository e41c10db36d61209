"""canbus/: the gateway's frames (counter, checksum, resolutions), what `CanMachine` refuses, each
on python-can's ``virtual`` bus (a channel of its own per test, so parallel workers never share
one), and a loam dig through the gateway emulator against the direct run."""

from __future__ import annotations

import math
import time
import uuid

import pytest

can = pytest.importorskip("can")
pytest.importorskip("cantools")
from can.interfaces.virtual import VirtualBus  # noqa: E402

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from canbus.codec import (CONTROLLER_SA, CORE_FRAMES, GATEWAY_SA, FrameCodec, bus_load, crc8_j1850,  # noqa: E402
                          frame_bits, frame_checksum, split_id)
from canbus.machine import BUS_FAULT_KINDS, CanMachine, ListenOnlyError  # noqa: E402
from controller.types import Command  # noqa: E402

CODEC = FrameCodec()
DEADLINE_S = 5.0


def wait_for(cond, what: str, deadline_s: float = DEADLINE_S):
    """Poll ``cond`` until it is true, failing after ``deadline_s``."""
    end = time.monotonic() + deadline_s
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.001)


class Clock:
    """A clock the test moves by hand, s."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def channel():
    return f"canbus-test-{uuid.uuid4().hex}"


@pytest.fixture
def buses(channel):
    """(the adapter's bus, the far end's bus) on one fresh virtual channel."""
    a = can.Bus(interface="virtual", channel=channel)
    b = can.Bus(interface="virtual", channel=channel)
    yield a, b
    a.shutdown()
    b.shutdown()


@pytest.fixture
def rig(buses):
    """(machine, gateway bus, clock): a `CanMachine` that does not wait for fresh frames."""
    a, b = buses
    clock = Clock()
    m = CanMachine(a, clock=clock, fresh_wait_s=0.0, watchdog_s=0.05, poll_s=0.002)
    yield m, b, clock
    m.close()


SAMPLE = {
    "CapPressures": {"CapBoom_mV": 1500.0, "CapStick_mV": 2500.5, "CapBucket_mV": 600.0},
    "RodPressures": {"RodBoom_mV": 700.0, "RodStick_mV": 800.0, "RodBucket_mV": 900.0},
    "Strokes": {"LengthBoom_m": 2.1234, "LengthStick_m": 2.5, "LengthBucket_m": 1.9},
}


def _status(t_s: float, **flags) -> dict:
    v = {s.name: 0 for s in CODEC.db.get_message_by_name("GatewayStatus").signals
         if s.name not in ("Counter", "Checksum")}
    v["SampleTime_s"] = t_s
    v.update(flags)
    return v


def send(bus, name, values, counter, source=GATEWAY_SA, corrupt=False):
    fid, data = CODEC.encode(name, values, counter, source)
    if corrupt:
        data = bytes(data[:2]) + bytes([data[2] ^ 0x01]) + bytes(data[3:])
    bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=True))


def send_sample(bus, k: int, t_s: float, **status):
    """One sample's frames (counters k), the status frame last."""
    for name, values in SAMPLE.items():
        send(bus, name, values, k)
    send(bus, "GatewayStatus", _status(t_s, **status), k)


def sample_arrived(m, k_frames: int):
    wait_for(lambda: all(m.received(n) >= k_frames for n in CORE_FRAMES), f"{k_frames} samples")


def valve_frames(bus, n: int):
    """The next ``n`` valve command frames the far end receives, decoded."""
    out, end = [], time.monotonic() + DEADLINE_S
    while len(out) < n:
        msg = bus.recv(timeout=max(0.0, end - time.monotonic()))
        assert msg is not None, f"timed out waiting for valve frame {len(out) + 1} of {n}"
        d = CODEC.decode(msg.arbitration_id, msg.data)
        if d is not None and d.name == "ValveCommand":
            out.append(d)
    return out


def _neutral_disabled(d) -> bool:
    v = d.values
    return d.checksum_ok and (v["ValveBoom"], v["ValveStick"], v["ValveBucket"]) == (0.0, 0.0, 0.0) \
        and (v["EnableBoom"], v["EnableStick"], v["EnableBucket"]) == (0.0, 0.0, 0.0)


# ------------------------------------------------------------------ the frames


def test_the_checksum_is_crc8_sae_j1850():
    assert crc8_j1850(b"123456789") == 0x4B  # the catalogued check value


def test_the_dbc_is_j1939_proprietary_b():
    for m in CODEC.db.messages:
        prio, pgn, sa = split_id(m.frame_id)
        assert m.is_extended_frame and 0xFF00 <= pgn <= 0xFFFF and prio == 3
        assert sa == (CONTROLLER_SA if m.name == "ValveCommand" else GATEWAY_SA)
        assert m.length == 8 and CODEC.cycle_s(m.name) == 0.01
        names = {s.name for s in m.signals}
        assert {"Counter", "Checksum"} <= names


def test_the_bus_load_at_500_kbit_s():
    """8-byte extended frames: 131 bits, 160 with the worst-case stuffing; the 5 frames of a
    machine without IMUs every 10 ms take 16 % of 500 kbit/s at worst, all 8 take 25.6 %; at a
    1 ms tick the 5 would need 160 %: the loop runs at the frame rate."""
    assert (frame_bits(False), frame_bits(True)) == (131, 160)
    no_imu = ("CapPressures", "RodPressures", "Strokes", "GatewayStatus", "ValveCommand")
    assert bus_load(CODEC, 500e3, no_imu) == pytest.approx(0.16)
    assert bus_load(CODEC) == pytest.approx(0.256)
    assert bus_load(CODEC, 500e3, no_imu, worst_case=False) == pytest.approx(0.131)


def _signal_values(name):
    m = CODEC.db.get_message_by_name(name)
    sigs = [s for s in m.signals if s.name not in ("Counter", "Checksum")]
    return st.fixed_dictionaries({
        s.name: (st.integers(int(s.minimum), int(s.maximum)).map(float) if s.scale == 1 else
                 st.floats(float(s.minimum), float(s.maximum), allow_nan=False))
        for s in sigs})


@settings(max_examples=200, deadline=None)
@given(data=st.data(), name=st.sampled_from([m.name for m in CODEC.db.messages]),
       counter=st.integers(0, 15), source=st.integers(0, 253))
def test_the_codec_round_trips_within_the_resolution(data, name, counter, source):
    """encode → decode: each value within half its signal's resolution (0.05 mV, 0.05 mm,
    0.05 ms, 0.5 mrad/s, 1 mm/s², 0.25 ms, 1/64000 of a valve's range), the counter and the
    source address kept, the checksum right; any single bit flipped fails the checksum."""
    values = data.draw(_signal_values(name))
    fid, frame = CODEC.encode(name, values, counter, source)
    d = CODEC.decode(fid, frame)
    assert (d.name, d.source, d.counter, d.checksum_ok) == (name, source, counter, True)
    m = CODEC.db.get_message_by_name(name)
    for s in m.signals:
        if s.name in values:
            assert abs(d.values[s.name] - values[s.name]) <= s.scale / 2 * (1 + 1e-9), s.name
    bit = data.draw(st.integers(0, 8 * 7 - 1))
    flipped = bytearray(frame)
    flipped[bit // 8] ^= 1 << (bit % 8)
    assert frame_checksum(fid, flipped) != frame[7]
    assert frame_checksum(fid ^ 0x100, frame) != frame[7]  # another PGN's identifier fails too


# ------------------------------------------------------------------ what the adapter refuses


def test_a_fresh_sample_reads_in_volts_metres_and_the_gateways_time(rig):
    m, gw, _ = rig
    send_sample(gw, 1, 12.3456)
    sample_arrived(m, 1)
    meas = m.read()
    assert meas.stamp_s == pytest.approx(12.3456, abs=1e-9)
    assert meas.cap_v == pytest.approx((1.5, 2.5005, 0.6), abs=1e-9)
    assert meas.rod_v == pytest.approx((0.7, 0.8, 0.9), abs=1e-9)
    assert meas.length_m == pytest.approx((2.1234, 2.5, 1.9), abs=1e-9)
    assert meas.cap_valid == meas.rod_valid == meas.length_valid == (True, True, True)
    assert meas.imu_valid == (False, False, False) and m.fault is None


def test_a_frame_older_than_three_cycles_is_invalid(rig):
    """Injected: the adapter's clock 31 ms past the frames (3 cycles of 10 ms: 30 ms). Every
    signal is NaN with its flag off; at 29 ms they were still valid."""
    m, gw, clock = rig
    send_sample(gw, 1, 1.0)
    sample_arrived(m, 1)
    clock.t += 0.029
    assert m.read().cap_valid == (True, True, True)
    clock.t += 0.002
    meas = m.read()
    assert meas.cap_valid == meas.rod_valid == meas.length_valid == (False, False, False)
    assert all(math.isnan(v) for v in meas.cap_v + meas.rod_v + meas.length_m)


def test_a_frozen_counter_invalidates_its_frame(rig):
    """Injected: the stroke frame sent twice with counter 5. Its signals are invalid (the
    pressures, whose counters stepped, stay valid) until a frame with a stepped counter."""
    m, gw, _ = rig
    send_sample(gw, 4, 1.0)
    send(gw, "CapPressures", SAMPLE["CapPressures"], 5)
    send(gw, "RodPressures", SAMPLE["RodPressures"], 5)
    send(gw, "Strokes", SAMPLE["Strokes"], 4)  # not stepped
    send(gw, "GatewayStatus", _status(1.01), 5)
    sample_arrived(m, 2)
    meas = m.read()
    assert meas.length_valid == (False, False, False) and meas.cap_valid == (True, True, True)
    assert m.counts.frozen_counter == 1
    send_sample(gw, 6, 1.02)
    sample_arrived(m, 3)
    assert m.read().length_valid == (True, True, True)


def test_lost_frames_within_the_limit_are_counted_and_the_frame_kept(rig):
    """Injected: the stroke frame's counter jumps 14 → 1 across its wrap (frames 15 and 0 lost:
    2, the default limit). Its signals are valid and the two lost frames counted; no sequence
    jump."""
    m, gw, _ = rig
    send_sample(gw, 14, 1.0)
    for name in ("CapPressures", "RodPressures"):
        send(gw, name, SAMPLE[name], 15)
    send(gw, "Strokes", SAMPLE["Strokes"], 1)  # 15 and 0 never sent
    send(gw, "GatewayStatus", _status(1.01), 15)
    sample_arrived(m, 2)
    meas = m.read()
    assert meas.length_valid == meas.cap_valid == (True, True, True)
    assert (m.counts.lost_frames, m.counts.sequence_jumps) == (2, 0)


def test_a_counter_jump_beyond_the_limit_invalidates_the_frame_until_it_steps_by_one(rig):
    """Injected: the stroke frame's counter jumps 4 → 8 (3 frames lost, the limit 2). Its
    signals are invalid, the jump counted; the next frame (9, one step) makes them valid."""
    m, gw, _ = rig
    send_sample(gw, 4, 1.0)
    for name in ("CapPressures", "RodPressures"):
        send(gw, name, SAMPLE[name], 5)
    send(gw, "Strokes", SAMPLE["Strokes"], 8)
    send(gw, "GatewayStatus", _status(1.01), 5)
    sample_arrived(m, 2)
    meas = m.read()
    assert meas.length_valid == (False, False, False) and meas.cap_valid == (True, True, True)
    assert (m.counts.lost_frames, m.counts.sequence_jumps) == (0, 1)
    for name in ("CapPressures", "RodPressures"):
        send(gw, name, SAMPLE[name], 6)
    send(gw, "Strokes", SAMPLE["Strokes"], 9)
    send(gw, "GatewayStatus", _status(1.02), 6)
    sample_arrived(m, 3)
    assert m.read().length_valid == (True, True, True)
    assert (m.counts.lost_frames, m.counts.sequence_jumps) == (0, 1)


def test_a_frame_after_a_bad_checksum_steps_from_the_last_good_counter(rig):
    """Injected: stroke frames 1 (good), 2 with a flipped bit, 3 (good). The corrupted frame's
    counter is not trusted: frame 3 is one frame lost after frame 1, valid."""
    m, gw, _ = rig
    send_sample(gw, 1, 1.0)
    send(gw, "Strokes", SAMPLE["Strokes"], 2, corrupt=True)
    send(gw, "Strokes", SAMPLE["Strokes"], 3)
    for name in ("CapPressures", "RodPressures"):
        send(gw, name, SAMPLE[name], 2)
    send(gw, "GatewayStatus", _status(1.01), 2)
    sample_arrived(m, 2)
    assert m.read().length_valid == (True, True, True)
    assert (m.counts.bad_checksum, m.counts.lost_frames, m.counts.sequence_jumps) == (1, 1, 0)


@pytest.mark.parametrize("bad", [-1, 15, 2.0, True, None])
def test_a_bad_lost_frame_limit_is_refused(buses, bad):
    with pytest.raises(ValueError, match=r"max_lost_frames: must be an integer in 0…14"):
        CanMachine(buses[0], max_lost_frames=bad)


def test_a_bad_checksum_invalidates_its_frame(rig):
    """Injected: one bit of the cap frame flipped after encoding. The cap signals are invalid
    and the frame is counted; the next good frame makes them valid again."""
    m, gw, _ = rig
    send(gw, "CapPressures", SAMPLE["CapPressures"], 1, corrupt=True)
    for name in ("RodPressures", "Strokes"):
        send(gw, name, SAMPLE[name], 1)
    send(gw, "GatewayStatus", _status(1.0), 1)
    sample_arrived(m, 1)
    meas = m.read()
    assert meas.cap_valid == (False, False, False) and meas.rod_valid == (True, True, True)
    assert m.counts.bad_checksum == 1
    send_sample(gw, 2, 1.01)
    sample_arrived(m, 2)
    assert m.read().cap_valid == (True, True, True)


def test_a_frame_from_a_foreign_source_is_dropped(rig):
    """Injected: a cap frame from source address 0x42 (checksum right for its identifier) with
    other values, after the gateway's. It is dropped and counted; the gateway's values stand."""
    m, gw, _ = rig
    send_sample(gw, 1, 1.0)
    send(gw, "CapPressures", {"CapBoom_mV": 4000.0, "CapStick_mV": 4000.0, "CapBucket_mV": 4000.0}, 2, source=0x42)
    wait_for(lambda: m.counts.foreign_source == 1, "the foreign frame")
    assert m.received("CapPressures") == 1
    assert m.read().cap_v == pytest.approx((1.5, 2.5005, 0.6), abs=1e-9)


def test_an_error_frame_stops_the_machine(rig):
    """Injected: an error frame on the bus. The fault is typed (``bus_error``), the next read
    has nothing valid and a NaN stamp, the valves are commanded neutral with their enable bits
    off at once, and every write after it sends the same."""
    m, gw, _ = rig
    send_sample(gw, 1, 1.0)
    sample_arrived(m, 1)
    gw.send(can.Message(is_error_frame=True, arbitration_id=0x20000080, is_extended_id=True))
    wait_for(lambda: m.fault is not None, "the fault")
    assert m.fault.kind == "bus_error" and m.fault.kind in BUS_FAULT_KINDS
    meas = m.read()
    assert math.isnan(meas.stamp_s) and not any(meas.cap_valid + meas.rod_valid + meas.length_valid)
    assert _neutral_disabled(valve_frames(gw, 1)[0])
    m.write(Command(1, (0.5, 0.5, 0.5)))
    assert _neutral_disabled(valve_frames(gw, 1)[0])


class _BusOff(VirtualBus):
    """A virtual bus whose receive fails as a bus-off does, once told to (sending still works,
    so the test sees what the adapter sends)."""

    off = False

    def _recv_internal(self, timeout):
        if self.off:
            raise can.CanOperationError("bus-off")
        return super()._recv_internal(timeout)


def test_bus_off_stops_the_machine(channel):
    """Injected: the interface raises `can.CanOperationError` on receive. The fault is typed
    (``bus_off``), reads have nothing valid, the valves are commanded neutral, enable off."""
    a = _BusOff(channel=channel)
    b = can.Bus(interface="virtual", channel=channel)
    m = CanMachine(a, fresh_wait_s=0.0, poll_s=0.002)
    try:
        a.off = True
        wait_for(lambda: m.fault is not None, "the fault")
        assert m.fault.kind == "bus_off" and "bus-off" in m.fault.detail
        assert not any(m.read().cap_valid)
        assert _neutral_disabled(valve_frames(b, 1)[0])
    finally:
        m.close()
        a.shutdown()
        b.shutdown()


def test_a_controller_that_stops_writing_gets_neutral_then_silence(rig):
    """Injected: writes stop; the adapter's clock moves past the 50 ms watchdog. One frame,
    neutral with the enable bits off, with a stepped counter; then nothing, however long the
    clock runs on (20 more watchdog periods and 50 more receive polls)."""
    m, gw, clock = rig
    for k in range(3):
        m.write(Command(k, (0.25, -0.5, 1.0)))
        clock.t += 0.01
    frames = valve_frames(gw, 3)
    assert [f.counter for f in frames] == [1, 2, 3]
    assert frames[0].values["ValveStick"] == -0.5 and frames[0].values["EnableBoom"] == 1.0
    clock.t += 0.051
    wait_for(lambda: m.counts.watchdog == 1, "the watchdog")
    (last,) = valve_frames(gw, 1)
    assert _neutral_disabled(last) and last.counter == 4
    polls = m.counts.polls
    clock.t += 1.0
    wait_for(lambda: m.counts.polls > polls + 50, "50 receive polls")
    assert gw.recv(timeout=0.0) is None and m.counts.watchdog == 1
    m.write(Command(9, (0.1, 0.0, 0.0)))  # a fresh write arms it again
    assert valve_frames(gw, 1)[0].counter == 5


@pytest.mark.parametrize("valve", [(1.5, 0.0, 0.0), (0.0, math.nan, 0.0), (0.0, 0.0, -math.inf), (0.1, 0.2)],
                         ids=["over_one", "nan", "minus_inf", "two_values"])
def test_an_out_of_range_command_is_refused_before_encoding(rig, valve):
    """Injected: a command outside [−1, 1], NaN, infinite or of two values. It is not encoded:
    the far end receives neutral with the enable bits off, the machine stops
    (``command_refused``), and the adapter does not raise inside the tick."""
    m, gw, _ = rig
    m.write(Command(1, valve))
    (d,) = valve_frames(gw, 1)
    assert _neutral_disabled(d)
    assert m.fault.kind == "command_refused" and m.counts.refused_commands == 1
    assert math.isnan(m.read().stamp_s)


def test_listen_only_refuses_to_write(buses):
    """Injected: a write in listen-only mode. `ListenOnlyError`; nothing is sent, not on close
    either, while frames are still read."""
    a, b = buses
    m = CanMachine(a, listen_only=True, fresh_wait_s=0.0)
    try:
        with pytest.raises(ListenOnlyError):
            m.write(Command(1, (0.0, 0.0, 0.0)))
        send_sample(b, 1, 2.0)
        sample_arrived(m, 1)
        assert m.read().stamp_s == pytest.approx(2.0)
    finally:
        m.close()
    assert b.recv(timeout=0.0) is None and m.counts.sent == 0


def test_the_gateways_e_stop_stops_the_machine(rig):
    m, gw, _ = rig
    send_sample(gw, 1, 1.0, EStop=1)
    wait_for(lambda: m.fault is not None, "the fault")
    assert m.fault.kind == "e_stop" and m.status.e_stop
    assert _neutral_disabled(valve_frames(gw, 1)[0])
    meas = m.read()
    assert meas.operator_stop is True and meas.cap_valid == (False, False, False)


def test_the_e_stop_latches_the_tick_with_its_own_fault():
    """A measurement with the machine's stop flag (what `CanMachine` reads after the gateway's
    E-stop) latches the supervisor with ``operator_stop`` first, on that very tick, and the
    command is neutral from then on."""
    import kinematics as K
    from controller.loop import OPERATOR_STOP, ControllerConfig, controller_init, step
    from controller.types import Measurement

    cfg = ControllerConfig.build(K.default_machine(), 0.01)
    state = controller_init(cfg)
    nan3, no = (math.nan,) * 3, (False,) * 3
    meas = Measurement.checked(Measurement(1, math.nan, nan3, nan3, nan3, no, no, no, operator_stop=True))
    cmd, state, info = step(cfg, state, meas)
    assert info.faults[0] == OPERATOR_STOP and state.safety.latched
    assert state.safety.latch_reasons[0] == OPERATOR_STOP and cmd.valve == (0.0, 0.0, 0.0)


def test_read_waits_for_the_next_sample(buses):
    """With ``fresh_wait_s`` the read returns the new sample as soon as its frames are in."""
    a, b = buses
    m = CanMachine(a, fresh_wait_s=DEADLINE_S)
    try:
        send_sample(b, 1, 1.0)
        assert m.read().stamp_s == pytest.approx(1.0)
        send_sample(b, 2, 1.01)
        assert m.read().stamp_s == pytest.approx(1.01)
    finally:
        m.close()


# ------------------------------------------------------------------ the closed loop


def test_a_loam_dig_over_the_bus_matches_the_direct_one():
    """loam, seed 1, through the gateway emulator and `CanMachine` in lock-step against the
    direct run. What differs is only the frames' resolution: a transducer output by ≤ 0.05 mV
    (≤ 500 Pa on the 10 MPa/V transducers, 1/400 of the pressure noise's 200 kPa σ), a stroke
    not at all (the sensors' 0.1 mm is the frame's), a sample time by ≤ 0.05 ms of rounding
    (exact here: samples fall on whole 0.1 ms), a valve command by ≤ 1/64000. The loop
    answers those with changes well under 1 % of every figure (measured: 1e-4 of the fill,
    6e-5 of the peak force, 1e-3 of the estimate's RMS error): the fill within 0.005, the
    peak digging force and its estimate within 0.5 %, the estimate's RMS error within 2 % of
    itself. The run over the bus is deterministic: twice, the same figures to the bit."""
    from canbus.gateway import LockstepLink
    from digloop.experiment import run_dig

    links = []

    def link(plant):
        links.append(LockstepLink(plant, f"canbus-loam-{uuid.uuid4().hex}"))
        return links[-1]

    try:
        direct = run_dig("loam", seed=1)
        bus = run_dig("loam", seed=1, link=link)
        again = run_dig("loam", seed=1, link=link)
    finally:
        for lk in links:
            lk.close()
    for lk in links:
        assert lk.machine.fault is None or lk.machine.fault.kind == "closed"
        assert lk.gateway.refused == 0
    assert (bus.finished, bus.stopped, bus.sensor_faults) == (direct.finished, direct.stopped, direct.sensor_faults)
    assert bus.finished and not bus.stopped
    assert bus.sim_time_s == direct.sim_time_s
    assert abs(bus.fill_frac - direct.fill_frac) <= 0.005
    assert bus.peak_digging_force_n == pytest.approx(direct.peak_digging_force_n, rel=0.005)
    assert bus.peak_digging_force_est_n == pytest.approx(direct.peak_digging_force_est_n, rel=0.005)
    assert bus.estimator_rms_error_n == pytest.approx(direct.estimator_rms_error_n, rel=0.02)
    same = ("fill_frac", "peak_digging_force_n", "estimator_rms_error_n", "tracking_rms_m", "payload_kg")
    assert [getattr(again, k) for k in same] == [getattr(bus, k) for k in same]


def test_dig_over_the_bus_from_the_command_line_sees_the_same_faults(tmp_path, capsys):
    """``digloop dig --bus virtual`` on the faults scenario (link IMUs fitted: their frames too)
    against the direct run: the same sensor faults at the same times and the same stop, the
    figures within the frames' resolution (the closed-loop test above); the run log says it
    ran over the bus."""
    import json

    from digloop.cli import main
    from runlog import read_run_log

    assert main(["dig", "--scenario", "faults", "--bus", "virtual", "--json", "--out", str(tmp_path), "--quiet"]) == 0
    bus = json.loads(capsys.readouterr().out)["runs"][0]
    assert main(["dig", "--scenario", "faults", "--json", "--quiet"]) == 0
    direct = json.loads(capsys.readouterr().out)["runs"][0]
    assert bus["sensor_faults"] == direct["sensor_faults"] and len(bus["sensor_faults"]) >= 3
    assert bus["stop_reasons"] == direct["stop_reasons"] and bus["sim_time_s"] == direct["sim_time_s"]
    assert any(".imu" in f[1] for f in bus["sensor_faults"])
    assert abs(bus["fill_frac"] - direct["fill_frac"]) <= 0.005
    assert bus["peak_digging_force_n"] == pytest.approx(direct["peak_digging_force_n"], rel=0.005)
    (log,) = tmp_path.glob("run_*.parquet")
    _, meta = read_run_log(log)
    assert meta["bus"] == "virtual"


@pytest.mark.parametrize("extra", [["--engine", "ray"], ["--spawn"], ["--refine", "--envelope", "e.json"]])
def test_dig_over_the_bus_refuses_what_it_cannot_do(extra, capsys):
    from digloop.cli import main

    assert main(["dig", "--bus", "virtual", *extra]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and any(o in err for o in ("--bus", "--refine", "--spawn")), err
