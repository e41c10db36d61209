"""The CAN adapter's refusals in the closed loop (`bench/can_faults.py`): one fault put on the
bus by the gateway emulator (`canbus.gateway.BusInjection`) during a dig over the virtual bus,
and what the controller does. The first 0.8 s of a loam dig per case, the injection at 0.5 s
(the approach: every check is live then); the bench injects in the drag of the whole dig and
prints the table."""

from __future__ import annotations

import dataclasses
import importlib.util
import sys
from pathlib import Path

import pytest

pytest.importorskip("can")
pytest.importorskip("cantools")

from canbus.gateway import INJECTION_KINDS, BusInjection  # noqa: E402
from sim.scenario import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
AT_S = 0.5


def _bench():
    name = "bench_can_faults"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, ROOT / "bench" / "can_faults.py")
        sys.modules[name] = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(sys.modules[name])
    return sys.modules[name]


def _case(kind, message="Strokes", scenario="loam", duration_s=0.8):
    sc = dataclasses.replace(load_scenario(scenario), duration_s=duration_s)
    return _bench().run_case(sc, kind, message, AT_S)


@pytest.mark.parametrize("kind, count", [("drop", None), ("freeze_counter", "frozen_counter"),
                                         ("counter_jump", "sequence_jumps"), ("corrupt", "bad_checksum"),
                                         ("foreign_source", "foreign_source")])
def test_a_stroke_frame_the_adapter_refuses_stops_the_machine_on_that_tick(kind, count):
    """The stroke frame of the sample at 0.5 s refused (or never sent): the strokes of that
    sample are missing, the sensing's ``missing`` latches the supervisor's stop on the same
    tick, and that tick's valve command is neutral; the adapter counted why."""
    r = _case(kind)
    assert r["stopped"] and r["stop_reasons"] == "length_sensor"
    assert r["detect_ms"] == 0.0 and r["neutral_ms"] == 0.0
    assert r["first_reason"].startswith("boom.length: missing")
    if count is not None:
        assert getattr(r["counts"], count) == 1
    assert r["adapter_fault"] is None


def test_one_lost_stroke_frame_is_a_missing_sample():
    """Every other stroke frame lost from 0.5 s: the first lost one (the sample at 0.51 s) has
    no strokes, which the tick treats as any sample that did not arrive — a stop, 10 ms after
    the injection. (The adapter's counter rule would accept the next frame: one lost frame is
    within ``max_lost_frames``; it is the sample that is incomplete.)"""
    r = _case("lose_every_other")
    assert r["stopped"] and r["stop_reasons"] == "length_sensor"
    assert r["detect_ms"] == 10.0 and r["neutral_ms"] == 10.0


def test_a_corrupted_pressure_frame_stops_on_the_pressures():
    r = _case("corrupt", "CapPressures")
    assert r["stopped"] and r["stop_reasons"] == "pressure_sensor"
    assert r["first_reason"].startswith("boom.cap: missing") and r["counts"].bad_checksum >= 1


def test_an_error_frame_stops_the_machine_through_the_adapter():
    r = _case("error_frame")
    assert r["adapter_fault"] == "bus_error" and r["stopped"] and r["neutral_ms"] == 0.0


def test_the_gateways_e_stop_stops_the_tick_as_an_operator_stop():
    r = _case("e_stop")
    assert r["adapter_fault"] == "e_stop" and r["stopped"]
    assert r["stop_reasons"].startswith("operator_stop") and r["first_reason"].startswith("operator: operator_stop")


def test_a_lost_imu_degrades_the_dig_without_a_stop():
    """The stick IMU's frames dropped from 0.5 s (loam_mismatch, IMUs fitted): ``stick.imu:
    missing`` at once, the estimator carries on without that IMU, no stop."""
    r = _case("drop", "ImuStick", "loam_mismatch", duration_s=1.0)
    assert not r["stopped"] and r["stop_reasons"] == "-"
    assert r["detect_ms"] == 0.0 and r["first_reason"].startswith("stick.imu: missing")


@pytest.mark.parametrize("field, value, match", [
    ("kind", "melt", r"kind: must be one of drop, freeze_counter"),
    ("start_s", -1.0, r"start_s: must be a finite number ≥ 0"),
    ("start_s", float("nan"), r"start_s: must be a finite number ≥ 0"),
    ("duration_s", 0.0, r"duration_s: must be a number > 0"),
    ("message", "ValveCommand", r"message: must be a sensor or status message of the DBC"),
])
def test_a_bad_injection_names_its_field(field, value, match):
    kw = {"kind": "drop", "start_s": 1.0, "message": "Strokes", field: value}
    with pytest.raises(ValueError, match=match):
        BusInjection(**kw)


def test_every_kind_is_described():
    assert set(INJECTION_KINDS) == {"drop", "freeze_counter", "counter_jump", "corrupt", "foreign_source",
                                    "lose_every_other", "error_frame", "e_stop"}
