"""Bucket contents while digging, from the path the cutting edge has swept (one tick block).

The force estimator takes the arm's inertia out of the pressure balance (`controller.estimator`),
and the bucket's contents are part of that inertia: a loam bucket ends its drag with ≈ 1.7 t in
it, moving with the bucket's accelerations. Weighing (the estimator's payload, while the bucket
is carried) comes too late for the dig, so during the dig the contents are estimated from the
cut, as the simulator's fill model makes them (``docs/sources.md``, "Terrain
and fill"): the ground is a 1-D profile of nodes every ``cell_m``, flat at the plan's ground level to
begin with (the controller knows no better); each tick the edge moves from (x, y) to
(x⁺, y⁺), every node whose cell the move overlaps and that stands above y_path = min(y, y⁺)
gives w (h − y_path) cell of bank volume and is lowered to y_path (`sim.terrain.Terrain.cut`'s
rule, at the control period instead of the plant step). The contents are::

    m = ρ_bank · min(V_bank, V_heaped / swell)

with the bank density ρ_bank and the swell of a typical soil (defaults 1800 kg/m³ and 1.25:
between loam's 1700 kg/m³ / 1.25 and stiff clay's 2000 kg/m³ / 1.35 in the reference table;
the controller does not know the soil, so this is a ≈ ±10 % guess that the weighing corrects).

**What the edge felt.** The plan's ground is only a guess: where the real ground is lower (a
trench an earlier dig left, ground below the tracks, no soil at all) the swept volume counts
soil that is not there — 3× the truth on ``low_ground``, a full bucket with the soil off — and
the estimator then carries that mass in its inertia. So the cut counts only where the edge
meets resistance, told by the force estimate of the tick before (``force_n``): its component
against the edge's motion, R = −F̂·v̂ (the contents' weight has no horizontal part, and in
the drag the motion is horizontal), above ``contact_force_n``. A move with R below it is a move
through air: the nodes above its path are lowered to it uncounted (the ground is no higher
there). At the first contact of a dig, the ground is ≈ ``onset_depth_m`` above the edge (the
depth at which a cut's resistance reaches ``contact_force_n``; 3–10 cm in loam); if that is
more than ``onset_depth_m`` below the plan's ground, the ground is lower than the plan says and
every node still at the plan's level is lowered to it. A NaN force (no estimate) counts the
cut, as with no force given.

Shape (docs/architecture.md, the shape of a block)::

    state = init(config)
    estimate, state = step(config, state, x_m, y_m, force_n)
"""

from __future__ import annotations

import math
from math import isfinite
from dataclasses import dataclass, field
from typing import NamedTuple

from kinematics.statics import G_ACC

from .types import record

# the assumed soil (module docstring): bank density, kg/m³, and swell; `FillConfig`'s defaults
_DENSITY_KG_M3 = 1800.0
_SWELL = 1.25


@dataclass(frozen=True, slots=True)
class FillConfig:
    """The ground profile the edge cuts and the bucket it fills (frozen; validated once).

    Parameters
    ----------
    ground_y_m : float
        Initial ground level, m (the plan's).
    x_min_m, x_max_m : float
        Extent of the profile, m; the edge outside it cuts nothing.
    width_m : float
        Bucket (cut) width, m.
    capacity_m3 : float
        Heaped capacity (loose volume), m³.
    density_kg_m3 : float
        Bank density ρ_bank assumed, kg/m³.
    swell : float
        Loose / bank volume assumed (≥ 1).
    cell_m : float
        Profile cell, m.
    contact_force_n : float
        Resistance R = −F̂·v̂ above which the edge is taken to cut, N (> 0; `for_plan`: half
        the weight of a heaped bucket of the assumed soil, 8.4 kN on the default machine, where
        the estimate's R through air stays below 4 kN and a loam cut passes 8 kN 3–10 cm deep).
        ``math.inf``: nothing is ever counted while the force is known — no contents model
        (the estimator then takes the empty bucket's inertia until it has weighed the load).
    onset_depth_m : float
        Depth below the ground at which a cut's R reaches ``contact_force_n``, m (≥ 0): the
        ground at a dig's first contact is taken this far above the edge.
    """

    ground_y_m: float
    x_min_m: float
    x_max_m: float
    width_m: float
    capacity_m3: float
    density_kg_m3: float = _DENSITY_KG_M3
    swell: float = _SWELL
    cell_m: float = 0.025
    contact_force_n: float = 8.4e3
    onset_depth_m: float = 0.06
    n_cells: int = field(init=False, repr=False, compare=False, default=0)
    max_bank_m3: float = field(init=False, repr=False, compare=False, default=0.0)

    def __post_init__(self) -> None:
        for name in ("ground_y_m", "x_min_m", "x_max_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{name}: must be a finite number, got {v!r}")
        for name in ("width_m", "capacity_m3", "density_kg_m3", "cell_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{name}: must be a finite number > 0, got {v!r}")
        v = self.contact_force_n
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:  # NaN fails too
            raise ValueError(f"contact_force_n: must be a number > 0 (inf: no contents model), got {v!r}")
        v = self.onset_depth_m
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise ValueError(f"onset_depth_m: must be a finite number ≥ 0, got {v!r}")
        v = self.swell
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 1:
            raise ValueError(f"swell: must be a finite number ≥ 1, got {v!r}")
        if not self.x_max_m > self.x_min_m:
            raise ValueError(f"x_max_m: must be > x_min_m ({self.x_min_m!r}), got {self.x_max_m!r}")
        object.__setattr__(self, "n_cells", max(1, math.ceil((self.x_max_m - self.x_min_m) / self.cell_m)))
        object.__setattr__(self, "max_bank_m3", self.capacity_m3 / self.swell)

    @classmethod
    def for_plan(cls, plan, machine, **fields: float) -> FillConfig:
        """The profile of ``plan``'s dig (from 1 m beyond its entry to 1 m past its drag) for
        ``machine``'s bucket."""
        x_hi = max(plan.entry_x_m, plan.start_x_m) + 1.0
        x_lo = plan.entry_x_m - plan.drag_length_m - 1.0
        density = fields.get("density_kg_m3", _DENSITY_KG_M3)
        swell = fields.get("swell", _SWELL)
        fields.setdefault("contact_force_n", 0.5 * density / swell * machine.bucket_capacity_m3 * G_ACC)
        return cls(plan.ground_y_m, x_lo, x_hi, machine.bucket_width_m, machine.bucket_capacity_m3, **fields)


class FillState(NamedTuple):
    """The last edge position, the cut profile (cell heights, m), the bank volume taken, m³, and
    whether the edge has met resistance yet this dig."""

    x_m: float = math.nan
    y_m: float = math.nan
    heights: tuple[float, ...] = ()
    bank_m3: float = 0.0
    touched: bool = False


class FillEstimate(NamedTuple):
    """Bank volume swept, m³, and the contents' mass, kg."""

    bank_m3: float
    payload_kg: float


def init(config: FillConfig) -> FillState:
    """Untouched ground, empty bucket."""
    return FillState(math.nan, math.nan, (config.ground_y_m,) * config.n_cells, 0.0, False)


def step(config: FillConfig, state: FillState, x_m: float, y_m: float,
         force_n: tuple[float, float] = (math.nan, math.nan)) -> tuple[FillEstimate, FillState]:
    """Advance the cut by the edge's move to ``(x_m, y_m)`` (NaN: no move this tick), with the
    estimated force on the bucket ``force_n`` = (F̂x, F̂y) of the tick before, N (NaN: unknown,
    the move cuts). Never raises."""
    x0, y0 = state.x_m, state.y_m
    bank = state.bank_m3
    heights = state.heights or (config.ground_y_m,) * config.n_cells
    if not (isfinite(x_m) and isfinite(y_m)):
        return record(FillEstimate, (bank, config.density_kg_m3 * min(bank, config.max_bank_m3))), state
    touched = state.touched
    if x0 == x0:
        dx, dy = x_m - x0, y_m - y0
        run = math.hypot(dx, dy)
        fx, fy = force_n
        # R = −F̂·v̂ against the threshold; unknown (a NaN force, no move): taken as cutting
        known = run > 0.0 and isfinite(fx) and isfinite(fy)
        resisting = known and -(fx * dx + fy * dy) > config.contact_force_n * run
        cutting = resisting or not known
        y_path = y0 if y0 < y_m else y_m
        if resisting and not touched:
            touched = True
            heights = _lower_to_onset(config, heights, y_path)
        bank, heights = _sweep(config, heights, bank, x0, x_m, y_path, cutting)
    new = record(FillState, (x_m, y_m, heights, bank, touched))
    return record(FillEstimate, (bank, config.density_kg_m3 * min(bank, config.max_bank_m3))), new


def _lower_to_onset(config: FillConfig, heights: tuple[float, ...], y_edge: float) -> tuple[float, ...]:
    """At the first contact: the ground ≈ ``onset_depth_m`` above the edge; if that lies more
    than ``onset_depth_m`` below the plan's ground, the nodes still at the plan's level are
    lowered to it."""
    ground = config.ground_y_m
    surface = y_edge + config.onset_depth_m
    if not surface < ground - config.onset_depth_m:
        return heights
    return tuple(surface if h == ground else h for h in heights)


def _sweep(config: FillConfig, heights: tuple[float, ...], bank: float, x0: float, x1: float,
           y_path: float, cutting: bool) -> tuple[float, tuple[float, ...]]:
    """Lower the nodes over [x0, x1] that stand above ``y_path`` to it, adding what they held to
    ``bank`` if ``cutting``: the nodes whose cells [x_i − c/2, x_i + c/2) overlap the move are
    taken whole, as the simulator's terrain does (`sim.terrain.Terrain.cut`)."""
    lo, hi = (x0, x1) if x0 <= x1 else (x1, x0)
    inv = 1.0 / config.cell_m
    i0 = math.floor((lo - config.x_min_m) * inv + 0.5)
    i1 = math.floor((hi - config.x_min_m) * inv + 0.5)
    last = config.n_cells - 1
    i0 = 0 if i0 < 0 else (last if i0 > last else i0)
    i1 = 0 if i1 < 0 else (last if i1 > last else i1)
    changed = None
    for i in range(i0, i1 + 1):
        h = heights[i]
        if h > y_path:
            if cutting:
                bank += config.width_m * (h - y_path) * config.cell_m
            if changed is None:
                changed = list(heights)
            changed[i] = y_path
    return bank, (tuple(changed) if changed is not None else heights)


__all__ = ["FillConfig", "FillEstimate", "FillState", "init", "step"]
