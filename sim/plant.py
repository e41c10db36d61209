"""The simulated machine: arm dynamics + hydraulics + soil + terrain/fill + sensors.

`SimMachine` implements the `controller.types.Machine` protocol: `read` returns the latest
`Measurement` the sensor models produced, `write` latches valve commands (they act from the
next plant step). `ground_truth` returns the simulator's true state as a frozen record for
tests and visualisation; a controller never calls it.

One plant step (``step_s``, default 2 ms; docs/simulator.md on the step), in this order:

1. hydraulics: valve delay and flow lag → v_ref; the linear force law f = f0 − c L̇ of each
   ram for this step, with the rams at relief (predicted from the current velocities) at
   their limit force (`sim.hydraulics`). With seal friction (``[plant.friction]``) the linkage
   receives f − F(L̇), F linearised about the last step's L̇ = v0:
   f0 ← f0 − F(v0) + F'(v0) v0, c ← c + F'(v0) (also for the second solve of step 3); a ram
   whose velocity crosses zero beyond that linearisation's reach is re-solved with F
   linearised about rest, so that friction never does positive work (`_advance_with_friction`);
2. external wrench at the tool point, from the state at the start of the step: the sum of the
   scenario's probes (`Scenario.probe_wrench_at`) and, if the soil is enabled, the soil
   resistance (`sim.soil.SoilModel.wrench`, depth measured against
   `Terrain.surface_at_lip_y`, the ground on the side the lip heads to, a play operator of
   the tip's x travel, `sim.terrain.lip_heading`; a lip backing out of the face it heads to
   meets less of it, all but nothing when straight out, `sim.terrain.lip_contact`). The soil's
   velocity-regularised part,
   which is stiff at a millisecond step (≈ F / 1 cm/s near standstill), enters the arm implicitly
   as a tool-point damping K = α I + β R₉₀ fitted so that −K v = the soil force at the
   current tip velocity v; the rock contact force (a spring) is explicit. The reported soil
   wrench is the one the arm actually received, −K v⁺ + rock;
3. arm: one semi-implicit Euler step (`sim.arm`) with payload = the bucket contents. If the
   ram velocities reached contradict the relief prediction, the step is solved again with
   the corrected force laws (on entering or leaving relief, and at the relief "kink" where a
   ram at relief pressure still moves because the relief passes part of the flow — there
   the two laws may alternate from step to step; the second solve is kept);
4. hydraulics: oil springs updated with the ram velocities reached;
5. cutting (soil enabled): the tip moved from p to p⁺; the ground over [x, x⁺] is lowered to
   min(y, y⁺) (`Terrain.cut`), the bank volume fills the bucket (`BucketFill.add`; overflow
   heaps ahead of the lip and adds surcharge). With the tip above the ground the heap falls
   off (`spill_heap`), and a bucket opened past `DUMP_ANGLE_RAD` (the line bucket joint →
   tool point turned more than 10° forward of straight down) above the ground dumps its
   contents (`dump`);
6. sensors: every ``sample_every_steps`` steps `SensorModel.sample` with the true chamber
   pressures and ram lengths (the `Measurement`'s ``tick`` is the sample index; with sensors
   faster than the step, the newest sample at each step, index step × ``samples_per_step``).

With the soil disabled (probe experiments) there is no soil force and no cutting: the bucket
passes through the ground. While the tip is above both the highest ground and every rock,
the soil model is not called; the skipped time is handed to its next call, which advances
its time-correlated noise exactly (an Ornstein–Uhlenbeck step of any length).

Initial state: the machine's reference pose ``q_ref`` (or ``q0``) at rest, the oil springs
holding it (``kinematics.ram_forces_for_wrench`` with zero wrench), valves closed, empty
bucket; the first sample is taken at t = 0 so `read` is valid at once.

The plant: arm, gravity, hydraulics and the holding forces use ``plant_machine``, the machine
with the scenario's ``[plant]`` deviations (`sim.mismatch.PlantMismatch.plant_machine`; the
machine itself without them). ``machine`` stays the nominal one (what controllers read).
Friction is invisible to the pressure sensors: they see the chambers.

Soil: the class, overrides and constants come from `scenario_soil`; the ``[[soil.zones]]``
(`scenario_zones`) and the scripted ``[[soil.rocks]]`` (`scenario_rocks`, added to the
Poisson rocks) are placed by depth below the initial terrain (`realize_soil`, the one draw).

A site's ground (``ground=``, `sim.site.SiteGround`): one of a trench's passes. The terrain and
the soil model are the ground's, shared by the passes (cut in place; the soil neither redrawn
nor reset), and a heap that falls off the lip, or contents dumped above the ground, land on
the terrain where they fall (`Terrain.deposit`) instead of vanishing. `SimMachine.take_contents`
empties the bucket at the end of a pass for the application's dump on the spoil. Without a
ground nothing of this runs.

Link IMUs (``[sensors.imu]``, `sim.imu`): the joint state (q, q̇ and the last step's
q̈ = (q̇⁺ − q̇)/Δt) is kept at each IMU sample instant, a few samples deep; a read computes only
the sample its latency makes the latest (`sim.imu.ImuModel.sample`, the bias walk advanced
across the skipped ones). Before t = 0 the machine was at rest, so the first reads carry a sample
of the initial pose. Without IMUs nothing of this runs.

Seeds: the scenario seed is split (``numpy.random.SeedSequence([seed, k])``) into independent
seeds for the soil realisation (k = 1), the sensors (k = 2) and the link IMUs (k = 3).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np

import kinematics
from controller.types import Command, Measurement
from kinematics import Machine
from kinematics.friction import CylinderFriction

from .arm import ArmModel
from .hydraulics import HydraulicParams, Hydraulics
from .imu import ImuModel, ImuReading
from .scenario import load_scenario
from .scenario_records import Scenario
from .sensors import SensorModel
from .soil import Rock, RockEvent, SoilClass, SoilModel, SoilParams, SoilZone, soil_class
from .terrain import BucketFill, Terrain, lip_contact, lip_heading

if TYPE_CHECKING:  # sim.site builds on this module
    from .site import SiteGround

Triple = tuple[float, float, float]

#: Above the ground, a bucket whose φ (direction bucket joint → tool point) is more than this
#: (teeth turned 10° forward of straight down) dumps its contents. φ is wrapped into
#: (−3π/2, π/2] so that a curled bucket (φ ≈ −π … −3π/2) never counts as open.
DUMP_ANGLE_RAD = math.radians(-80.0)
#: The tip counts as out of the ground when it is this far above the surface, m.
CLEAR_OF_GROUND_M = 0.01
_DEG = math.pi / 180.0


@dataclass(frozen=True, slots=True)
class GroundTruth:
    """The simulator's true state after the last step (tests and visualisation only).

    Forces and wrenches are those that acted over the last step; positions and velocities
    are at ``time_s``. Triples are ordered boom, stick, bucket.

    Attributes
    ----------
    time_s : float
        Simulation time, s.
    step : int
        Plant steps taken.
    q, qd : tuple of 3 float
        Joint angles (rad) and rates (rad/s).
    qdd : tuple of 3 float
        Joint accelerations of the last step, (q̇ − q̇ before it) / Δt, rad/s² (zeros before
        the first step).
    ram_length_m, ram_velocity_m_s : tuple of 3 float
        Pin-to-pin lengths, m, and their rates, m/s.
    p_cap_pa, p_rod_pa : tuple of 3 float
        True chamber pressures, Pa (gauge).
    ram_force_n : tuple of 3 float
        Ram forces, N (f = p_cap A_cap − p_rod A_rod, + extends): the chambers' force.
    friction_n : tuple of 3 float
        Seal friction of each ram over the last step, N, positive when it opposes extension:
        the linkage received ``ram_force_n − friction_n``. The law of the scenario's
        ``[plant.friction]`` linearised about the previous step's L̇ and evaluated at the L̇
        reached, as the step takes it: r(q) q̇⁺ with the moment arm at the step's start (at a
        steady L̇ exactly F(L̇); ``ram_velocity_m_s`` takes r at the end, O(Δt) apart); zeros
        without friction.
    soil_wrench, probe_wrench, wrench : tuple of 3 float
        (Fx, Fy, Mz) applied to the bucket at the tool point by the soil (with rocks), by the
        probes, and their sum, N and N·m.
    tool_pose : tuple of 3 float
        Tool point x, y (m) and bucket angle φ (rad).
    tool_velocity_m_s : tuple of 2 float
        Tool-point velocity, m/s.
    valve : tuple of 3 float
        The valve command in effect.
    v_ref_m_s : tuple of 3 float
        The hydraulic reference velocities.
    at_relief : tuple of 3 int
        +1 / −1 where a ram's force is at its upper / lower relief limit, else 0
        (`sim.hydraulics.Hydraulics.at_relief`).
    fill_frac, payload_kg, heap_m3, bucket_loose_m3 : float
        Bucket contents (loose volume / heaped capacity), their mass, the spoil heaped ahead
        of the lip (loose m³) and the loose volume in the bucket.
    swept_bank_m3, dumped_bank_m3 : float
        Bank volume cut from the terrain, and dumped from the bucket, since the start, m³.
    terrain_x0_m, terrain_cell_m : float
        First node and spacing of the height profile, m.
    terrain_heights_m : tuple of float
        Node heights, m (a copy; records compare with ``==``).
    rocks_dislodged : tuple of RockEvent
        Rocks broken free so far.
    """

    time_s: float
    step: int
    q: Triple
    qd: Triple
    qdd: Triple
    ram_length_m: Triple
    ram_velocity_m_s: Triple
    p_cap_pa: Triple
    p_rod_pa: Triple
    ram_force_n: Triple
    friction_n: Triple
    soil_wrench: Triple
    probe_wrench: Triple
    wrench: Triple
    tool_pose: Triple
    tool_velocity_m_s: tuple[float, float]
    valve: Triple
    v_ref_m_s: Triple
    at_relief: tuple[int, int, int]
    fill_frac: float
    payload_kg: float
    heap_m3: float
    bucket_loose_m3: float
    swept_bank_m3: float
    dumped_bank_m3: float
    terrain_x0_m: float
    terrain_cell_m: float
    terrain_heights_m: tuple[float, ...]
    rocks_dislodged: tuple[RockEvent, ...]


START_CLEARANCE_M = 0.5


def default_start_pose(machine: Machine, ground_max_m: float) -> tuple[float, float, float]:
    """The reference pose, the boom raised (in steps of 1 % of its range) until the bucket
    joint and the cutting edge are `START_CLEARANCE_M` above ``ground_max_m``; the reference
    pose itself if no boom angle in range lifts it clear."""
    q1, q2, q3 = machine.q_ref
    hi = machine.q_max[0]
    for k in range(101):
        b = q1 + (hi - q1) * k / 100 if hi > q1 else q1
        pins = kinematics.pin_positions(machine, (b, q2, q3))
        if min(pins.bucket_joint[1], pins.tool_point[1]) >= ground_max_m + START_CLEARANCE_M:
            return (b, q2, q3)
    return (q1, q2, q3)


def _friction_linearisation(laws: Sequence[CylinderFriction]):
    """``lin(v1, v2, v3) -> (a1, a2, a3, k1, k2, k3)``: the seal friction of each ram linearised
    about its extension rate v_i (m/s), F_i(v) ≈ a_i + k_i v with k_i = F_i'(v_i) and
    a_i = F_i(v_i) − k_i v_i (N, N·s/m); a law without friction contributes zeros."""
    zero = (lambda v: (0.0, 0.0))
    l1, l2, l3 = (zero if law.is_zero else law.linearisation() for law in laws)

    def lin(v1: float, v2: float, v3: float) -> tuple[float, float, float, float, float, float]:
        a1, k1 = l1(v1)
        a2, k2 = l2(v2)
        a3, k3 = l3(v3)
        return a1, a2, a3, k1, k2, k3

    return lin


def _sub_seed(seed: int, k: int) -> int:
    return int(np.random.SeedSequence([seed, k]).generate_state(1)[0])


def _with_overrides(cls: SoilClass, overrides) -> SoilClass:
    """``cls`` with a `sim.scenario_records.SoilOverrides` applied (degrees → radians)."""
    changes = {}
    for name, value in overrides.items():
        if name.endswith("_deg"):
            changes[name[:-4] + "_rad"] = value * _DEG
        else:
            changes[name] = value
    if changes:
        cls = replace(cls, **changes)
    return cls


def scenario_zones(scenario: Scenario) -> tuple[SoilZone, ...]:
    """The ``[[soil.zones]]`` of a scenario as `sim.soil.SoilZone` records, in file order.

    A zone with a ``class`` has that class's values; one without has the ``[soil]`` soil
    (class and overrides); the zone's own overrides are applied on top.
    """
    spec = scenario.soil
    out = []
    for z in spec.zones:
        if z.class_name is None:
            base = _with_overrides(soil_class(spec.class_name), spec.overrides)
        else:
            base = soil_class(z.class_name)
        out.append(SoilZone(z.x_m[0], z.x_m[1], z.depth_m[0], z.depth_m[1],
                            _with_overrides(base, z.overrides)))
    return tuple(out)


def scenario_rocks(scenario: Scenario, ground_y_m) -> tuple[Rock, ...]:
    """The ``[[soil.rocks]]`` of a scenario as `sim.soil.Rock` records: centre at
    y = ``ground_y_m(x_m)`` − depth_m, ``ground_y_m`` the original surface (x → height, m)."""
    return tuple(Rock(r.x_m, float(ground_y_m(r.x_m)) - r.depth_m, r.radius_m, r.break_force_n)
                 for r in scenario.soil.rocks)


def scenario_soil(scenario: Scenario) -> tuple[SoilClass, SoilParams]:
    """The soil class (with the scenario's overrides) and model constants of a scenario.

    ``[soil]`` overrides replace the class values (degrees → radians); its calibration and
    variability settings replace the `sim.soil.SoilParams` defaults of the same name
    (``rocks_per_m`` is ``rock_density_per_m``).
    """
    spec = scenario.soil
    cls = _with_overrides(soil_class(spec.class_name), spec.overrides)
    settings = {("rock_density_per_m" if k == "rocks_per_m" else k): v for k, v in spec.variability.items()}
    return cls, replace(SoilParams(), **settings)


def scenario_machine(scenario: Scenario) -> Machine:
    """The machine a scenario names: a shipped one, or a machine file."""
    name = scenario.machine
    return kinematics.shipped_machine(name) if isinstance(name, str) else kinematics.load_machine(Path(name))


def scenario_terrain(scenario: Scenario) -> Terrain:
    """A fresh `Terrain` of a scenario's original surface (``[terrain]``)."""
    pts = scenario.terrain.points
    return Terrain.from_points([p[0] for p in pts], [p[1] for p in pts], scenario.terrain.cell_m)


def realize_soil(scenario: Scenario, machine: Machine, terrain: Terrain, soil_params: SoilParams | None = None,
                 rocks: Sequence[Rock] | None = None) -> SoilModel | None:
    """The soil model of a run: the scenario's soil drawn from its seed (sub-seed k = 1) over
    ``terrain``'s x range, the zones and scripted rocks placed below ``terrain``'s surface.

    The one draw every plant makes (`SimMachine`) and a site's ground makes once for all its
    passes (`sim.site.SiteGround.for_site`), so the two are the same, bit for bit.

    Parameters
    ----------
    scenario : Scenario
        Soil, seed.
    machine : kinematics.Machine
        The bucket's width and heaped capacity, and its chord a3 (rock contact).
    terrain : Terrain
        The original surface (its x range and heights).
    soil_params : sim.soil.SoilParams, optional
        Replaces the constants derived from the scenario (`scenario_soil`).
    rocks : sequence of sim.soil.Rock, optional
        Exactly these rocks instead of the Poisson draw and the scenario's ``[[soil.rocks]]``.

    Returns
    -------
    sim.soil.SoilModel or None
        None with the soil disabled (``[soil] enabled = false``).
    """
    if not scenario.soil.enabled:
        return None
    soil_cls, params = scenario_soil(scenario)
    if soil_params is not None:
        params = soil_params
    return SoilModel.realize(
        soil_cls, params, _sub_seed(scenario.seed, 1), terrain.x_min_m, terrain.x_max_m,
        machine.bucket_width_m, machine.bucket_capacity_m3, ground_y_m=terrain.surface_y,
        rocks=None if rocks is None else tuple(rocks),
        extra_rocks=scenario_rocks(scenario, terrain.surface_y) if rocks is None else (),
        zones=scenario_zones(scenario), chord_m=machine.linkage.a3,
    )


class SimMachine:
    """The plant simulator for one scenario (a `controller.types.Machine`).

    Parameters
    ----------
    scenario : Scenario or str or path-like
        A loaded `Scenario`, a shipped scenario name (``"loam"``) or a scenario file.
    machine : kinematics.Machine, optional
        Overrides the machine the scenario names (loaded with `kinematics.shipped_machine`
        or `kinematics.load_machine` otherwise). It is the nominal machine (attribute
        ``machine``); the simulated one, with the scenario's ``[plant]`` deviations applied,
        is ``plant_machine``.
    q0 : sequence of 3 float, optional
        Initial joint angles, rad; the arm starts at rest there. Default: the reference pose
        with the boom raised, if need be, until the bucket (joint and cutting edge) is
        `START_CLEARANCE_M` above the highest ground (`default_start_pose`).
    hydraulics : HydraulicParams, optional
        Valve and cylinder constants (default `HydraulicParams()`).
    soil_params : sim.soil.SoilParams, optional
        Replaces the soil model constants derived from the scenario (`scenario_soil`).
    rocks : sequence of sim.soil.Rock, optional
        Exactly these rocks instead of the seeded Poisson draw and the scenario's
        ``[[soil.rocks]]`` (scripted obstacles). Absent: the Poisson rocks plus the scenario's.
    ground : sim.site.SiteGround, optional
        A site's ground, shared by its passes (`sim.site`): the plant cuts ``ground.terrain``
        in place and uses ``ground.soil`` as it is (not reset, not redrawn: the rocks broken
        out in an earlier pass stay out, the time noise goes on); a heap spilled off the lip,
        and the contents of a bucket opened above the ground, land on the terrain where they
        fall (`Terrain.deposit`, counted in ``ground.spilled_bank_m3``). Its site's scenario
        must have this scenario's terrain; ``soil_params`` and ``rocks`` cannot be given with
        it. `ground_truth`'s terrain fields and rock events then describe the shared ground.
        Absent: the scenario's own terrain and a fresh soil draw, and spill vanishes.

    Raises
    ------
    ValueError
        If ``ground`` is given with ``soil_params`` or ``rocks``, or was built for another
        terrain.
    """

    def __init__(
        self,
        scenario: Scenario | str | os.PathLike,
        machine: Machine | None = None,
        *,
        q0: Sequence[float] | None = None,
        hydraulics: HydraulicParams | None = None,
        soil_params: SoilParams | None = None,
        rocks: Sequence[Rock] | None = None,
        ground: SiteGround | None = None,
    ) -> None:
        if not isinstance(scenario, Scenario):
            scenario = load_scenario(scenario)
        self.scenario = scenario
        if machine is None:
            machine = scenario_machine(scenario)
        self.machine = machine
        # the true machine (`sim.mismatch`): arm, gravity, hydraulics and the initial holding
        # forces are built from it; `machine` (what controllers and loggers read) stays nominal
        plant_machine = scenario.plant.plant_machine(machine)
        self.plant_machine = plant_machine
        dt = scenario.step_s
        self.dt_s = dt
        self.arm = ArmModel(plant_machine)
        self.hydraulics = Hydraulics(plant_machine, hydraulics or HydraulicParams(), dt)
        self._friction = _friction_linearisation(scenario.plant.friction) if scenario.plant.has_friction else None
        self._friction_rest = tuple(law.slope_n_s_per_m(0.0) for law in scenario.plant.friction)  # F'(0), N·s/m
        self._friction_n = (0.0, 0.0, 0.0)
        self._pose_terms = self.arm.pose_terms
        self._advance = self.arm.advance
        self._hyd_begin = self.hydraulics.begin_step
        self._hyd_recheck = self.hydraulics.recheck
        self._hyd_end = self.hydraulics.end_step
        self._init_ground(scenario, machine, soil_params, rocks, ground)
        self._probes = scenario.probes
        self._probe_wrench_at = scenario.probe_wrench_at

        # sensors
        self.sensors = SensorModel(scenario.sensors, scenario.faults, _sub_seed(scenario.seed, 2))
        self._sample_every = scenario.sample_every_steps
        self._sample_stride = scenario.samples_per_step
        q = self._init_state(machine, q0)
        self._init_imus(scenario, q)
        # Sensor samples are due every `_sample_every` plant steps; one is computed only when
        # somebody reads it (`read`): the state it needs is kept at the step it was due. The
        # transducer lag is integrated exactly across the gap between computed samples (for a
        # pressure varying linearly in between), so a reader at 100 Hz costs 100 samples/s, not
        # 1000, and sees what a 1 kHz acquisition would deliver at that instant. The step only
        # notes the step number and its pose record (`_take_sample` forms the rest).
        self._due_n: int | None = 0
        self._due_terms = self._terms
        self._meas = self._take_sample()

    def _init_ground(self, scenario: Scenario, machine: Machine, soil_params: SoilParams | None,
                     rocks: Sequence[Rock] | None, ground: SiteGround | None) -> None:
        """Terrain, soil model and bucket fill, and where the soil model need not be called."""
        self._ground = ground
        pts = scenario.terrain.points
        self._ground_max_m = max(p[1] for p in pts)
        if ground is None:
            self.terrain = scenario_terrain(scenario)
            self.soil_enabled = scenario.soil.enabled
            self.soil: SoilModel | None = realize_soil(scenario, machine, self.terrain, soil_params, rocks)
        else:
            if soil_params is not None or rocks is not None:
                raise ValueError("ground: the soil (its constants and rocks) is the ground's; "
                                 "soil_params and rocks cannot be given with it")
            if ground.site.scenario.terrain != scenario.terrain:
                raise ValueError(f"ground: built for the terrain of site {ground.site.name!r}, "
                                 f"not this scenario's ({scenario.name!r})")
            self.terrain = ground.terrain
            self.soil = ground.soil
            self.soil_enabled = self.soil is not None
            # the ground the earlier passes left may have been raised (spill) above the original
            self._ground_max_m = max(self._ground_max_m, float(self.terrain.heights_m.max()))
        soil_cls = self.soil.realization.soil if self.soil is not None else scenario_soil(scenario)[0]
        # x-intervals of the tool point where a rock can touch the bucket's chord (tool point →
        # bucket joint, `SoilModel`: |x − x_rock| < r + a3): outside them the rock force is
        # exactly 0 and the soil's breakdown need not be read
        rocks = self.soil.realization.rocks if self.soil is not None else ()
        chord = machine.linkage.a3
        self._chord_m = chord
        self._rock_spans = tuple((rk.x_m - rk.radius_m - chord, rk.x_m + rk.radius_m + chord) for rk in rocks)
        # above this height the chord's lowest point touches neither ground nor rock: the soil
        # model is not called (its time noise is advanced by the skipped time at the next call)
        self._soil_y_max = max([self._ground_max_m] + [rk.y_m + rk.radius_m for rk in rocks]) + CLEAR_OF_GROUND_M
        self.fill = BucketFill.for_soil(machine.bucket_capacity_m3, soil_cls)
        self._width = machine.bucket_width_m
        # a heap spilled (or contents dumped) over a site's ground lands over the heap's length
        self._heap_length_m = (self.soil.realization.params if self.soil is not None else SoilParams()).heap_length_m

    def _init_state(self, machine: Machine, q0: Sequence[float] | None) -> tuple[float, ...]:
        """The initial state, at rest and held by the oil springs; returns the start pose q."""
        if q0 is None:
            q0 = default_start_pose(machine, self._ground_max_m)
        q = tuple(float(x) for x in q0)
        kinematics.check_joint_range(machine, q)
        self._q = q
        self._q_prev = q  # q before the last step (IMU samples between steps)
        self._qd = (0.0, 0.0, 0.0)
        self._qd_prev = self._qd  # q̇ before the last step (q̈ of GroundTruth and the IMUs)
        self._terms = self._pose_terms(*q)
        self.hydraulics.reset(kinematics.ram_forces_for_wrench(self.plant_machine, q, (0.0, 0.0, 0.0)))
        self._payload = 0.0
        self._n = 0
        self._soil_dt_pending = 0.0
        self._soil_w = (0.0, 0.0, 0.0)
        self._heading = 0.5  # the lip faces neither side until the tip has moved in x
        self._probe_w = (0.0, 0.0, 0.0)
        self._ldot = (0.0, 0.0, 0.0)
        self._swept = 0.0
        self._dumped = 0.0
        return q

    def _init_imus(self, scenario: Scenario, q: tuple[float, ...]) -> None:
        """The link IMUs (if fitted) and the ring of joint states at their sample instants."""
        # link IMUs: the joint state at each IMU sample step, in a ring deep enough for the
        # latency and the gap to the last sensor sample; `_imu_step` = -1 never matches
        dt = self.dt_s
        self.imu: ImuModel | None = None
        self._imu_step = -1
        imu = scenario.sensors.imu
        if imu.any_fitted:
            self.imu = ImuModel(imu, self.plant_machine.linkage, scenario.faults, _sub_seed(scenario.seed, 3))
            self._imu_period = imu.period_s
            self._imu_k = 1  # the next IMU sample to capture
            depth = math.ceil((self._sample_every * dt + imu.latency_s) / imu.period_s) + 3
            self._imu_rest = (-1, q, self._qd, self._qd)  # at rest before t = 0
            self._imu_ring: list[tuple] = [self._imu_rest] * depth
            self._imu_ring[0] = (0, q, self._qd, self._qd)
            self._imu_step = self._imu_due_step(1)

    # ------------------------------------------------------------------ Machine protocol

    @property
    def measurement(self) -> Measurement:
        """The last sensor sample `read` returned (no new sample is taken)."""
        return self._meas

    def read(self) -> Measurement:
        """The latest sensor sample (its ``tick`` is the sample index)."""
        if self._due_n is not None:
            self._meas = self._take_sample()
        return self._meas

    def write(self, command: Command) -> None:
        """Latch valve commands; they act from the next plant step (NaN → 0, clipped to ±1)."""
        self.hydraulics.set_command(command.valve)

    @property
    def soil_wrench(self) -> tuple[float, float, float]:
        """The soil's wrench on the bucket over the last step (rocks included), N, N·m: what
        `ground_truth` reports as ``soil_wrench``, without building the whole record."""
        return self._soil_w

    # ------------------------------------------------------------------ time

    @property
    def time_s(self) -> float:
        return self._n * self.dt_s

    @property
    def steps(self) -> int:
        return self._n

    def advance(self, n_steps: int) -> None:
        """Run ``n_steps`` plant steps."""
        step = self.step
        for _ in range(n_steps):
            step()

    def run_until(self, t_s: float) -> None:
        """Step until the simulation time reaches ``t_s`` (to the nearest step)."""
        self.advance(max(0, round(t_s / self.dt_s) - self._n))

    def step(self) -> None:
        """One plant step (see the module docstring for the order of operations)."""
        dt = self.dt_s
        terms = self._terms
        qd1, qd2, qd3 = self._qd
        x, y, phi = terms.x_m, terms.y_m, terms.phi_rad
        j00, j01, j02, j10, j11, j12 = terms.j00, terms.j01, terms.j02, terms.j10, terms.j11, terms.j12
        r1, r2, r3 = terms.arm1_m, terms.arm2_m, terms.arm3_m
        ld1, ld2, ld3 = self._ldot
        ram = self._hyd_begin(ld1, ld2, ld3)

        # external wrench at the tool point, from the state at the start of the step
        if self._probes:
            fx, fy, mz = self._probe_wrench_at(self._n * dt)
            self._probe_w = (fx, fy, mz)
        else:
            fx = fy = mz = 0.0
        kxx = kxy = kyx = kyy = 0.0
        vx = j00 * qd1 + j01 * qd2 + j02 * qd3
        vy = j10 * qd1 + j11 * qd2 + j12 * qd3
        soil = self.soil
        rx = ry = rmz = 0.0
        if soil is not None:
            # the chord's lowest point, the tool point or the bucket joint (sin φ: s123)
            y_heel = y - self._chord_m * terms.s123
            if (y if y < y_heel else y_heel) < self._soil_y_max:
                dts = self._soil_dt_pending + dt
                self._soil_dt_pending = 0.0
                fill = self.fill
                facing, contact = lip_contact(self._heading, vx, vy)
                wx, wy, _ = soil.wrench(x, y, vx, vy, phi, self.terrain.surface_at_lip_y(x, facing), fill.fill_frac,
                                        fill.heap_m3, dts, contact)
                for lo, hi in self._rock_spans:
                    if lo <= x <= hi:
                        bd = soil.breakdown()
                        rx, ry, rmz = bd.rock_fx_n, bd.rock_fy_n, bd.rock_mz_nm
                        wx -= rx
                        wy -= ry
                        fx += rx
                        fy += ry
                        mz += rmz
                        break
                v2 = vx * vx + vy * vy
                if v2 > 0.0 and (wx != 0.0 or wy != 0.0):
                    # −(α I + β R90) v = w at the current v
                    alpha = -(wx * vx + wy * vy) / v2
                    beta = (wx * vy - wy * vx) / v2
                    kxx = kyy = alpha
                    kxy = -beta
                    kyx = beta
            else:
                self._soil_dt_pending += dt

        # the records of `ArmModel.advance` travel as plain tuples in their fields' order, a
        # `sim.arm.ToolLoad` and (``ram``) a `sim.arm.RamLaw`: a NamedTuple instance, built and
        # unpacked each step, costs measurably more (callgrind)
        load = (fx, fy, mz, kxx, kxy, kyx, kyy)
        if self._friction is None:
            nq1, nq2, nq3, nqd1, nqd2, nqd3 = self._advance(terms, self._q, self._qd, ram, load, self._payload, dt)
            ld1, ld2, ld3 = r1 * nqd1, r2 * nqd2, r3 * nqd3
            # a ram at its relief kink (relief passing part of the flow) may alternate between
            # the two linear laws from step to step; the second solve is kept
            again = self._hyd_recheck(ld1, ld2, ld3)
            if again is not None:
                nq1, nq2, nq3, nqd1, nqd2, nqd3 = self._advance(terms, self._q, self._qd, again, load, self._payload, dt)
                ld1, ld2, ld3 = r1 * nqd1, r2 * nqd2, r3 * nqd3
        else:
            nq1, nq2, nq3, nqd1, nqd2, nqd3, ld1, ld2, ld3 = self._solve_with_friction(terms, ram, load, ld1, ld2, ld3, dt)
        self._hyd_end(ld1, ld2, ld3)
        if soil is not None:
            if kxx != 0.0 or kxy != 0.0:
                vxn = j00 * nqd1 + j01 * nqd2 + j02 * nqd3
                vyn = j10 * nqd1 + j11 * nqd2 + j12 * nqd3
                self._soil_w = (rx - kxx * vxn - kxy * vyn, ry - kyx * vxn - kyy * vyn, rmz)
            else:
                self._soil_w = (rx, ry, rmz)

        self._q_prev = self._q
        self._q = (nq1, nq2, nq3)
        self._qd_prev = self._qd
        self._qd = (nqd1, nqd2, nqd3)
        self._ldot = (ld1, ld2, ld3)
        terms = self._pose_terms(nq1, nq2, nq3)
        self._terms = terms
        n = self._n + 1
        self._n = n

        if soil is not None:
            self._heading = lip_heading(self._heading, terms.x_m - x)
            self._cut(x, y, terms.x_m, terms.y_m, terms.phi_rad)
        if n % self._sample_every == 0:
            self._due_n = n
            self._due_terms = terms
        while n == self._imu_step:  # an IMU faster than the step has several instants in one
            self._capture_imu_sample(n)

    # ------------------------------------------------------------------ internals

    def _solve_with_friction(self, terms, ram, load, ld1, ld2, ld3, dt):
        """The arm's step with the rams' seal friction, under ``ram`` (the hydraulic law, a
        `sim.arm.RamLaw`) and ``load`` (`sim.arm.ToolLoad`), with the relief recheck of
        `sim.hydraulics.Hydraulics.recheck`; ``ld`` the ram velocities at the step's start, m/s.
        Returns q⁺ (rad), q̇⁺ (rad/s) and the ram velocities reached L̇⁺ = r q̇⁺ (m/s), 9 floats."""
        r1, r2, r3 = terms.arm1_m, terms.arm2_m, terms.arm3_m
        # the linkage receives f_hyd − F(L̇), F ≈ a + k L̇ linearised about the last step's
        # L̇, taken implicitly (`_advance_with_friction`, which also solves the rare steps
        # where that linearisation would push a ram on through zero velocity)
        fric = self._friction(ld1, ld2, ld3)
        a1, a2, a3, k1, k2, k3 = fric
        f01, f02, f03, c1, c2, c3 = ram
        nq1, nq2, nq3, nqd1, nqd2, nqd3 = self._advance(
            terms, self._q, self._qd, (f01 - a1, f02 - a2, f03 - a3, c1 + k1, c2 + k2, c3 + k3), load, self._payload, dt)
        ld1, ld2, ld3 = r1 * nqd1, r2 * nqd2, r3 * nqd3
        p1, p2, p3 = a1 + k1 * ld1, a2 + k2 * ld2, a3 + k3 * ld3
        if p1 * ld1 < 0.0 or p2 * ld2 < 0.0 or p3 * ld3 < 0.0:
            nq1, nq2, nq3, nqd1, nqd2, nqd3 = self._advance_with_friction(fric, terms, ram, load, dt)
            ld1, ld2, ld3 = r1 * nqd1, r2 * nqd2, r3 * nqd3
        else:
            self._friction_n = (p1, p2, p3)
        # as in `step`: at a relief kink the second solve is kept
        again = self._hyd_recheck(ld1, ld2, ld3)
        if again is not None:
            nq1, nq2, nq3, nqd1, nqd2, nqd3 = self._advance_with_friction(fric, terms, again, load, dt)
            ld1, ld2, ld3 = r1 * nqd1, r2 * nqd2, r3 * nqd3
        return nq1, nq2, nq3, nqd1, nqd2, nqd3, ld1, ld2, ld3

    def _imu_due_step(self, k: int) -> int:
        """The first plant step at or after IMU sample ``k``'s instant k / rate."""
        return math.ceil(k * self._imu_period / self.dt_s - 1e-9)

    def _capture_imu_sample(self, n: int) -> None:
        """Keep the joint state at the instant of the IMU sample due at step ``n``: this step's
        state when the instant is a step's, else interpolated over the step that crossed it
        (q and q̇ linearly; q̈, the step's (q̇⁺ − q̇)/Δt, as it is). An IMU period that is not a
        whole number of steps (200 Hz on a 2 ms plant) thus samples at its own instants."""
        k = self._imu_k
        q, qd, qp = self._q, self._qd, self._qd_prev
        back = (n - k * self._imu_period / self.dt_s)  # steps from the instant to this step, in [0, 1)
        if back > 1e-9:
            a = 1.0 - back
            # per joint (written out: generators cost more than the arithmetic here)
            # q = q0 + a (q1 − q0), q̇ = q̇0 + a (q̇1 − q̇0), q̇_prev = q̇ − (q̇1 − q̇0)
            x1, x2, x3 = self._q_prev
            y1, y2, y3 = q
            q = (x1 + a * (y1 - x1), x2 + a * (y2 - x2), x3 + a * (y3 - x3))
            u1, u2, u3 = qp
            w1, w2, w3 = qd
            v1, v2, v3 = u1 + a * (w1 - u1), u2 + a * (w2 - u2), u3 + a * (w3 - u3)
            qp = (v1 - (w1 - u1), v2 - (w2 - u2), v3 - (w3 - u3))
            qd = (v1, v2, v3)
        ring = self._imu_ring
        ring[k % len(ring)] = (k, q, qd, qp)
        self._imu_k = k + 1
        self._imu_step = self._imu_due_step(k + 1)

    def _advance_with_friction(self, fric, terms, ram, load, dt):
        """`ArmModel.advance` with the rams' seal friction: the linkage receives f_hyd − F(L̇).

        ``fric`` is F linearised about the last step's L̇ = v0, F(v) ≈ F(v0) + F'(v0)(v − v0)
        = a + k v (`_friction_linearisation`); it is taken implicitly with the hydraulic law
        f0 − c L̇ (f0 ← f0 − a, c ← c + k), so the stiff stiction band (F' ≈ F_s / v_ε) stays
        stable at the step. A ram whose velocity reached crosses zero beyond the linearisation's
        reach — about a sliding v0 the slope is the saturated sign's small one, the stiction band
        is missed and a + k L̇ would push the ram on (negative friction power) — is re-linearised
        about rest, F ≈ F'(0) v, which always dissipates, and the step is solved again; at most
        once per ram. Records the friction applied (`GroundTruth.friction_n`). The step starts
        from the plant's joint state with its payload; ``ram`` is the hydraulic law
        (`sim.arm.RamLaw`), ``load`` and ``dt`` are as for `ArmModel.advance`.
        """
        a1, a2, a3, k1, k2, k3 = fric
        f01, f02, f03, c1, c2, c3 = ram
        q, qd, payload = self._q, self._qd, self._payload
        r1, r2, r3 = terms.arm1_m, terms.arm2_m, terms.arm3_m
        advance = self._advance
        for _ in range(4):
            sol = advance(terms, q, qd, (f01 - a1, f02 - a2, f03 - a3, c1 + k1, c2 + k2, c3 + k3), load, payload, dt)
            l1, l2, l3 = r1 * sol[3], r2 * sol[4], r3 * sol[5]
            p1, p2, p3 = a1 + k1 * l1, a2 + k2 * l2, a3 + k3 * l3
            if not (p1 * l1 < 0.0 or p2 * l2 < 0.0 or p3 * l3 < 0.0):
                break
            k01, k02, k03 = self._friction_rest
            if p1 * l1 < 0.0:
                a1, k1 = 0.0, k01
            if p2 * l2 < 0.0:
                a2, k2 = 0.0, k02
            if p3 * l3 < 0.0:
                a3, k3 = 0.0, k03
        self._friction_n = (p1, p2, p3)
        return sol

    def _cut(self, x: float, y: float, xn: float, yn: float, phi: float) -> None:
        fill = self.fill
        y_path = y if y < yn else yn
        ground_max = self._ground_max_m
        if y_path < ground_max:
            vol = self.terrain.cut(x, xn, y_path, self._width)
            if vol > 0.0:
                fill.add(vol)
                self._swept += vol
                self._payload = fill.payload_kg
                return  # still cutting: in the ground
        if self._payload == 0.0 and fill.heap_m3 == 0.0:
            return  # nothing to spill or dump
        if yn > ground_max + CLEAR_OF_GROUND_M or yn > self.terrain.surface_y(xn) + CLEAR_OF_GROUND_M:
            if fill.heap_m3 > 0.0:
                spilled = fill.spill_heap()
                if self._ground is not None:
                    self._put_back(xn, spilled)
            if fill.loose_m3 > 0.0 and math.remainder(phi + 0.5 * math.pi, 2.0 * math.pi) - 0.5 * math.pi > DUMP_ANGLE_RAD:
                dumped = fill.dump()
                self._dumped += dumped
                self._payload = 0.0
                if self._ground is not None:
                    self._put_back(xn, dumped)

    def _put_back(self, x_m: float, bank_m3: float) -> None:
        """Deposit ``bank_m3`` (bank m³) on the site's terrain over the heap's length centred at
        ``x_m`` (`Terrain.deposit`), count it as spill, and keep the ground's highest point."""
        half = 0.5 * self._heap_length_m
        self.terrain.deposit(x_m - half, x_m + half, bank_m3, self._width)
        self._ground.spilled_bank_m3 += bank_m3  # type: ignore[union-attr]
        top = self.terrain.surface_max_y(x_m - half, x_m + half)
        if top > self._ground_max_m:
            self._ground_max_m = top
            self._soil_y_max = max(self._soil_y_max, top + CLEAR_OF_GROUND_M)

    def take_contents(self) -> float:
        """Empty the bucket and return the bank volume it held, m³ (a site's application dumps
        it on the spoil, `sim.site.SiteGround.dump`, after the pass).

        A heap still ahead of the lip is spilled first: on a site's ground it lands on the
        terrain at the lip (counted in ``ground.spilled_bank_m3``), without one it vanishes. The
        volume taken is not counted in `GroundTruth.dumped_bank_m3`, which counts the simulated
        bucket's own dumps (opened above the ground).

        Returns
        -------
        float
            Bank volume that was in the bucket, m³ (≥ 0).
        """
        fill = self.fill
        if fill.heap_m3 > 0.0:
            spilled = fill.spill_heap()
            if self._ground is not None:
                self._put_back(self._terms.x_m, spilled)
        bank = fill.dump()
        self._payload = 0.0
        return bank

    def _take_sample(self) -> Measurement:
        n = self._due_n
        self._due_n = None
        g = self._due_terms
        k = n // self._sample_every * self._sample_stride  # type: ignore[operator]
        t_s = n * self.dt_s  # type: ignore[operator]
        lengths = (g.length1_m, g.length2_m, g.length3_m)
        # the forces are those of the last step taken (`Hydraulics.force_n` is updated in
        # place): with sensors slower than the step, a sample read steps after it was due
        # pairs its step's lengths with newer forces
        pc, pr = self.hydraulics.pressures_for(self.hydraulics.force_n)
        if self.imu is None:
            return self.sensors.sample(k, t_s, pc, pr, lengths)
        return self.sensors.sample(k, t_s, pc, pr, lengths, self._imu_reading(t_s))

    def _imu_reading(self, t_s: float) -> ImuReading:
        """The IMU sample a measurement taken at ``t_s`` carries (latency applied)."""
        imu = self.imu
        k = imu.sample_index(t_s)  # type: ignore[union-attr]
        ring = self._imu_ring
        snap = ring[k % len(ring)] if k >= 0 else self._imu_rest
        assert k < 0 or snap[0] == k, f"IMU sample {k} is no longer kept (ring holds {snap[0]})"
        _, q, qd, qp = snap
        dt = self.dt_s
        return imu.sample(k, q, qd, ((qd[0] - qp[0]) / dt, (qd[1] - qp[1]) / dt,  # type: ignore[union-attr]
                                     (qd[2] - qp[2]) / dt))

    # ------------------------------------------------------------------ truth

    def ground_truth(self) -> GroundTruth:
        """The true state after the last step (a frozen record; see `GroundTruth`)."""
        g = self._terms
        qd = self._qd
        qp, dt = self._qd_prev, self.dt_s
        pc, pr = self.hydraulics.pressures()
        f = self.hydraulics.force_n
        soil_w = self._soil_w
        probe_w = self._probe_w if self._probes else (0.0, 0.0, 0.0)
        heights = self.terrain.heights_tuple()
        fill = self.fill
        return GroundTruth(
            time_s=self.time_s,
            step=self._n,
            q=self._q,
            qd=qd,
            qdd=((qd[0] - qp[0]) / dt, (qd[1] - qp[1]) / dt, (qd[2] - qp[2]) / dt),
            ram_length_m=(g.length1_m, g.length2_m, g.length3_m),
            ram_velocity_m_s=(g.arm1_m * qd[0], g.arm2_m * qd[1], g.arm3_m * qd[2]),
            p_cap_pa=pc,
            p_rod_pa=pr,
            ram_force_n=(f[0], f[1], f[2]),
            friction_n=self._friction_n,
            soil_wrench=soil_w,
            probe_wrench=probe_w,
            wrench=(soil_w[0] + probe_w[0], soil_w[1] + probe_w[1], soil_w[2] + probe_w[2]),
            tool_pose=(g.x_m, g.y_m, g.phi_rad),
            tool_velocity_m_s=(g.j00 * qd[0] + g.j01 * qd[1] + g.j02 * qd[2], g.j10 * qd[0] + g.j11 * qd[1] + g.j12 * qd[2]),
            valve=self.hydraulics.u,
            v_ref_m_s=tuple(self.hydraulics.v_ref),  # type: ignore[arg-type]
            at_relief=self.hydraulics.at_relief,
            fill_frac=fill.fill_frac,
            payload_kg=self._payload,
            heap_m3=fill.heap_m3,
            bucket_loose_m3=fill.loose_m3,
            swept_bank_m3=self._swept,
            dumped_bank_m3=self._dumped,
            terrain_x0_m=self.terrain.x_min_m,
            terrain_cell_m=self.terrain.cell_m,
            terrain_heights_m=heights,
            rocks_dislodged=self.soil.events if self.soil is not None else (),
        )


__all__ = ["CLEAR_OF_GROUND_M", "DUMP_ANGLE_RAD", "GroundTruth", "SimMachine", "realize_soil", "scenario_machine",
           "scenario_rocks", "scenario_soil", "scenario_terrain", "scenario_zones"]
