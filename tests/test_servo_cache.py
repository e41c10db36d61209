"""The kept servo designs (digloop.servo_cache): a hit is the fresh design bit for bit, and
anything the design depends on that changes, or a cache file that is not whole, is a miss."""

from __future__ import annotations

import dataclasses
import json

import pytest

import kinematics as K
from controller import servo
from digloop import servo_cache

PERIOD_S = 0.01


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A cache in a temporary XDG_CACHE_HOME, and a count of the designs actually made."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    made = []
    design = servo.design_servo

    def counted(models, period_s, **kw):
        made.append((tuple(m.v_max_extend_mps for m in models), period_s))
        return design(models, period_s, **kw)

    monkeypatch.setattr(servo, "design_servo", counted)
    return servo_cache.cache_file(), made


def test_the_cache_lives_in_xdg_cache_home(cache, tmp_path):
    path, _ = cache
    assert path == tmp_path / "digloop" / servo_cache.FILE_NAME


def test_a_hit_is_the_fresh_design_bit_for_bit(cache):
    path, made = cache
    m = K.default_machine()
    first = servo_cache.servo_gains(m, PERIOD_S)
    assert len(made) == 1 and path.is_file()
    again = servo_cache.servo_gains(m, PERIOD_S)
    assert len(made) == 1  # from the file
    fresh = servo.cylinder_models(m)
    assert again == first == servo.ServoGains(PERIOD_S, first.loops)
    for a, b in zip(again.loops, first.loops):
        assert [getattr(a, f.name) for f in dataclasses.fields(a)] == [getattr(b, f.name) for f in dataclasses.fields(b)]
    assert [lg.v_max_extend_mps for lg in again.loops] == [mdl.v_max_extend_mps for mdl in fresh]
    data = json.loads(path.read_text())
    assert data["format"] == servo_cache.FORMAT and len(data["designs"]) == 1


def test_a_changed_machine_or_period_misses(cache):
    path, made = cache
    m = K.default_machine()
    servo_cache.servo_gains(m, PERIOD_S)
    bigger = dataclasses.replace(m, cylinders=(dataclasses.replace(m.cylinders[0], bore_m=m.cylinders[0].bore_m * 1.1),
                                               *m.cylinders[1:]))
    g = servo_cache.servo_gains(bigger, PERIOD_S)
    assert len(made) == 2
    assert g.loops[0].v_max_extend_mps == servo.cylinder_models(bigger)[0].v_max_extend_mps
    servo_cache.servo_gains(m, 0.005)
    assert len(made) == 3
    servo_cache.servo_gains(K.shipped_machine("mini"), PERIOD_S)
    assert len(made) == 4
    assert len(json.loads(path.read_text())["designs"]) == 4
    servo_cache.servo_gains(bigger, PERIOD_S)  # every one kept
    assert len(made) == 4


def test_the_key_covers_the_servo_source_and_the_settings(monkeypatch, tmp_path):
    models = servo.cylinder_models(K.default_machine())
    key = servo_cache.design_key(models, PERIOD_S)
    assert servo_cache.design_key(models, PERIOD_S, {"ms_max": 1.7}) != key
    changed = tmp_path / "servo.py"
    changed.write_text(open(servo.__file__).read() + "\n# changed\n")
    monkeypatch.setattr(servo, "__file__", str(changed))
    assert servo_cache.design_key(models, PERIOD_S) != key


@pytest.mark.parametrize("damage", ["not json {", json.dumps({"format": "other", "version": 1, "designs": {}}),
                                    "truncate", "bad entry"])
def test_a_damaged_cache_is_a_miss_and_is_replaced(cache, damage):
    path, made = cache
    m = K.default_machine()
    good = servo_cache.servo_gains(m, PERIOD_S)
    text = path.read_text()
    if damage == "truncate":
        path.write_text(text[: len(text) // 2])
    elif damage == "bad entry":
        data = json.loads(text)
        key = next(iter(data["designs"]))
        data["designs"][key]["loops"][1]["kp"] = 1.5  # a number, not float.hex
        path.write_text(json.dumps(data))
    else:
        path.write_text(damage)
    assert servo_cache.servo_gains(m, PERIOD_S) == good
    assert len(made) == 2
    servo_cache.servo_gains(m, PERIOD_S)
    assert len(made) == 2  # replaced by a whole one


def test_an_unwritable_cache_never_fails_the_run(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))  # digloop/ cannot be made under a file
    g = servo_cache.servo_gains(K.default_machine(), PERIOD_S)
    assert g.control_period_s == PERIOD_S


def test_the_cache_holds_at_most_max_entries(cache, monkeypatch):
    path, _ = cache
    monkeypatch.setattr(servo_cache, "MAX_ENTRIES", 2)
    m = K.default_machine()
    for period_s in (0.01, 0.005, 0.002):
        servo_cache.servo_gains(m, period_s)
    designs = json.loads(path.read_text())["designs"]
    models = servo.cylinder_models(m)
    assert list(designs) == [servo_cache.design_key(models, 0.005), servo_cache.design_key(models, 0.002)]


def test_controller_config_uses_the_kept_design(cache):
    _, made = cache
    m = K.default_machine()
    a = servo_cache.controller_config(m, PERIOD_S)
    b = servo_cache.controller_config(m, PERIOD_S)
    assert len(made) == 1 and a.servo == b.servo


def test_build_refuses_a_servo_of_another_period():
    from controller.loop import ControllerConfig

    m = K.default_machine()
    g = servo.design_servo(servo.cylinder_models(m), 0.005)
    with pytest.raises(ValueError, match="servo: designed for 0.005 s"):
        ControllerConfig.build(m, 0.01, servo=g)
