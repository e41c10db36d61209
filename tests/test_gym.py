"""The Gymnasium environments (`digloop.gym`): the checker, reproducibility, the baselines as
the controller's own logic, the reward's accounting, vectorised runs, bad arguments."""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

import digloop.gym  # noqa: E402,F401  (registers the environments)
import kinematics as K  # noqa: E402
from digloop.envelopes import learn_from_digs  # noqa: E402
from digloop.experiment import run_dig  # noqa: E402
from digloop.gym import DigEnv, DigReward, SiteEnv, SiteReward  # noqa: E402
from digloop.gym.policies import EnvelopePolicy, FixedPlanPolicy, RandomPolicy, SitePlannerPolicy  # noqa: E402
from digloop.site import run_site  # noqa: E402
from sim.site import load_site  # noqa: E402


def _episode(env, policy, seed: int, max_steps: int = 10**6):
    """(observations, rewards, last info) of one episode."""
    obs, info = env.reset(seed=seed)
    policy.reset()
    seen, rewards = [obs], []
    for _ in range(max_steps):
        obs, r, term, trunc, info = env.step(policy(obs))
        seen.append(obs)
        rewards.append(r)
        if term or trunc:
            break
    return seen, rewards, info


def _same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


@pytest.fixture(scope="module")
def small_envelope():
    """An envelope of 3 nominal loam digs (seeds 1000 …, apart from the digs below)."""
    return learn_from_digs("loam", runs=3, seed=1000)


def test_the_registered_environments_pass_gymnasiums_checker():
    with warnings.catch_warnings():
        # unbounded physical signals (forces, heights) and the site's action in its own units:
        # the checker's advice, not a failure
        warnings.filterwarnings("ignore", message=".*(infinity|symmetric and normalized).*")
        check_env(gym.make("digloop/Dig-v0", scenario="loam", ticks_per_step=20).unwrapped)
        check_env(gym.make("digloop/Site-v0", site="loam", max_passes=1).unwrapped)
        # another machine on the same ground: the mini excavator
        check_env(gym.make("digloop/Dig-v0", machine=K.shipped_machine("mini"), ticks_per_step=20).unwrapped)


def test_the_fixed_plan_policy_digs_exactly_what_run_dig_digs():
    env = DigEnv("loam")
    seen, rewards, info = _episode(env, FixedPlanPolicy(), seed=3)
    ref = run_dig("loam", seed=3)
    gt = env._plant.ground_truth()
    assert ref.finished and info["mode"] == "done"
    assert (gt.fill_frac, env._plant.time_s) == (ref.fill_frac, ref.sim_time_s)
    assert info["relief_s"] == pytest.approx(ref.relief_time_s, abs=1e-9)
    assert all(env.observation_space.contains(o) for o in seen)
    # the reward telescopes: the bucketfuls the dig ends with, less the time and relief terms
    w, dt = env.reward_weights, env.config.control_period_s
    ticks = len(rewards)
    expected = (w.volume * info["bank_m3"] / env._bank_capacity_m3 - w.time_per_s * dt * ticks
                - w.relief_per_s * info["relief_s"])
    assert sum(rewards) == pytest.approx(expected, rel=1e-9, abs=1e-9)


def test_the_envelope_policy_is_the_controllers_envelope_logic(small_envelope):
    """On ground the envelope answers (the clay lens), the policy through the action space
    drives the depth offset and the speed as the controller's own envelope logic does, tick for
    tick, up to the first back-off's first tick: there the controller moves the path's progress
    to where the bucket stands, which an action cannot do (nor follow a timed-out back-off). The
    policy backs off on the same tick."""
    ref_offsets, ref_speeds, events = [], [], []

    def record(info, _):
        ref_offsets.append(info.depth_offset_m)
        ref_speeds.append(info.speed_scale)
        events.extend((len(ref_offsets) - 1, e.kind) for e in info.envelope_events)

    ref = run_dig("clay_lens", seed=1, envelope=small_envelope, on_tick=record)
    assert ref.adjustments > 0
    first = next(k for k, kind in events if kind == "above")  # the tick that decided the first back-off
    env = DigEnv("clay_lens", envelope=small_envelope)
    seen, _, info = _episode(env, EnvelopePolicy(env), seed=1)
    offsets = [float(o["depth_offset_m"][0]) for o in seen[1:]]  # the offset each step set
    speeds = [float(o["speed_scale"][0]) for o in seen[1:]]
    assert len(offsets) > first + 1 and first > 100
    np.testing.assert_allclose(offsets[:first + 1], ref_offsets[:first + 1], rtol=0, atol=1e-9)
    np.testing.assert_allclose(speeds[:first + 1], ref_speeds[:first + 1], rtol=0, atol=1e-12)
    assert speeds[first] < 0.0  # backing off, as the controller does


def test_same_seed_same_actions_same_trajectory():
    env = DigEnv("loam", ticks_per_step=10)
    runs = [_episode(env, RandomPolicy(env, seed=7), seed=11, max_steps=60) for _ in range(2)]
    (obs_a, r_a, _), (obs_b, r_b, _) = runs
    assert len(obs_a) == len(obs_b) and all(_same(a, b) for a, b in zip(obs_a, obs_b))
    assert r_a == r_b
    # and another seed is another dig (the soil, the sensors' noise)
    other, _, _ = _episode(env, RandomPolicy(env, seed=7), seed=12, max_steps=60)
    assert not all(_same(a, b) for a, b in zip(obs_a, other))


def test_a_safe_stop_ends_the_episode_with_its_penalty():
    env = DigEnv("faults", ticks_per_step=10)
    _, rewards, info = _episode(env, FixedPlanPolicy(), seed=5)
    assert info["stopped"] and "pressure_sensor" in info["stop_reasons"]
    assert rewards[-1] < -env.reward_weights.stop + 0.1  # the stop's tick pays it


def test_vectorised_over_processes_each_env_is_its_own_seeded_dig():
    make = [lambda: gym.make("digloop/Dig-v0", scenario="loam", ticks_per_step=50) for _ in range(2)]
    vec = gym.vector.AsyncVectorEnv(make)
    try:
        obs, _ = vec.reset(seed=[4, 9])
        act = np.tile([0.0, 1.0], (2, 1))
        for _ in range(5):
            obs, *_ = vec.step(act)
    finally:
        vec.close()
    for i, seed in enumerate((4, 9)):
        single = DigEnv("loam", ticks_per_step=50)
        o, _ = single.reset(seed=seed)
        for _ in range(5):
            o, *_ = single.step(np.array([0.0, 1.0]))
        assert np.array_equal(obs["p_cap_pa"][i], o["p_cap_pa"]) and np.array_equal(obs["wrench"][i], o["wrench"])


def test_the_site_planner_policy_digs_what_run_site_digs():
    one = dataclasses.replace(load_site("loam"), max_passes=1)
    env = SiteEnv(one)
    runs = [_episode(env, SitePlannerPolicy(env), seed=2) for _ in range(2)]
    assert all(_same(a, b) for a, b in zip(runs[0][0], runs[1][0])) and runs[0][1] == runs[1][1]
    _, rewards, info = runs[0]
    ref = run_site(one, seed=2)
    assert info["end"] == "max_passes" and len(ref.passes) == 1
    assert info["pass"]["dumped_bank_m3"] == ref.passes[0].dumped_bank_m3
    assert info["pass"]["level_m"] == ref.passes[0].level_m
    s = env.summary()
    assert s.end == "max_passes" and (s.grade_rms_error_m, s.dumped_bank_m3) == (ref.grade_rms_error_m, ref.dumped_bank_m3)


def test_the_site_reward_accounts_for_the_ground_the_pass_moved():
    env = SiteEnv("loam", max_passes=3)
    obs, before = env.reset(seed=1)
    action = env.planner_action("fixed")
    obs, r, term, trunc, after = env.step(action)
    w, cap = env.reward_weights, env.bucket_bank_m3
    taken = before["above_design_m3"] - after["above_design_m3"]
    assert taken > 0.1 * cap
    expected = (w.volume * taken - w.overdig * (after["overdig_m3"] - before["overdig_m3"])) / cap \
        - w.time_per_s * (after["sim_time_s"] - before["sim_time_s"])
    assert not (term or trunc) and r == pytest.approx(expected, rel=1e-12, abs=1e-12)
    assert np.all(obs["known_m"] <= env.reset(seed=1)[0]["known_m"] + 1e-12)  # the known ground was lowered


def test_a_pass_out_of_reach_costs_its_penalty_and_digs_nothing():
    env = SiteEnv("loam", max_passes=2)
    obs0, info0 = env.reset(seed=1)
    a = env.planner_action("adaptive")
    a[2], a[3] = a[3], a[2]  # the drag runs away from the machine: no plan
    obs, r, term, trunc, info = env.step(a)
    assert "drag_length_m" in info["invalid"] and r == -env.reward_weights.invalid
    assert info["pass"] is None and _same(
        {k: v for k, v in obs.items() if k != "passes"}, {k: v for k, v in obs0.items() if k != "passes"})
    # ending the site pays for what is left beyond the tolerance
    _, r_end, term, _, info = env.step(np.concatenate([[1.0], a[1:]]))
    assert term and r_end == pytest.approx(-env.reward_weights.left * info["beyond_tolerance_m3"] / env.bucket_bank_m3)


@pytest.mark.parametrize("kwargs, field", [
    (dict(ticks_per_step=0), "ticks_per_step"),
    (dict(max_depth_rate_mps=-1.0), "max_depth_rate_mps"),
    (dict(envelope_runs=-1), "envelope_runs"),
    (dict(envelope="x.json", envelope_runs=2), "envelope, envelope_runs"),
    (dict(reward=DigReward(stop=2.0), ticks_per_step=1.5), "ticks_per_step"),
])
def test_bad_dig_arguments_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=f"^{field}"):
        DigEnv("loam", **kwargs)


def test_bad_rewards_and_site_arguments_name_the_field():
    with pytest.raises(ValueError, match="^reward.stop"):
        DigReward(stop=-1.0)
    with pytest.raises(ValueError, match="^reward.overdig"):
        SiteReward(overdig=math.nan)
    with pytest.raises(ValueError, match="^max_passes"):
        SiteEnv("loam", max_passes=0)


def test_the_example_plots_a_random_policy_against_the_baseline(tmp_path, rerun_strict, capsys):
    """`scripts/gym_returns.py`: the returns of each policy, one point per episode."""
    import importlib.util
    import pathlib

    from recordings import Recording

    path = pathlib.Path(__file__).parent.parent / "scripts" / "gym_returns.py"
    spec = importlib.util.spec_from_file_location("gym_returns", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    out = tmp_path / "returns.rrd"
    assert module.main(["--env", "dig", "--seeds", "2", "--learn", "2", "--ticks-per-step", "20", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    rec = Recording(out)
    for policy in ("random", "envelope"):
        assert f"dig/{policy}" in printed
        rows = sum(b.num_rows for b in rec.temporal[f"/returns/dig/{policy}"])
        assert rows == 2


def test_the_truth_is_observed_only_when_asked():
    env = DigEnv("loam", ticks_per_step=50, observe_truth=True)
    assert {"true_wrench", "true_bank_m3"} <= set(env.observation_space)
    assert not {"true_wrench", "true_bank_m3"} & set(DigEnv("loam").observation_space)
    seen, _, info = _episode(env, FixedPlanPolicy(), seed=2, max_steps=12)
    assert all(env.observation_space.contains(o) for o in seen)
    assert seen[-1]["true_bank_m3"][0] == info["bank_m3"] > 0.0


def test_the_site_runs_vectorised_over_processes():
    """Two sites, a pass each, in worker processes: each the site its seed digs in-process."""
    single = SiteEnv("loam", max_passes=1)
    single.reset(seed=3)
    action = single.planner_action("fixed")
    _, r_single, *_ = single.step(action)
    vec = gym.vector.AsyncVectorEnv([lambda: gym.make("digloop/Site-v0", site="loam", max_passes=1)] * 2)
    try:
        vec.reset(seed=[3, 3])
        obs, rewards, terminated, truncated, _ = vec.step(np.stack([action, action]))
    finally:
        vec.close()
    assert list(rewards) == [r_single, r_single] and all(truncated)
