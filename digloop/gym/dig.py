"""The per-tick environment: one closed-loop dig, the policy in the envelope logic's place.

Each step runs ``ticks_per_step`` control ticks of the controller (`controller.loop.step`)
against the plant (`sim.plant.SimMachine`), exactly as `digloop.experiment.run_dig` does, with
one difference: the setpoint modifiers the envelope logic would drive — the depth offset and
the path's speed scale (`controller.loop.ControllerState`) — are the policy's. The safety
supervisor keeps the last word: a latched safe stop ends the episode. The observation is what
the controller sees (sensed signals and its own force estimate), not the simulator's truth,
unless ``observe_truth`` says so; the reward is scored against the truth. Spaces and reward:
``docs/gym.md``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces

import envelope as E
import kinematics as K
from controller.envelope_logic import EnvelopeLogicConfig
from controller.loop import ControllerConfig, ControllerState, TickInfo, controller_init, step
from controller.trajectory import PHASES
from sim.plant import SimMachine
from sim.scenario import load_scenario
from sim.scenario_records import Scenario

from ..design_cache import controller_config
from ..envelopes import learn_from_digs
from ..experiment import _DIG_PHASES, _start_q, scenario_machine

__all__ = ["DIG_PHASES", "DigEnv", "DigReward"]

#: the observation's ``phase``: the controller's mode outside the dig, the plan's phase in it
DIG_PHASES = ("position", *PHASES, "done")
#: the first seed of the digs an envelope is learned from (``envelope_runs``), apart from the
#: seeds an evaluation uses (0, 1, …)
LEARN_SEED = 1000
_INF = math.inf


def check_weights(reward) -> None:
    """Every field of a reward's dataclass a finite number ≥ 0 (the error names it)."""
    for f in dataclasses.fields(reward):
        v = getattr(reward, f.name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v >= 0.0):
            raise ValueError(f"reward.{f.name}: must be a finite number ≥ 0, got {v!r}")


@dataclass(frozen=True)
class DigReward:
    """The per-tick environment's reward weights (each term summed over a step's ticks).

    reward = ``volume`` × Δ(bank volume in the bucket) / (the bucket's bank capacity)
    − ``time_per_s`` × Δt − ``relief_per_s`` × (Δt with a ram at its relief limit while cutting)
    − ``stop`` on the tick a safe stop latches.

    The volume term telescopes: over an episode it sums to the bucketfuls the dig ends with
    (what a spill or a dump gave back is taken off again)."""

    volume: float = 1.0
    time_per_s: float = 0.02
    relief_per_s: float = 0.1
    stop: float = 1.0

    def __post_init__(self) -> None:
        check_weights(self)


def _box(n: int, low: float = -_INF, high: float = _INF) -> spaces.Box:
    return spaces.Box(low, high, shape=(n,), dtype=np.float64)


def _envelope(envelope, runs: int, scenario: Scenario, m: K.Machine) -> E.Envelope | None:
    if envelope is not None and runs:
        raise ValueError("envelope, envelope_runs: give one of them, not both")
    if isinstance(envelope, (str, Path)):
        return E.load(envelope)
    if envelope is not None:
        if not isinstance(envelope, E.Envelope):
            raise ValueError(f"envelope: expected an envelope.Envelope or its file, got {type(envelope).__name__}")
        return envelope
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 0:
        raise ValueError(f"envelope_runs: must be an integer ≥ 0, got {runs!r}")
    return learn_from_digs(scenario, m, runs=runs, seed=LEARN_SEED) if runs else None


class DigEnv(gym.Env):
    """One closed-loop dig (module docstring; ``docs/gym.md`` has the spaces and the reward).

    Parameters
    ----------
    scenario : str, pathlib.Path or sim.scenario_records.Scenario
        A shipped scenario's name, a scenario file or a loaded scenario. Its seed is replaced by
        the episode's (`reset`).
    machine : kinematics.Machine, optional
        Overrides the scenario's machine.
    envelope : envelope.Envelope, str or pathlib.Path, optional
        A learned force envelope (or its file): its band at the path's progress is observed
        (``band_n``), and `EnvelopePolicy` acts on it. None: no band (``valid[2]`` False).
    envelope_runs : int
        Instead of ``envelope``: learn one from this many nominal digs of ``envelope_scenario``
        (seeds `LEARN_SEED`, `LEARN_SEED` + 1, …; `digloop.envelopes.learn_from_digs`).
    envelope_scenario : str, pathlib.Path or Scenario, optional
        The ground ``envelope_runs`` learn on (None: ``scenario``).
    ticks_per_step : int
        Control ticks per step (the action is held over them; 1: every tick).
    observe_truth : bool
        Add the simulator's true wrench on the bucket and the bank volume in it to the
        observation (``true_wrench``, ``true_bank_m3``): for studies, not for a policy that
        should run on a machine.
    reward : DigReward
        The reward's weights.
    max_depth_rate_mps : float
        The action's bound on the depth offset's rate, m/s (above the envelope logic's own
        rates, so that it can act through the action space).
    """

    metadata = {"render_modes": []}

    def __init__(self, scenario: str | Path | Scenario = "loam", machine: K.Machine | None = None, envelope=None,
                 envelope_runs: int = 0, envelope_scenario=None, ticks_per_step: int = 1,
                 observe_truth: bool = False, reward: DigReward = DigReward(), max_depth_rate_mps: float = 0.5) -> None:
        sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        if isinstance(ticks_per_step, bool) or not isinstance(ticks_per_step, int) or ticks_per_step < 1:
            raise ValueError(f"ticks_per_step: must be an integer ≥ 1, got {ticks_per_step!r}")
        if not (isinstance(max_depth_rate_mps, (int, float)) and max_depth_rate_mps > 0.0 and math.isfinite(max_depth_rate_mps)):
            raise ValueError(f"max_depth_rate_mps: must be a finite number > 0, got {max_depth_rate_mps!r}")
        if not isinstance(reward, DigReward):
            raise ValueError(f"reward: expected a DigReward, got {type(reward).__name__}")
        self.scenario = sc
        self.machine = machine if machine is not None else scenario_machine(sc)
        #: the controller, without envelope logic: the modifiers are the policy's
        self.config: ControllerConfig = controller_config(self.machine, sc.control_period_s)
        learn_on = sc if envelope_scenario is None else (
            envelope_scenario if isinstance(envelope_scenario, Scenario) else load_scenario(envelope_scenario))
        env = _envelope(envelope, envelope_runs, learn_on, self.machine)
        #: the envelope logic the band belongs to (None: no envelope); `EnvelopePolicy` runs it
        self.envelope_logic: EnvelopeLogicConfig | None = (
            None if env is None else self.config.with_envelope(env).envelope)
        self.ticks_per_step = ticks_per_step
        self.observe_truth = bool(observe_truth)
        self.reward_weights = reward
        plan = self.config.plan
        self.depth_bounds_m = (-plan.raise_max_m, plan.deepen_max_m)
        self.action_space = spaces.Box(np.array([-max_depth_rate_mps, -1.0]), np.array([max_depth_rate_mps, 1.0]),
                                       dtype=np.float64)
        obs = {
            "s": _box(1, 0.0, 1.0),
            "phase": spaces.Discrete(len(DIG_PHASES)),
            "time_s": _box(1, 0.0),
            "ram_length_m": _box(3),
            "q_rad": _box(3),
            "p_cap_pa": _box(3),
            "p_rod_pa": _box(3),
            "tool_xy_m": _box(2),
            "wrench": _box(3),
            "digging_force_n": _box(1, 0.0),
            "bank_m3": _box(1, 0.0),
            "band_n": _box(2),
            "depth_offset_m": _box(1, *self.depth_bounds_m),
            "speed_scale": _box(1, -1.0, 1.0),
            # pressures, force estimate, band, tool point, contents estimate: False where the
            # value is unknown (then 0 in its field)
            "valid": spaces.MultiBinary(5),
        }
        if self.observe_truth:
            obs["true_wrench"] = _box(3)
            obs["true_bank_m3"] = _box(1, 0.0)
        self.observation_space = spaces.Dict(obs)
        self._bank_capacity_m3 = self.machine.bucket_capacity_m3  # replaced by the soil's at reset
        self._plant: SimMachine | None = None
        self._state: ControllerState | None = None
        self._info: TickInfo | None = None
        self.episode_seed: int | None = None

    # ------------------------------------------------------------------ episode

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """A new dig. ``seed``: the scenario's seed for this episode (its soil and sensors, as
        `digloop.experiment.run_dig` ``(scenario, seed=seed)`` digs it) and the seed of the
        environment's generator; without one the next episode's seed is drawn from it. The
        first tick runs here, with the plan's modifiers (no offset, full speed)."""
        super().reset(seed=seed)
        self.episode_seed = int(seed) if seed is not None else int(self.np_random.integers(0, 2**31 - 1))
        sc = dataclasses.replace(self.scenario, seed=self.episode_seed)
        self._plant = SimMachine(sc, self.machine, q0=_start_q(self.config))
        self._bank_capacity_m3 = self._plant.fill.capacity_m3 / self._plant.fill.swell
        self._substeps = round(self.config.control_period_s / self._plant.dt_s)
        self._max_ticks = max(1, round(sc.duration_s / self.config.control_period_s))
        self._state = controller_init(self.config)
        self._bank = 0.0
        self._relief_ticks = 0
        self._returned = 0.0
        self._dig_ticks = 0  # the envelope logic's count (a sample-indexed band's position)
        self._tick()  # the reset's tick earns no reward (it positions the arm)
        return self._observation(), self._step_info()

    def step(self, action):
        """Hold ``action`` = (depth offset rate, m/s; speed scale) over ``ticks_per_step``
        ticks: each tick the depth offset moves by rate × Δt within the plan's bounds
        (``depth_bounds_m``), and the path runs at the speed scale (negative: back along it)."""
        if self._state is None:
            raise RuntimeError("step before reset")
        rate = float(np.clip(action[0], self.action_space.low[0], self.action_space.high[0]))
        speed = float(np.clip(action[1], -1.0, 1.0))
        lo, hi = self.depth_bounds_m
        dt = self.config.control_period_s
        reward = 0.0
        for _ in range(self.ticks_per_step):
            depth = self._state.depth_offset_m + rate * dt
            depth = lo if depth < lo else (hi if depth > hi else depth)
            self._state = self._state._replace(depth_offset_m=depth, speed_scale=speed)
            reward += self._tick()
            if self._ended() or self._truncated():
                break
        self._returned += reward
        return self._observation(), reward, self._ended(), self._truncated() and not self._ended(), self._step_info()

    # ------------------------------------------------------------------ internals

    def _tick(self) -> float:
        """One control tick, as `controller.runner.run_simulated` runs it; its reward."""
        plant, state = self._plant, self._state
        meas = plant.read()  # the first reading, on the first tick, as the runner's
        cmd, self._state, info = step(self.config, state, meas)
        plant.write(cmd)
        plant.advance(self._substeps)
        self._info = info
        self._dig_ticks += info.mode == "dig"
        w = self.reward_weights
        dt = self.config.control_period_s
        bank = plant.fill.bank_m3
        r = w.volume * (bank - self._bank) / self._bank_capacity_m3 - w.time_per_s * dt
        self._bank = bank
        if info.mode == "dig" and info.phase in _DIG_PHASES and any(plant.hydraulics.at_relief):
            self._relief_ticks += 1
            r -= w.relief_per_s * dt
        if self._state.safety.latched and not state.safety.latched:
            r -= w.stop
        return r

    def _band(self, info: TickInfo) -> tuple[float, float]:
        """The envelope's band where the envelope logic would read it this tick, N (NaN: no
        envelope, or not digging)."""
        logic = self.envelope_logic
        if logic is None or info.mode != "dig":
            return math.nan, math.nan
        # the logic reads a sample-indexed band at the dig ticks before this one
        return logic.band.at(info.s if logic.index == "progress" else (self._dig_ticks - 1) / logic.n_ref)

    def _ended(self) -> bool:
        s = self._state
        return s.path.mode == "done" or s.safety.latched

    def _truncated(self) -> bool:
        return self._state.tick >= self._max_ticks

    def _observation(self) -> dict:
        info, st = self._info, self._state
        valid = np.zeros(5, dtype=np.int8)
        pc, pr = np.array(info.p_cap_pa, dtype=float), np.array(info.p_rod_pa, dtype=float)
        valid[0] = bool(np.all(np.isfinite(pc)) and np.all(np.isfinite(pr)))
        est = info.estimate
        wrench = np.array(est.wrench, dtype=float)
        p = est.digging_force_n
        valid[1] = bool(np.all(np.isfinite(wrench)) and p == p)
        lo, hi = self._band(info)
        valid[2] = lo == lo and hi == hi
        q = info.q_rad
        tool = (math.nan, math.nan)
        if all(math.isfinite(v) for v in q):
            terms = self.config.estimator.pose_terms(*q)
            tool = (terms.x_m, terms.y_m)
        valid[3] = math.isfinite(tool[0]) and math.isfinite(tool[1])
        bank = st.fill.bank_m3 if info.mode not in ("position", "excite") else math.nan
        valid[4] = bank == bank
        obs = {
            "s": np.array([min(max(info.s, 0.0), 1.0)]),
            "phase": DIG_PHASES.index(info.phase) if info.phase in DIG_PHASES else 0,
            "time_s": np.array([info.time_s]),
            "ram_length_m": _finite(info.ram_length_m),
            "q_rad": _finite(q),
            "p_cap_pa": _finite(pc),
            "p_rod_pa": _finite(pr),
            "tool_xy_m": _finite(tool),
            "wrench": _finite(wrench),
            "digging_force_n": _finite((p,)),
            "bank_m3": _finite((max(bank, 0.0),)),
            "band_n": _finite((lo, hi)),
            "depth_offset_m": np.array([st.depth_offset_m]),
            "speed_scale": np.array([st.speed_scale]),
            "valid": valid,
        }
        if self.observe_truth:
            gt_w = self._plant.soil_wrench
            obs["true_wrench"] = np.array(gt_w, dtype=float)
            obs["true_bank_m3"] = np.array([self._plant.fill.bank_m3])
        return obs

    def _step_info(self) -> dict:
        info, st = self._info, self._state
        return {
            "scenario_seed": self.episode_seed,
            "tick": st.tick,
            "mode": info.mode,
            "phase": info.phase,
            "stopped": st.safety.latched,
            "stop_reasons": st.safety.latch_reasons,
            "faults": info.faults,
            "bank_m3": self._plant.fill.bank_m3,  # the truth, as the reward scores it
            "relief_s": self._relief_ticks * self.config.control_period_s,
            "return": self._returned,
        }


def _finite(values) -> np.ndarray:
    """``values`` as float64, NaN (unknown) as 0 (the observation's ``valid`` flags say which)."""
    a = np.array(values, dtype=float)
    return np.where(np.isfinite(a), a, 0.0)
