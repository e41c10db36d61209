"""The envelope logic's pure step: its reaction to a force above, inside and below the band,
with persistence, hysteresis, rate limits and bounds; and the tick without an envelope is the
nominal plan's."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import envelope as E
from controller import envelope_logic as L
from conftest import assert_close, texts

DT = 0.01
RAISE_MAX, DEEPEN_MAX = 0.25, 0.2


def _band(lo: float = 20e3, hi: float = 60e3, n: int = 10) -> E.Envelope:
    """An envelope whose P band is [lo, hi] everywhere: min = lo, max = hi (one run, two
    samples per bin)."""
    s = np.repeat((np.arange(n) + 0.5) / n, 2)
    lows = np.tile([lo, hi], n)
    return E.learn([E.run_from_samples(s, {c: lows for c in E.CHANNELS})], n)


def _cfg(lo: str = "min", **kw) -> L.EnvelopeLogicConfig:
    """The logic on `_band`, with a back-off of 0.1 of progress down to s = 0.1 and the below
    side held 0.05 of progress past a stall (fields given directly, not through a plan)."""
    look = _band().lookup("P", lo, "max")
    kw = {"back_off_ds": 0.1, "back_min_s": 0.1, "hold_ds": 0.05, **kw}
    return L.EnvelopeLogicConfig(look, "progress", 1.0, DT, RAISE_MAX, DEEPEN_MAX, **kw)


def _drive(cfg, forces, s=0.5, digging=True, cutting=True, state=None, start=(0.0, 1.0), ds=None, bank=math.nan):
    """The decisions of ``forces`` tick by tick, each tick's modifiers fed to the next (as the
    tick's state carries them); ``start`` the modifiers before the first. ``ds``: progress per
    tick at speed scale 1 (the path moves by ds × speed scale; None: s stays). ``bank``: the
    contents estimate's bank volume, m³, every tick."""
    state = L.init(cfg) if state is None else state
    depth, speed = start
    out = []
    for p in forces:
        d, state = L.step(cfg, state, s, p, digging, cutting, depth, speed, math.nan, bank)
        depth, speed = d.depth_offset_m, d.speed_scale
        if ds is not None:
            s += ds * speed
        out.append(d)
    return out, state


ABOVE = 60e3 + 3e3 + 1.0  # just beyond the upper margin (default: the estimate's 3 kN, no part of the width)
BELOW = 20e3 - 3e3 - 1.0  # just beyond the lower one


def _kinds(out) -> list[str]:
    return [r.kind for d in out for r in d.events]


def test_inside_the_band_nothing_changes():
    cfg = _cfg()
    out, st = _drive(cfg, [40e3] * 50)
    assert all(d.depth_offset_m == 0.0 and d.speed_scale == 1.0 and d.events == () for d in out)
    assert out[0][2:4] == (20e3, 60e3) and st.side == 0 and st.ticks == 50


def test_a_cap_pressure_near_relief_backs_off_with_the_force_inside_the_band():
    """The machine at its limit: the highest cap pressure above relief_frac of relief for
    persist_ticks backs off as a force above the band does, with P inside the band; just under
    it, without a relief pressure (the default) or without a pressure (NaN), nothing happens."""
    relief = 35e6

    def drive(cfg, p_cap):
        state, out = L.init(cfg), []
        for _ in range(5):
            d, state = L.step(cfg, state, 0.5, 40e3, True, True, 0.0, 1.0, p_cap)
            out.append(d)
        return out

    at_limit = _cfg(persist_ticks=5, relief_pa=relief, relief_frac=0.9)
    out = drive(at_limit, 0.9 * relief + 1.0)
    assert _kinds(out) == ["above"] and out[4].speed_scale < 0.0
    for cfg, p_cap in ((at_limit, 0.9 * relief - 1.0), (_cfg(persist_ticks=5), relief), (at_limit, math.nan)):
        assert _kinds(drive(cfg, p_cap)) == []


def test_above_the_band_backs_off_raises_the_cut_and_resumes():
    """Beyond the upper margin for persist_ticks: the path reverses at once, the cut rises by
    raise_step_m at lift_rate_mps while the path runs back by back_off_ds (the bucket not known:
    at once), the path waits at its end until the cut is up, then goes forwards again with its
    speed recovering at speed_rate_per_s."""
    cfg = _cfg(persist_ticks=5, raise_step_m=0.1, lift_rate_mps=0.3, back_speed_scale=1.0, speed_rate_per_s=2.0)
    out, st = _drive(cfg, [ABOVE] * 5, s=0.5)
    assert all(d.events == () and d.speed_scale == 1.0 for d in out[:4])
    assert _kinds(out) == ["above"] and out[4].events[0].where == "envelope"
    assert texts(out[4].events) == ("envelope: above (P = 63.0 kN > 60.0 kN at s = 0.500: backing off, depth offset to -0.100 m)",)
    assert out[4].speed_scale == -1.0 and out[4].depth_offset_m == 0.0
    assert st.side == 1 and st.back_to_s == pytest.approx(0.4) and st.raise_to_m == pytest.approx(-0.1)
    # backing off (the force while backing says nothing: it is ignored), 0.01 of progress a tick
    d0 = (out[4].depth_offset_m, out[4].speed_scale)
    back, st = _drive(cfg, [200e3] * 36, s=0.49, state=st, start=d0, ds=0.01)
    depths = [d.depth_offset_m for d in back]
    assert depths[:3] == pytest.approx([-0.003, -0.006, -0.009])  # 0.3 m/s × 10 ms a tick
    assert all(d.speed_scale == -1.0 for d in back[:9])  # back to s = 0.40 in 10 ticks
    assert all(d.speed_scale == 0.0 and not d.events for d in back[9:33])  # there, waiting for the cut to rise
    assert _kinds(back) == ["resume"] and back[33].events[0].kind == "resume" and depths[33] == pytest.approx(-0.1)
    assert back[33].speed_scale == 0.0 and back[34].speed_scale == pytest.approx(0.02) and st.side == 0


def test_a_back_off_the_arm_cannot_follow_ends_after_its_timeout():
    cfg = _cfg(persist_ticks=1, back_timeout_s=0.5)
    out, st = _drive(cfg, [ABOVE], s=0.5)
    back, st = _drive(cfg, [0.0] * 60, s=0.49, state=st, start=(out[0].depth_offset_m, out[0].speed_scale))
    assert _kinds(back) == ["resume"] and back[49].events and st.side == 0
    assert texts(back[49].events)[0].startswith("envelope: resume (backed off to s = 0.490 (timed out short of s = 0.400)")


def test_only_a_back_off_that_times_out_says_so():
    cfg = _cfg(persist_ticks=1, back_timeout_s=0.5)
    out, st = _drive(cfg, [ABOVE], s=0.5)
    start = (out[0].depth_offset_m, out[0].speed_scale)
    stuck, _ = _drive(cfg, [0.0] * 50, s=0.49, state=st, start=start)
    assert [d.timed_out for d in stuck] == [False] * 49 + [True]
    reached, _ = _drive(cfg, [40e3] * 200, s=0.5, state=st, start=start, ds=0.005)  # back at s = 0.4 in 20 ticks
    assert _kinds(reached) == ["resume"] and not any(d.timed_out for d in reached)


def test_a_back_off_ends_when_the_bucket_slides_on_and_not_while_it_is_held():
    """The path held at s = 0.49 while backing off: a bucket that slides on along the nominal
    path by more than back_off_ds (0.1) since the back-off's first tick ends it at once, timed
    out (the tick then follows it); one that stays where it stuck, or moves on by less, or is
    not known (NaN), waits for the timeout."""
    cfg = _cfg(persist_ticks=1, back_timeout_s=0.5)
    out, st = _drive(cfg, [ABOVE], s=0.5)
    assert math.isnan(st.bucket_from_s)

    def back(bucket):
        state, got = st, []
        for b in bucket:
            d, state = L.step(cfg, state, 0.49, 0.0, True, True, out[0].depth_offset_m, out[0].speed_scale, math.nan,
                              math.nan, math.nan, math.nan, b)
            got.append(d)
        return got, state

    slid, st2 = back([0.50, 0.52, 0.56, 0.60, 0.61, 0.62])
    assert [d.timed_out for d in slid] == [False] * 4 + [True, False] and st2.side == 0
    assert texts(slid[4].events)[0].startswith("envelope: resume (backed off to s = 0.490 (slid on to s = 0.610, short of s = 0.400)")
    for bucket in ([0.50] * 50, [0.50 + 0.001 * k for k in range(50)], [math.nan] * 50):
        held, _ = back(bucket)
        assert [d.timed_out for d in held] == [False] * 49 + [True]
        assert "timed out short of" in texts(held[49].events)[0]


def test_a_back_off_starts_where_the_bucket_stands_and_raises_the_cut_once_it_is_off_the_face():
    """The first tick of a back-off with the bucket known moves the path to it (``s_to``, the
    depth offset through it, within the plan's range) and the back-off's end to back_off_ds
    behind it; the cut then rises only once the bucket has come clear_ds back (on the nominal
    path) from where it stuck, and the path waits at its end until the cut is up."""
    cfg = _cfg(persist_ticks=1, clear_ds=0.01, lift_rate_mps=1.0)  # 1 cm a tick
    out, st = _drive(cfg, [ABOVE], s=0.5)
    depth, speed = out[0].depth_offset_m, out[0].speed_scale

    def tick(state, s, depth, speed, bucket_s, bucket_depth, bucket_s0):
        return L.step(cfg, state, s, 0.0, True, True, depth, speed, math.nan, math.nan, bucket_s, bucket_depth, bucket_s0)

    # the path ran 0.03 ahead of a bucket that stands 2 cm below the plan's cut
    d, st1 = tick(st, 0.5, depth, speed, 0.47, 0.02, 0.47)
    assert d.s_to == 0.47 and d.depth_offset_m == 0.02 and st1.back_to_s == pytest.approx(0.37) and not d.events
    assert st1.bucket_from_s == 0.47 and not st1.back_clear
    # still in the face (back by less than clear_ds): the cut holds its depth
    d2, st2 = tick(st1, 0.46, d.depth_offset_m, d.speed_scale, math.nan, math.nan, 0.465)
    assert math.isnan(d2.s_to) and d2.depth_offset_m == 0.02 and not st2.back_clear
    # off the face: it rises, and keeps rising wherever the bucket is after
    d3, st3 = tick(st2, 0.45, d2.depth_offset_m, d2.speed_scale, math.nan, math.nan, 0.459)
    assert d3.depth_offset_m == pytest.approx(0.01) and st3.back_clear
    d4, st4 = tick(st3, 0.44, d3.depth_offset_m, d3.speed_scale, math.nan, math.nan, 0.47)
    assert d4.depth_offset_m == pytest.approx(0.0) and st4.back_clear
    # at the end of the back-off the path waits until the cut is up (raise_to -0.1), then resumes
    state, dd, sp, kinds = st4, d4.depth_offset_m, d4.speed_scale, []
    for _ in range(12):
        d, state = tick(state, 0.37, dd, sp, math.nan, math.nan, 0.4)
        dd, sp = d.depth_offset_m, d.speed_scale
        kinds.append((round(dd, 6), sp, [e.kind for e in d.events]))
    assert kinds[0] == (-0.01, 0.0, []) and kinds[9][:2] == (-0.1, 0.0) and kinds[10] == (-0.1, 0.0, ["resume"])
    assert state.side == 0
    # a bucket deeper than the plan may deepen: the offset stays in the plan's range
    d, _ = tick(st, 0.5, depth, speed, 0.47, 0.5, 0.47)
    assert d.depth_offset_m == DEEPEN_MAX


def test_a_back_off_s_first_tick_keeps_the_cut_and_its_end_in_the_plan_s_range():
    """Where the bucket stands sets the path only with both its progress and depth known, on
    the first tick alone; the depth offset through it stays within [-raise_max_m, deepen_max_m]
    and the back-off's end no lower than back_min_s, and never ahead of where it was to end
    (back_off_ds behind the path where the back-off began)."""
    cfg = _cfg(persist_ticks=1)
    out, st = _drive(cfg, [ABOVE], s=0.5)
    assert st.back_to_s == pytest.approx(0.4)
    depth, speed = out[0].depth_offset_m, out[0].speed_scale

    def tick(state, s, bucket_s, bucket_depth, bucket_s0):
        return L.step(cfg, state, s, 0.0, True, True, depth, speed, math.nan, math.nan, bucket_s, bucket_depth, bucket_s0)

    high, st1 = tick(st, 0.5, 0.47, -0.4, 0.47)  # the bucket 0.4 m above the plan's cut
    assert high.s_to == 0.47 and high.depth_offset_m == -RAISE_MAX and st1.back_to_s == pytest.approx(0.37)
    assert st1.side == 1  # still backing off
    near, st2 = tick(st, 0.5, 0.15, 0.0, 0.15)  # 0.1 behind the bucket is below back_min_s
    assert near.s_to == 0.15 and st2.back_to_s == 0.1
    ahead, st3 = tick(st, 0.5, 0.53, 0.0, 0.53)  # the bucket ahead of the path
    assert ahead.s_to == 0.53 and st3.back_to_s == st.back_to_s
    unknown, st4 = tick(st, 0.5, 0.47, math.nan, 0.47)  # its depth unknown: the path stays
    assert math.isnan(unknown.s_to) and unknown.depth_offset_m == depth and st4.back_to_s == st.back_to_s
    later, _ = tick(st1, 0.46, 0.30, 0.1, 0.465)  # only the first tick moves the path
    assert math.isnan(later.s_to) and later.depth_offset_m == pytest.approx(depth - cfg.lift_rate_mps * DT)  # off the face: rising


def test_a_back_off_raises_the_cut_only_once_the_bucket_is_more_than_clear_ds_back():
    """From where it stuck (s = 0.5 on the nominal path), clear_ds = 0.0625 back: at exactly
    that the bucket is still taken to be in the face; beyond it the cut rises (1 cm a tick)."""
    cfg = _cfg(persist_ticks=1, clear_ds=0.0625, lift_rate_mps=1.0)
    out, st = _drive(cfg, [ABOVE], s=0.5)

    def tick(state, depth, bucket_s, bucket_depth, bucket_s0):
        return L.step(cfg, state, 0.45, 0.0, True, True, depth, -1.0, math.nan, math.nan, bucket_s, bucket_depth, bucket_s0)

    d, st = tick(st, out[0].depth_offset_m, 0.5, 0.0, 0.5)
    d, st = tick(st, d.depth_offset_m, math.nan, math.nan, 0.4375)
    assert d.depth_offset_m == 0.0 and not st.back_clear
    d, st = tick(st, d.depth_offset_m, math.nan, math.nan, 0.4374)
    assert d.depth_offset_m == pytest.approx(-0.01) and st.back_clear


def test_at_the_machine_s_limit_a_back_off_raises_the_cut_as_far_as_it_may_at_once():
    """A back-off the cap pressure started (the machine at its limit, where P tells nothing of
    how much harder the ground is) raises to -raise_max_m; one the band started by raise_step_m;
    ``relief_raise_max=False`` makes the cap pressure's a step too."""
    relief = 35e6
    for cfg, p_cap, p, want in (
        (_cfg(persist_ticks=1, relief_pa=relief), relief, 40e3, -RAISE_MAX),
        (_cfg(persist_ticks=1, relief_pa=relief), 0.5 * relief, ABOVE, -0.1),
        (_cfg(persist_ticks=1, relief_pa=relief, relief_raise_max=False), relief, 40e3, -0.1),
    ):
        _, st = L.step(cfg, L.init(cfg), 0.5, p, True, True, 0.0, 1.0, p_cap)
        assert st.side == 1 and st.raise_to_m == pytest.approx(want)


def test_following_the_bucket_keeps_a_raise_to_relax_and_waits_for_the_pull_to_let_go():
    """After a timed-out back-off the bucket was found ahead (`follow`): the offset is kept
    (raised or deepened), the path is past the stall from there, so a raised cut relaxes to the
    plan's depth at the relax rate, the below side and the winning back start there, and the
    cap-pressure trigger ignores the pressure the back-off's pull left until it has fallen
    under the trigger; a new rise then backs off again."""
    cfg = _won(persist_ticks=2, relief_pa=35e6)
    st = L.init(cfg)._replace(resume_s=0.6, backed_off=True)
    depth, st, why = L.follow(cfg, st, 0.40, 0.45, -0.2)
    assert depth == -0.2 and st.resume_s == 0.45 and st.backed_off and not st.relief_armed
    relaxed, _ = L.step(cfg, st, 0.45, 40e3, True, True, depth, 1.0, math.nan, math.nan)
    assert_close(relaxed.depth_offset_m, -0.2 + cfg.relax_rate_mps * DT, rtol=1e-12)
    assert texts((why,))[0].startswith("envelope: follow (the bucket is ahead of the path: on from s = 0.400 to 0.450")
    assert L.follow(cfg, st, 0.40, 0.45, 0.1)[0] == 0.1
    assert L.follow(cfg, L.init(cfg), 0.40, 0.45, 0.0)[1].backed_off  # from here the volume may need winning back

    def drive(pressures, state, s=0.46):
        out = []
        for p_cap in pressures:
            d, state = L.step(cfg, state, s, 40e3, True, True, 0.0, 1.0, p_cap, 0.5)
            out.append(d)
        return out, state

    high, low = 0.95 * 35e6, 0.5 * 35e6
    held, st2 = drive([high] * 20, st)
    assert _kinds(held) == [] and not st2.relief_armed
    again, st3 = drive([low] + [high] * 2, st2)
    assert _kinds(again) == ["above"] and st3.relief_armed
    fresh, _ = drive([high] * 2, L.init(cfg))  # armed from the start
    assert _kinds(fresh) == ["above"]


def test_a_back_off_raises_at_most_to_the_bound_and_runs_back_no_further_than_back_min_s():
    cfg = _cfg(persist_ticks=1, raise_step_m=0.2, lift_rate_mps=100.0)
    out, st = _drive(cfg, [ABOVE], s=0.15, start=(-0.1, 1.0))
    assert st.raise_to_m == -RAISE_MAX and st.back_to_s == 0.1
    back, st = _drive(cfg, [0.0] * 3, s=0.14, state=st, start=(out[0].depth_offset_m, out[0].speed_scale))
    assert back[0].depth_offset_m == -RAISE_MAX


def test_after_a_back_off_the_below_side_waits_until_the_path_is_past_where_it_stuck():
    cfg = _cfg(persist_ticks=1, below_persist_ticks=1)
    _, st = _drive(cfg, [ABOVE], s=0.5)
    assert st.resume_s == pytest.approx(0.55)  # the stall at 0.5 + hold_ds
    st = st._replace(side=0)  # the back-off done
    quiet, _ = _drive(cfg, [BELOW] * 3, s=0.54, state=st, start=(-0.1, 1.0))
    assert _kinds(quiet) == [] and quiet[-1].depth_offset_m == -0.1  # in its own trench: no deepening, no relaxing
    past, _ = _drive(cfg, [BELOW] * 3, s=0.56, state=st, start=(-0.1, 1.0))
    assert _kinds(past) == ["below"] and past[-1].depth_offset_m > -0.1


def test_past_the_obstacle_a_raised_cut_relaxes_to_the_plan():
    cfg = _cfg(relax_rate_mps=0.1)
    st = L.init(cfg)._replace(resume_s=0.55)
    held, _ = _drive(cfg, [40e3] * 3, s=0.5, state=st, start=(-0.1, 1.0))
    assert [d.depth_offset_m for d in held] == [-0.1] * 3
    out, _ = _drive(cfg, [40e3] * 200, s=0.6, state=st, start=(-0.1, 1.0))
    assert out[0].depth_offset_m == pytest.approx(-0.099) and out[-1].depth_offset_m == 0.0
    deep, _ = _drive(cfg, [40e3] * 3, s=0.6, state=st, start=(0.1, 1.0))  # a deepened cut is kept
    assert [d.depth_offset_m for d in deep] == [0.1] * 3


# a nominal sweep of 1 m³ per unit of progress, over a cut ending at s = 0.8, 1 m wide, on a
# 10 m path: at s = 0.5 the cut ahead is 3 m long, and a loss of 0.3 m³ asks for 0.1 m deeper
_WIN = L.WinBack(tuple(np.linspace(0.0, 1.0, 101)), 0.01, 0.0, 1.0, 0.8, 10.0)


def _won(**kw) -> L.EnvelopeLogicConfig:
    return _cfg(win_back=_WIN, relax_rate_mps=0.1, depth_rate_mps=0.2, **kw)


def test_past_the_obstacle_the_cut_deepens_until_the_lost_volume_is_won_back():
    cfg = _won()
    st = L.init(cfg)._replace(resume_s=0.45, backed_off=True)
    assert _WIN.depth_m(0.5, 0.5 - 0.3) == pytest.approx(0.1)
    out, _ = _drive(cfg, [40e3] * 150, s=0.5, state=st, start=(-0.05, 1.0), bank=0.5 - 0.3)
    depths = [d.depth_offset_m for d in out]
    assert depths[0] == pytest.approx(-0.049)  # up to the plan's depth at the relax rate, 1 mm a tick
    assert depths[40] - depths[39] == pytest.approx(0.001) and depths[70] - depths[69] == pytest.approx(0.002)  # then 2 mm
    assert depths[-1] == pytest.approx(0.1) and max(depths) == depths[-1]  # the deeper cut, no further
    assert _kinds(out) == []


def test_a_volume_won_back_lets_the_cut_return_to_the_plan_s_depth():
    cfg = _won()
    st = L.init(cfg)._replace(resume_s=0.45, backed_off=True)
    out, _ = _drive(cfg, [40e3] * 60, s=0.5, state=st, start=(0.1, 1.0), bank=0.5)  # nothing lost (any more)
    assert out[0].depth_offset_m == pytest.approx(0.098) and out[-1].depth_offset_m == 0.0
    over, _ = _drive(cfg, [40e3] * 3, s=0.5, state=st, start=(0.0, 1.0), bank=0.9)  # more than nominal
    assert [d.depth_offset_m for d in over] == [0.0] * 3


def test_from_the_plan_s_depth_the_cut_deepens_at_the_deepening_rate_and_stops_at_its_target():
    """Relaxing (0.1 m/s) is for a raised cut: from the plan's depth itself a loss deepens the
    cut at the deepening rate (0.2 m/s, 2 mm a tick); moving back, the cut stops at the depth
    the loss asks for (the plan's, nothing lost), not a step past it."""
    cfg = _won()
    st = L.init(cfg)._replace(resume_s=0.45, backed_off=True)
    deeper, _ = _drive(cfg, [40e3], s=0.5, state=st, start=(0.0, 1.0), bank=0.5 - 0.3)
    assert deeper[0].depth_offset_m == pytest.approx(0.002)
    back, _ = _drive(cfg, [40e3], s=0.5, state=st, start=(0.001, 1.0), bank=0.5)
    assert back[0].depth_offset_m == 0.0
    less, _ = _drive(cfg, [40e3], s=0.5, state=st, start=(0.101, 1.0), bank=0.5 - 0.3)
    assert less[0].depth_offset_m == _WIN.depth_m(0.5, 0.5 - 0.3) == pytest.approx(0.1)


def test_a_loss_the_range_cannot_win_back_deepens_to_its_bound():
    cfg = _won()
    st = L.init(cfg)._replace(resume_s=0.45, backed_off=True)
    out, _ = _drive(cfg, [40e3] * 200, s=0.79, state=st, start=(0.0, 1.0), bank=0.0)
    assert out[-1].depth_offset_m == DEEPEN_MAX


def test_nothing_is_won_back_without_a_back_off_before_the_hold_or_without_the_contents():
    cfg = _won()
    st = L.init(cfg)._replace(resume_s=0.45, backed_off=True)
    nominal, _ = _drive(cfg, [40e3] * 20, s=0.5, bank=0.0)  # a dig that never backed off
    held, _ = _drive(cfg, [40e3] * 20, s=0.44, state=st, start=(-0.05, 1.0), bank=0.0)  # still in its own trench
    unknown, _ = _drive(cfg, [40e3] * 80, s=0.5, state=st, start=(-0.05, 1.0))  # NaN contents: back to the plan
    assert [d.depth_offset_m for d in nominal] == [0.0] * 20
    assert [d.depth_offset_m for d in held] == [-0.05] * 20
    assert unknown[-1].depth_offset_m == 0.0
    no_win, _ = _drive(_cfg(relax_rate_mps=0.1), [40e3] * 80, s=0.5, state=st, start=(-0.05, 1.0), bank=0.0)
    assert no_win[-1].depth_offset_m == 0.0  # without a WinBack the raised cut only relaxes


def test_a_back_off_marks_the_dig_as_backed_off():
    cfg = _won(persist_ticks=1)
    _, st = _drive(cfg, [40e3] * 3)
    assert not st.backed_off
    _, st = _drive(cfg, [ABOVE], state=st)
    assert st.backed_off
    _, st = _drive(cfg, [40e3] * 300, state=st, ds=0.001)  # resumed and on
    assert st.side == 0 and st.backed_off


def test_the_nominal_sweep_is_the_plan_s_bite():
    """The sweep at the end of the drag is the bite's cross-section: the drag's depth D times
    its length plus the penetration's triangle D² / (2 tan α), times the width, within the
    profile's cells (taken whole: at most a cell more at either end, 2 c D w)."""
    from controller.fill import FillConfig

    import kinematics as K

    m = K.default_machine()
    plan = _plan()
    fill = FillConfig.for_plan(plan, m)
    win = L.WinBack.for_plan(plan, fill)
    d = plan.depth_m
    bite = m.bucket_width_m * (d * plan.drag_length_m + d * d / (2.0 * math.tan(plan.penetrate_angle_rad)))
    swept = np.interp(plan.s_ends[2], np.arange(len(win.bank_m3)) * win.ds, win.bank_m3)
    assert abs(swept - bite) <= 2 * fill.cell_m * d * m.bucket_width_m
    # an empty bucket at the end of the drag: the whole sweep lost, over the shortest cut ahead
    assert win.depth_m(plan.s_ends[2], 0.0) == pytest.approx((swept - win.overfill_m3) / (win.width_m * L._AHEAD_MIN_M))
    assert win.bank_m3[0] == 0.0 and all(b >= a for a, b in zip(win.bank_m3, win.bank_m3[1:]))
    assert win.overfill_m3 == max(0.0, win.bank_m3[-1] - fill.max_bank_m3)
    assert L.EnvelopeLogicConfig.for_envelope(_band(), plan, DT, fill=fill).win_back == win
    assert L.EnvelopeLogicConfig.for_envelope(_band(), plan, DT).win_back is None


# a sweep counted from an earlier cut (0.3 m³ at s = 0), sampled every 0.25 of progress, over a
# cut 2 m wide ending at s = 0.75 on a 10 m path
_SWEEP = L.WinBack((0.3, 0.9, 1.2, 1.5, 1.6), 0.25, 0.0, 2.0, 0.75, 10.0)


def test_the_nominal_sweep_is_read_at_its_samples_and_linearly_between_them():
    # at a sample the nominal is the sample itself: contents equal to it lose nothing, exactly
    assert _SWEEP.depth_m(0.0, 0.3) == 0.0 and _SWEEP.depth_m(0.25, 0.9) == 0.0
    # an empty bucket at s = 0.25: 0.9 m³ lost over the 5 m of cut ahead, 2 m wide
    assert _SWEEP.depth_m(0.25, 0.0) == pytest.approx(0.9 / (2.0 * 5.0))
    # halfway between samples, halfway between their volumes: 0.6 m³ at s = 0.125 (6.25 m ahead),
    # 1.05 m³ at s = 0.375 (3.75 m ahead)
    assert _SWEEP.depth_m(0.125, 0.0) == pytest.approx(0.6 / (2.0 * 6.25))
    assert _SWEEP.depth_m(0.375, 0.0) == pytest.approx(1.05 / (2.0 * 3.75))


def test_before_its_start_and_past_its_end_the_nominal_sweep_is_its_first_and_last_volume():
    # before s = 0 the path has swept what it had at 0: 0.3 m³, over the 12.5 m ahead of s = -0.5
    assert _SWEEP.depth_m(-0.5, 0.0) == pytest.approx(0.3 / (2.0 * 12.5))
    assert _SWEEP.depth_m(-0.5, 0.3) == 0.0
    # from the last sample on, 1.6 m³: 0.1 m³ short over the shortest cut ahead (past the cut's end)
    for s in (1.0, 1.1, 2.0):
        assert _SWEEP.depth_m(s, 1.5) == pytest.approx(0.1 / (2.0 * L._AHEAD_MIN_M))
        assert _SWEEP.depth_m(s, 1.6) == 0.0


def test_a_loss_up_to_the_overfill_costs_nothing_and_beyond_it_only_the_excess():
    win = dataclasses.replace(_SWEEP, overfill_m3=0.2)
    assert win.depth_m(0.5, 1.05) == 0.0  # 0.15 m³ lost, less than the bucket could not hold anyway
    assert win.depth_m(0.5, 0.5) == pytest.approx((0.7 - 0.2) / (2.0 * 2.5))  # 0.7 lost, 2.5 m ahead


def test_two_samples_make_a_sweep():
    win = L.WinBack((0.0, 1.0), 1.0, 0.0, 1.0, 1.0, 1.0)
    assert win.depth_m(0.5, 0.0) == pytest.approx(0.5 / (1.0 * 0.5))


def test_a_bite_larger_than_the_bucket_overfills_it_by_the_whole_sweep_s_excess():
    """With a bucket holding 0.4 m³ of bank, the overfill is what the sweep to the end of the
    curl takes beyond that: at least the bite at the end of the drag (D L + D² / (2 tan α)) w,
    within the profile's cells, beyond 0.4 m³."""
    from controller.fill import FillConfig

    import kinematics as K

    m = K.default_machine()
    plan = _plan()
    fill = dataclasses.replace(FillConfig.for_plan(plan, m), capacity_m3=0.4 * 1.25, swell=1.25)
    assert fill.max_bank_m3 == pytest.approx(0.4)
    win = L.WinBack.for_plan(plan, fill)
    d = plan.depth_m
    bite = m.bucket_width_m * (d * plan.drag_length_m + d * d / (2.0 * math.tan(plan.penetrate_angle_rad)))
    assert win.overfill_m3 >= bite - 2 * fill.cell_m * d * m.bucket_width_m - 0.4 > 0.0
    assert win.overfill_m3 == pytest.approx(win.bank_m3[-1] - 0.4)
    # sampled coarsely, the chords still cut at the last sample but one: the whole sweep is the last
    coarse = L.WinBack.for_plan(plan, fill, n=4)
    assert coarse.bank_m3[-2] < coarse.bank_m3[-1]
    assert coarse.overfill_m3 == pytest.approx(coarse.bank_m3[-1] - 0.4)


@pytest.mark.parametrize(("kw", "field"), [
    ({"bank_m3": (0.0,)}, "bank_m3"), ({"bank_m3": (0.0, math.nan)}, "bank_m3"), ({"bank_m3": (0.0, -0.1)}, "bank_m3"),
    ({"bank_m3": (0.0, math.inf)}, "bank_m3"), ({"ds": 0.0}, "ds"),
    ({"overfill_m3": -1.0}, "overfill_m3"), ({"width_m": 0.0}, "width_m"), ({"cut_end_s": 0.0}, "cut_end_s"),
    ({"length_m": math.inf}, "length_m"),
])
def test_win_back_errors_name_the_field(kw, field):
    with pytest.raises(ValueError, match=f"^{field}:"):
        dataclasses.replace(_WIN, **kw)


def test_below_the_band_deepens_until_the_force_is_back_over_the_lower_edge():
    """Hysteresis: started beyond the lower margin, released at the edge itself, each after
    below_persist_ticks."""
    cfg = _cfg(below_persist_ticks=3, depth_rate_mps=0.1)
    out, st = _drive(cfg, [BELOW] * 10 + [21e3] * 2 + [19e3] + [21e3] * 4)
    assert _kinds(out) == ["below", "inside"]
    assert out[2].events[0].kind == "below" and out[2].depth_offset_m == pytest.approx(0.001)
    assert out[9].depth_offset_m == pytest.approx(0.001 * 8)
    assert out[15].events[0].kind == "inside"  # 3 ticks in a row over 20 kN (the 19 kN tick restarted the count)
    assert out[14].depth_offset_m == pytest.approx(0.001 * 13)  # still deepening until the release
    assert out[16].depth_offset_m == out[15].depth_offset_m and st.side == 0


def test_before_below_from_s_the_below_side_is_off():
    """A site pass's penetrate phase has no lower edge (`digloop.site`): below the band there
    nothing starts until the path is past ``below_from_s``; then it does."""
    cfg = _cfg(below_persist_ticks=3, below_from_s=0.5)
    out, _ = _drive(cfg, [BELOW] * 10, s=0.45)
    assert _kinds(out) == [] and all(d.depth_offset_m == 0.0 for d in out)
    out, _ = _drive(cfg, [BELOW] * 10, s=0.5)
    assert _kinds(out) == ["below"]
    # the above side is not held back
    out, _ = _drive(_cfg(below_from_s=0.5), [ABOVE] * 12, s=0.45)
    assert "above" in _kinds(out)
    with pytest.raises(ValueError, match="^below_from_s"):
        _cfg(below_from_s=-0.1)


def test_the_deepening_is_bounded():
    cfg = _cfg(below_persist_ticks=1, depth_rate_mps=10.0)
    out, _ = _drive(cfg, [BELOW] * 5)
    assert out[-1].depth_offset_m == DEEPEN_MAX


def test_a_short_excursion_or_alternating_sides_do_not_start_an_adjustment():
    cfg = _cfg(persist_ticks=4, below_persist_ticks=4)
    out, st = _drive(cfg, [90e3, 90e3, 90e3, 40e3, 90e3, 90e3, 90e3, 1e3, 1e3, 1e3, 90e3])
    assert all(d.events == () and d.depth_offset_m == 0.0 for d in out) and st.side == 0


def test_outside_the_dig_outside_the_cut_and_without_an_estimate_nothing_is_decided():
    cfg = _cfg(persist_ticks=1, below_persist_ticks=1)
    out, st = _drive(cfg, [200e3] * 3, digging=False)
    assert all(d.events == () and math.isnan(d.lo_n) for d in out) and st == L.init(cfg)
    out, st = _drive(cfg, [200e3, 0.0, 200e3], cutting=False)  # curl, lift: the band is reported, no reaction
    assert all(d.events == () and d.depth_offset_m == 0.0 and d.speed_scale == 1.0 for d in out) and st.ticks == 3
    assert out[0].hi_n == 60e3
    out, st = _drive(cfg, [math.nan] * 3)
    assert all(d.events == () and d.depth_offset_m == 0.0 for d in out) and st.ticks == 3


def test_a_sample_indexed_band_is_read_at_the_dig_tick():
    rng_s = np.repeat((np.arange(4) + 0.5) / 4, 2)
    ramp = np.repeat([10e3, 20e3, 30e3, 40e3], 2) + np.tile([0.0, 1e3], 4)
    env = E.learn([E.run_from_samples(rng_s, {c: ramp for c in E.CHANNELS}, k=np.arange(8))], 4, "sample")
    cfg = L.EnvelopeLogicConfig.for_envelope(env, _plan(), DT, lo="min")
    out, _ = _drive(cfg, [0.0] * 8, s=0.0, cutting=False)  # the band follows the tick count, not s
    assert out[0].lo_n == 10e3 and out[-1].hi_n == 41e3


def _plan():
    import kinematics as K
    from controller.trajectory import DigPlan

    return DigPlan.for_machine(K.default_machine())


def test_for_envelope_takes_the_plan_s_range_and_scales_distances_by_its_drag():
    plan = _plan()
    cfg = L.EnvelopeLogicConfig.for_envelope(_band(), plan, DT, back_off_m=0.2, hold_m=0.5)
    per_m = (plan.s_ends[2] - plan.s_ends[1]) / plan.lengths_m[2]
    assert cfg.back_off_ds == pytest.approx(0.2 * per_m) and cfg.hold_ds == pytest.approx(0.5 * per_m)
    assert (cfg.raise_max_m, cfg.deepen_max_m, cfg.back_min_s) == (plan.raise_max_m, plan.deepen_max_m, plan.s_ends[0])
    # the default edges: the tolerance bounds, which for one run are its mean and its max
    assert (L.BAND_LO, L.BAND_HI) == ("lower", "upper") and cfg.band.at(0.5) == (40e3, 60e3)


def test_the_upper_edge_can_be_widened_along_the_path_and_the_lower_is_not():
    s = np.repeat((np.arange(5) + 0.5) / 5, 2)
    peaks = np.array([10e3, 20e3] * 2 + [10e3, 90e3] + [10e3, 20e3] * 2)
    env = E.learn([E.run_from_samples(s, {c: peaks for c in E.CHANNELS})], 5)
    cfg = L.EnvelopeLogicConfig.for_envelope(env, _plan(), DT, lo="min", widen_bins=1)
    assert cfg.band.hi == (20e3, 90e3, 90e3, 90e3, 20e3) and cfg.band.lo == (10e3,) * 5
    assert env.lookup("P", "min", "max", 1).hi == cfg.band.hi
    with pytest.raises(E.EnvelopeError, match="^widen_bins:"):
        env.lookup("P", "min", "max", -1)


def test_the_threshold_rule_backs_off_on_cap_pressure_and_never_deepens():
    plan = _plan()
    cfg = L.EnvelopeLogicConfig.threshold_rule(plan, 35e6, DT, persist_ticks=1)
    assert cfg.on_cap_pressure and cfg.band.at(0.5).hi == pytest.approx(31.5e6)
    out, st = _drive(cfg, [31.4e6, 31.6e6], s=0.5)
    assert _kinds(out) == ["above"] and out[1].speed_scale == -cfg.back_speed_scale
    out, _ = _drive(cfg, [0.0] * 100, s=0.5)
    assert _kinds(out) == [] and out[-1].depth_offset_m == 0.0


@pytest.mark.parametrize(("kw", "field"), [
    ({"margin_frac": -0.1}, "margin_frac"), ({"persist_ticks": 0}, "persist_ticks"),
    ({"below_persist_ticks": 1.5}, "below_persist_ticks"), ({"back_speed_scale": 0.0}, "back_speed_scale"),
    ({"depth_rate_mps": math.inf}, "depth_rate_mps"), ({"relax_rate_mps": -1.0}, "relax_rate_mps"),
    ({"back_off_ds": 0.0}, "back_off_ds"), ({"hold_ds": -0.1}, "hold_ds"), ({"back_timeout_s": 0.0}, "back_timeout_s"),
    ({"relief_pa": 0.0}, "relief_pa"), ({"relief_pa": math.nan}, "relief_pa"), ({"relief_frac": 1.5}, "relief_frac"),
])
def test_config_errors_name_the_field(kw, field):
    with pytest.raises(ValueError, match=f"^{field}:"):
        _cfg(**kw)


@pytest.mark.parametrize(("kw", "field"), [({"back_off_m": 0.0}, "back_off_m"), ({"hold_m": -0.1}, "hold_m")])
def test_for_envelope_errors_name_the_argument(kw, field):
    with pytest.raises(ValueError, match=f"^{field}:"):
        L.EnvelopeLogicConfig.for_envelope(_band(), _plan(), DT, **kw)


@pytest.mark.parametrize(("kw", "field"), [({"frac": 1.5}, "frac"), ({"relief_pa": 0.0}, "relief_pa")])
def test_threshold_rule_errors_name_the_argument(kw, field):
    args = {"relief_pa": 35e6, **kw}
    with pytest.raises(ValueError, match=f"^{field}:"):
        L.EnvelopeLogicConfig.threshold_rule(_plan(), args.pop("relief_pa"), DT, **args)


def test_the_tick_with_an_envelope_keeps_the_nominal_plan_inside_the_band():
    """A tick whose envelope band is wide enough never adjusts: the same commands as without."""
    import kinematics as K
    from controller.loop import ControllerConfig, controller_init, step
    from controller.trajectory import sample
    from sim.plant import SimMachine

    m = K.default_machine()
    plain = ControllerConfig.build(m, 0.01)
    wide = ControllerConfig.build(m, 0.01, envelope=_band(-1e9, 1e9))
    plant = SimMachine("loam", m, q0=sample(plain.plan, 0.0).q_rad)
    a, b = controller_init(plain), controller_init(wide)
    for _ in range(300):
        meas = plant.read()
        ca, a, ia = step(plain, a, meas)
        cb, b, ib = step(wide, b, meas)
        assert ca == cb and ib.envelope_events == ()
        plant.write(ca)
        plant.advance(plant.scenario.control_every_steps)
    assert b.path.mode == "dig" and not math.isnan(ib.band_n[0])


def test_a_boulder_dig_with_an_envelope_finishes():
    """The fixed plan stalls at the boulder (a rock it cannot dislodge, in the drag path) until
    it times out; with an envelope of eight loam digs the logic backs off and raises the cut
    over it, and the dig finishes with a fraction of the time at relief."""
    import kinematics as K
    from digloop.envelopes import learn_from_digs
    from digloop.experiment import run_dig

    env = learn_from_digs("loam", runs=8, seed=2000)
    fixed = run_dig("boulder", seed=1)
    adjusted = run_dig("boulder", seed=1, envelope=env)
    assert not fixed.finished and fixed.relief_time_s > 3.0, fixed
    assert fixed.peak_cap_pressure_pa >= K.default_machine().working_pressure_pa  # stalled at relief
    assert adjusted.finished and adjusted.adjustments >= 1, adjusted
    assert adjusted.relief_time_s < 0.5 * fixed.relief_time_s, (adjusted.relief_time_s, fixed.relief_time_s)


def test_an_envelope_of_three_digs_leaves_a_nominal_dig_alone():
    """An envelope of 3 loam digs (seeds 1000–1002): on a nominal loam dig of another seed the
    logic does nothing (no adjustment; the dig is the fixed plan's, to the bit of its fill), where
    the raw maxima of 3 digs made it back off (the README's first dig, seed 1: P = 85 kN over
    an edge of 60.9 kN, 80 % fill against 92 %)."""
    import kinematics as K
    from digloop.design_cache import controller_config
    from digloop.envelopes import learn_from_digs
    from digloop.experiment import run_dig

    env = learn_from_digs("loam", runs=3, seed=1000)
    fixed = run_dig("loam", seed=1)
    with_env = run_dig("loam", seed=1, envelope=env)
    assert with_env.adjustments == 0 and with_env.finished, with_env
    assert with_env.fill_frac == fixed.fill_frac and with_env.dig_time_s == fixed.dig_time_s
    # Hemami's raw maximum as the upper edge (and the former margin of a tenth of the band's
    # width): the same dig is adjusted
    cfg = controller_config(K.default_machine(), 0.01)
    raw = dataclasses.replace(cfg, envelope=L.EnvelopeLogicConfig.for_envelope(env, cfg.plan, 0.01, lo="min", hi="max",
                                                                               margin_frac=0.1))
    assert run_dig("loam", seed=1, config=raw).adjustments >= 1


def test_backing_off_the_tick_runs_the_path_back_with_the_bucket_held():
    """In the tick: a band far below the loam force makes the logic back off at the first
    chance; while it backs off, s falls, the boom and stick follow the path backwards and the
    bucket's reference is its own measured stroke (no turning back into the face). Once the path
    waits at its end for the cut to rise (speed 0), the bucket is free again."""
    import kinematics as K
    from controller.loop import ControllerConfig, controller_init, step
    from controller.trajectory import sample
    from sim.plant import SimMachine

    m = K.default_machine()
    cfg = ControllerConfig.build(m, 0.01, envelope=_band(0.0, 1e3))
    plant = SimMachine("loam", m, q0=sample(cfg.plan, 0.0).q_rad)
    st = controller_init(cfg)
    backing, kinds = [], []
    for _ in range(600):
        cmd, st, info = step(cfg, st, plant.read())
        kinds += [e.kind for e in info.envelope_events]
        if st.speed_scale < 0.0 and not info.envelope_events:  # backing off (not the tick that decided it)
            backing.append(info)
        if "resume" in kinds:
            break
        plant.write(cmd)
        plant.advance(plant.scenario.control_every_steps)
    assert kinds[:2] == ["above", "resume"] and len(backing) > 10
    # backwards (held while the arm lags the reversed path by more than the lag limit)
    assert all(b.s <= a.s for a, b in zip(backing, backing[1:])) and backing[-1].s < backing[0].s - 0.01
    held = backing[0].ram_length_ref_m[2]
    assert all(i.ram_length_ref_m[2] == held for i in backing) and math.isnan(st.path.bucket_hold_m)
    assert all(i.phase in ("penetrate", "drag") for i in backing)


# ------------------------------------------------------------------ edges, texts and bounds exactly


def _exact(**kw) -> L.EnvelopeLogicConfig:
    """Band [20, 60] kN, margin 0.25 × 40 kN + 2 kN = 12 kN: every edge a float exactly."""
    return _cfg(margin_frac=0.25, margin_n=2e3, persist_ticks=1, below_persist_ticks=1, **kw)


def test_the_margins_are_exclusive_and_the_release_edge_inclusive():
    cfg = _exact()
    assert _kinds(_drive(cfg, [72e3])[0]) == []  # at hi + margin exactly: not above
    assert _kinds(_drive(cfg, [72e3 + 1.0])[0]) == ["above"]
    assert _kinds(_drive(cfg, [8e3])[0]) == []  # at lo − margin exactly: not below
    assert _kinds(_drive(cfg, [8e3 - 1.0])[0]) == ["below"]
    assert _kinds(_drive(cfg, [15e3])[0]) == []  # inside the lower margin
    out, _ = _drive(cfg, [1e3, 20e3])  # released at the edge itself
    assert _kinds(out) == ["below", "inside"]
    out, _ = _drive(cfg, [1e3, 20e3 - 1.0])
    assert _kinds(out) == ["below"]


def test_the_below_and_inside_events_say_what_and_where():
    out, _ = _drive(_exact(), [1e3, 25e3], s=0.25)
    assert texts(out[0].events) == ("envelope: below (P = 1.0 kN < 20.0 kN at s = 0.250)",)
    assert texts(out[1].events) == ("envelope: inside (P = 25.0 kN back over 20.0 kN at s = 0.250)",)


def test_a_back_off_ends_at_back_to_itself_and_its_resume_says_so():
    cfg = _exact(lift_rate_mps=0.3)
    _, st = _drive(cfg, [80e3], s=0.5)
    assert st.back_to_s == 0.4  # 0.5 − back_off_ds, exactly
    out, st = _drive(cfg, [0.0], s=0.4, state=st, start=(-0.098, -1.0))
    assert texts(out[0].events) == ("envelope: resume (backed off to s = 0.400, depth offset -0.100 m)",)
    assert st.side == 0


def test_after_a_resume_the_next_back_off_needs_its_persistence_again():
    cfg = _cfg(persist_ticks=3)
    _, st = _drive(cfg, [ABOVE] * 3, s=0.5)
    out, st = _drive(cfg, [0.0], s=0.4, state=st, start=(-0.1, -1.0))  # resumed, the cut up
    out, st = _drive(cfg, [ABOVE] * 3, s=0.41, state=st, start=(out[0].depth_offset_m, out[0].speed_scale))
    assert [bool(d.events) for d in out] == [False, False, True]


def test_the_speed_recovers_to_one_and_no_further():
    cfg = _cfg(speed_rate_per_s=30.0)
    out, _ = _drive(cfg, [40e3] * 6, start=(0.0, 0.0))
    assert [d.speed_scale for d in out] == pytest.approx([0.3, 0.6, 0.9, 1.0, 1.0, 1.0])
    assert max(d.speed_scale for d in out) == 1.0


def test_the_below_side_and_the_relaxing_start_at_resume_s_itself():
    cfg = _exact(relax_rate_mps=0.1)
    st = L.init(cfg)._replace(resume_s=0.5)
    out, _ = _drive(cfg, [1e3], s=0.5, state=st)
    assert _kinds(out) == ["below"]
    out, _ = _drive(cfg, [40e3], s=0.5, state=st, start=(-0.1, 1.0))
    assert out[0].depth_offset_m == pytest.approx(-0.099)


def test_a_progress_band_is_read_at_s_and_a_sample_band_at_the_tick():
    s = np.repeat((np.arange(4) + 0.5) / 4, 2)
    ramp = np.repeat([10e3, 20e3, 30e3, 40e3], 2) + np.tile([0.0, 1e3], 4)
    env = E.learn([E.run_from_samples(s, {c: ramp for c in E.CHANNELS})], 4)
    cfg = L.EnvelopeLogicConfig.for_envelope(env, _plan(), DT, lo="min")
    out, _ = _drive(cfg, [0.0] * 5, s=0.875, cutting=False)  # many ticks, one position
    assert all(d.lo_n == 40e3 for d in out)
    env_k = E.learn([E.run_from_samples(s, {c: ramp for c in E.CHANNELS}, k=np.arange(8))], 4, "sample")
    cfg_k = L.EnvelopeLogicConfig.for_envelope(env_k, _plan(), DT, lo="min")
    out, _ = _drive(cfg_k, [0.0] * 12, s=0.0, cutting=False)
    # sample k at k / n_ref of the path (n_ref = 8): bin centres at 1, 3, 5, 7; past the last, the last
    assert [out[k].lo_n for k in (1, 3, 5, 7, 11)] == [10e3, 20e3, 30e3, 40e3, 40e3]


def test_defaults_and_keywords_reach_the_config():
    plan = _plan()
    cfg = L.EnvelopeLogicConfig.for_envelope(_band(), plan, DT, margin_n=1234.0)
    assert cfg.margin_n == 1234.0
    assert cfg.back_off_ds == pytest.approx(0.15 / plan.length_m) and cfg.hold_ds == pytest.approx(0.3 / plan.length_m)
    assert cfg.clear_ds == pytest.approx(0.03 / plan.length_m)
    assert L.EnvelopeLogicConfig.for_envelope(_band(), plan, DT, hold_m=0.0).hold_ds == 0.0
    rule = L.EnvelopeLogicConfig.threshold_rule(plan, 35e6, DT)
    assert rule.back_off_ds == pytest.approx(0.15 / plan.length_m) and rule.back_min_s == plan.s_ends[0]
    assert rule.clear_ds == cfg.clear_ds  # the same reaction
    assert (rule.margin_frac, rule.margin_n) == (0.0, 0.0)
    assert L.EnvelopeLogicConfig.threshold_rule(plan, 35e6, DT, frac=1.0).band.at(0.5).hi == 35e6
    for bad in (0.0, 1.5):
        with pytest.raises(ValueError, match="^frac:"):
            L.EnvelopeLogicConfig.threshold_rule(plan, 35e6, DT, frac=bad)
    with pytest.raises(ValueError, match="^back_speed_scale:"):
        _cfg(back_speed_scale=1.5)
    with pytest.raises(ValueError, match="^index:"):
        L.EnvelopeLogicConfig(_band().lookup("P"), "time", 1.0, DT, 0.1, 0.1, 0.1, 0.0)
    assert _cfg(back_timeout_s=0.001)._back_timeout_ticks == 1  # at least one tick


def test_the_event_texts_are_in_kilonewtons():
    cfg = L.EnvelopeLogicConfig(_band(200e3, 400e3).lookup("P"), "progress", 1.0, DT, 0.25, 0.2, 0.1, 0.1,
                                persist_ticks=1, below_persist_ticks=1)
    out, _ = _drive(cfg, [100e3, 250e3], s=0.25)
    assert texts(out[0].events) == ("envelope: below (P = 100.0 kN < 200.0 kN at s = 0.250)",)
    assert texts(out[1].events) == ("envelope: inside (P = 250.0 kN back over 200.0 kN at s = 0.250)",)


def test_the_upper_edge_is_not_widened_unless_asked():
    s = np.repeat((np.arange(5) + 0.5) / 5, 2)
    peaks = np.array([10e3, 20e3] * 2 + [10e3, 90e3] + [10e3, 20e3] * 2)
    env = E.learn([E.run_from_samples(s, {c: peaks for c in E.CHANNELS})], 5)
    assert L.EnvelopeLogicConfig.for_envelope(env, _plan(), DT, lo="min").band.hi == (20e3, 20e3, 90e3, 20e3, 20e3)


def test_in_the_curl_a_deepened_cut_at_the_machine_s_limit_rises_to_the_plan_s_depth():
    """The curl: with the cut deepened (offset > 0), the highest cap pressure above the relief
    trigger for persist_ticks raises the offset at lift_rate_mps while it stays there, to 0 at
    most, with one event; under the trigger, at the plan's depth or raised, or outside the
    curl, nothing."""
    relief = 35e6
    cfg = _cfg(persist_ticks=3, relief_pa=relief, relief_frac=0.9, lift_rate_mps=0.8)
    step = 0.8 * DT

    def drive(depth, p_caps, state=None):
        state, out = (L.init(cfg) if state is None else state), []
        for p in p_caps:
            d, state = L.step(cfg, state, 0.6, 40e3, True, False, depth, 1.0, p, curling=True)
            depth = d.depth_offset_m
            out.append(d)
        return out, state

    out, st = drive(0.05, [relief] * 12)
    assert [d.depth_offset_m for d in out[:2]] == [0.05, 0.05]            # persistence
    assert_close([d.depth_offset_m for d in out[2:8]], [0.05 - k * step for k in range(1, 7)], atol=1e-12)
    assert out[8].depth_offset_m == 0.0 and all(d.depth_offset_m == 0.0 for d in out[8:])  # the plan's depth at most
    assert _kinds(out) == ["above"] and "in the curl" in out[2].events[0].detail
    assert "35.0 MPa" in out[2].events[0].detail
    # the pressure falls under the trigger: held where it is, and a new rise waits its persistence
    out, st = drive(0.05, [relief] * 4 + [0.5 * relief] * 3 + [relief] * 3)
    got = [d.depth_offset_m for d in out]
    assert got[4:7] == [got[3]] * 3 and got[7:9] == [got[3]] * 2 and got[9] < got[3]
    assert _kinds(out) == ["above", "above"]
    # at the plan's depth, raised, under the trigger, or without a pressure: nothing
    for depth, p in ((0.0, relief), (-0.1, relief), (0.05, 0.85 * relief), (0.05, math.nan)):
        out, _ = drive(depth, [p] * 10)
        assert all(d.depth_offset_m == depth and d.events == () for d in out), (depth, p)
    # outside the curl (and outside the cutting phases): nothing
    d, _ = L.step(cfg, L.init(cfg), 0.6, 40e3, True, False, 0.05, 1.0, relief)
    assert d.depth_offset_m == 0.05 and d.events == ()
