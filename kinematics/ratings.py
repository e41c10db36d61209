"""Tool-force ratings (ISO 6015 / SAE J1179) and the working range (ISO 7135 style).

Tool force: the force at the cutting edge with the bucket cylinder (bucket curl) or the stick
cylinder (stick crowd) working, gravity excluded; its direction is perpendicular to the radius
from the bucket joint (bucket force) or the stick joint (stick force) to the cutting edge,
opposing the working motion. Curl and crowd both turn their joint clockwise (q3, q2
decreasing) in the x-forward, y-up plane. The working cylinder may reach the working-circuit
pressure, every other cylinder may hold up to the holding pressure; cylinders in tension carry
the load on the rod annulus, in compression on the cap. The rated force is the largest force
for which no cylinder exceeds its limit, and the rating names the cylinder that decides
(`docs/sources.md`).

Maxima over the working range: the bucket force is searched over all three joints (its own
cylinder's limit depends on q3 only, the holding cylinders' on the pose). The stick force is
searched over boom and stick with the bucket at its largest tip radius about the stick joint
(q3 closest to 0, the tooth line continuing the stick line), as ISO 6015 positions it.

Loading (dump) height: the cutting edge with the bucket joint at its highest and the bucket in
the dump position, its cutting edge straight below the joint (as when emptying over a truck),
or the nearest bucket angle the stroke allows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .geometry import fk_jac
from .linkage import wrap_near
from .machine import Machine
from .statics import ram_forces_for_wrench


# Relative tolerance within which two cylinders reach their limits "together".
_TIE = 1e-4


@dataclass(frozen=True, slots=True)
class ToolForceRating:
    """A tool-force rating at one pose."""

    tool: str  # "bucket" or "stick"
    force_n: float
    direction_rad: float  # direction of the rated force on the bucket, from +x
    pressures_pa: tuple[float, float, float]  # loaded-chamber pressure of each cylinder at force_n
    chambers: tuple[str, str, str]  # "cap" or "rod": the chamber carrying the load
    limiting: str  # the cylinder that reaches its limit first (the working one on a tie, see below)
    q: tuple[float, float, float]


def tool_force_rating(m: Machine, q: Sequence[float], tool: str) -> ToolForceRating:
    """Bucket or stick tool force at pose q (gravity off).

    Raises
    ------
    ValueError
        If ``tool`` is not "bucket" or "stick".
    """
    if tool not in ("bucket", "stick"):
        raise ValueError(f"tool must be 'bucket' or 'stick', got {tool!r}")
    lk = m.linkage
    q = (float(q[0]), float(q[1]), float(q[2]))
    t = fk_jac(lk, *q)
    # radius from the pivot to the cutting edge: the Jacobian column of the working joint is
    # perp(T − pivot) = (−r_y, r_x); the working motion turns it clockwise, so the tip moves
    # along −perp(r) and the opposing force is along +perp(r).
    k = 2 if tool == "bucket" else 1
    ux, uy = t[3 + k], t[6 + k]
    r = math.hypot(ux, uy)
    ux, uy = ux / r, uy / r
    unit = ram_forces_for_wrench(m, q, (ux, uy, 0.0), gravity=False)
    chambers = []
    limits = []  # the tool force at which each cylinder reaches its limit
    for i, c in enumerate(m.cylinders):
        p_lim = m.working_pressure_pa if i == k else m.holding_pressure_pa
        if unit[i] >= 0.0:  # compression: the cap side carries it
            cap, chambers_i = p_lim * c.cap_area_m2, "cap"
        else:
            cap, chambers_i = p_lim * c.rod_area_m2, "rod"
        chambers.append(chambers_i)
        limits.append(cap / abs(unit[i]) if unit[i] != 0.0 else math.inf)
    best = min(limits)
    # at the maxima over the range a holding cylinder often reaches its limit together with the
    # working one; within _TIE of each other the working cylinder is named, so that the label
    # does not flip with round-off
    limiting = m.cylinders[k].name if limits[k] <= best * (1.0 + _TIE) else m.cylinders[limits.index(best)].name
    pressures = tuple(
        best * abs(unit[i]) / (c.cap_area_m2 if chambers[i] == "cap" else c.rod_area_m2) for i, c in enumerate(m.cylinders)
    )
    return ToolForceRating(tool, best, math.atan2(uy, ux), pressures, tuple(chambers), limiting, q)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------------------------
# Maxima over the range and the working range


def _grid(lo: float, hi: float, n: int) -> np.ndarray:
    return np.linspace(lo, hi, n)


def max_tool_force(m: Machine, tool: str, n: int = 61) -> ToolForceRating:
    """The largest tool force over the stroke-limited range (see module docstring for the pose
    convention); a grid search refined by a bounded scalar search along the deciding joint."""
    from scipy.optimize import minimize_scalar

    best: ToolForceRating | None = None
    q1s = _grid(m.q_min[0], m.q_max[0], 9)
    if tool == "bucket":
        q2s = _grid(m.q_min[1], m.q_max[1], 9)
        for q3 in _grid(m.q_min[2], m.q_max[2], n):
            for q1 in q1s:
                for q2 in q2s:
                    r = tool_force_rating(m, (q1, q2, q3), tool)
                    if best is None or r.force_n > best.force_n:
                        best = r
        k = 2
    else:
        q3 = min(max(0.0, m.q_min[2]), m.q_max[2])
        for q2 in _grid(m.q_min[1], m.q_max[1], n):
            for q1 in q1s:
                r = tool_force_rating(m, (q1, q2, q3), tool)
                if best is None or r.force_n > best.force_n:
                    best = r
        k = 1
    assert best is not None
    step = (m.q_max[k] - m.q_min[k]) / (n - 1)
    q0 = list(best.q)

    def neg(x: float) -> float:
        q = list(q0)
        q[k] = x
        return -tool_force_rating(m, q, tool).force_n

    lo, hi = max(m.q_min[k], q0[k] - step), min(m.q_max[k], q0[k] + step)
    res = minimize_scalar(neg, bounds=(lo, hi), method="bounded", options={"xatol": 1e-6})
    if -res.fun > best.force_n:
        q = list(q0)
        q[k] = float(res.x)
        best = tool_force_rating(m, q, tool)
    return best


@dataclass(frozen=True, slots=True)
class MachineRatings:
    """Ratings and working range of a machine (what a spec sheet states)."""

    bucket_force_n: float
    bucket_force_limiting: str
    stick_force_n: float
    stick_force_limiting: str
    reach_at_ground_m: float
    max_reach_m: float
    digging_depth_m: float
    cutting_height_m: float
    loading_height_m: float

    def as_dict(self) -> dict[str, float | str]:
        return {f: getattr(self, f) for f in self.__slots__}  # type: ignore[attr-defined]


def _tip_polar(m: Machine, q2: np.ndarray, q3: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tool point relative to the boom joint in the boom frame, as (radius, angle)."""
    lk = m.linkage
    px = lk.a1 + lk.a2 * np.cos(q2) + lk.a3 * np.cos(q2 + q3)
    py = lk.a2 * np.sin(q2) + lk.a3 * np.sin(q2 + q3)
    return np.hypot(px, py), np.arctan2(py, px)


def _best_angle(lo: np.ndarray, hi: np.ndarray, target: float | np.ndarray, fn) -> np.ndarray:
    """max of fn(θ) over θ ∈ [lo, hi], fn smooth with a single maximum at ``target`` (mod 2π):
    the target if some θ = target + 2πk lies in the interval, else the better endpoint."""
    k = np.ceil((lo - target) / (2 * math.pi))
    t = target + 2 * math.pi * k
    inside = t <= hi
    return np.where(inside, fn(np.where(inside, t, lo)), np.maximum(fn(lo), fn(hi)))


def working_range(m: Machine, n: int = 241) -> dict[str, float]:
    """Reach at ground, maximum reach, digging depth, cutting height and loading height, m.

    Measured from the slew axis and the ground (ISO 7135 style). For each (q2, q3) on a grid the
    best boom angle follows in closed form (the tool point turns on a circle about the boom
    joint); the grid optimum is then polished with a bounded local search.
    """
    from scipy.optimize import minimize

    lk = m.linkage
    x0, y0 = lk.x0, lk.y0
    gy, sx = m.ground_y_m, m.slew_axis_x_m
    lo1, hi1 = m.q_min[0], m.q_max[0]

    def metrics(q2: np.ndarray, q3: np.ndarray) -> dict[str, np.ndarray]:
        r, psi = _tip_polar(m, q2, q3)
        lo, hi = lo1 + psi, hi1 + psi  # θ = q1 + ψ is the direction of the tool point from the boom joint
        out = {
            "max_reach_m": x0 - sx + _best_angle(lo, hi, 0.0, lambda th: r * np.cos(th)),
            "cutting_height_m": y0 - gy + _best_angle(lo, hi, math.pi / 2, lambda th: r * np.sin(th)),
            "digging_depth_m": gy - y0 + _best_angle(lo, hi, -math.pi / 2, lambda th: -r * np.sin(th)),
        }
        # the tool point on the ground: sin θ = (gy − y0)/r, front branch θ = asin(·) gives max x
        s = (gy - y0) / r
        ok = np.abs(s) <= 1.0
        th = np.arcsin(np.clip(s, -1.0, 1.0))
        kk = np.ceil((lo - th) / (2 * math.pi))
        th = th + 2 * math.pi * kk
        ok &= th <= hi
        out["reach_at_ground_m"] = np.where(ok, x0 - sx + r * np.cos(th), -np.inf)
        return out

    q2g, q3g = np.meshgrid(_grid(m.q_min[1], m.q_max[1], n), _grid(m.q_min[2], m.q_max[2], n), indexing="ij")
    grid = metrics(q2g.ravel(), q3g.ravel())
    result: dict[str, float] = {}
    bounds = [(m.q_min[1], m.q_max[1]), (m.q_min[2], m.q_max[2])]
    for key, vals in grid.items():
        i = int(np.argmax(vals))
        x_start = np.array([q2g.ravel()[i], q3g.ravel()[i]])

        def neg(x: np.ndarray, key: str = key) -> float:
            v = float(metrics(np.array([x[0]]), np.array([x[1]]))[key][0])
            return -v if math.isfinite(v) else 1e9

        res = minimize(neg, x_start, method="L-BFGS-B", bounds=bounds)
        result[key] = max(float(vals[i]), -float(res.fun))
    # loading (dump) height: the bucket joint at its highest, the bucket in the dump position with
    # its cutting edge straight below the joint (φ = −π/2) or as near as the bucket stroke allows
    q2s = _grid(m.q_min[1], m.q_max[1], 4 * n)
    r2 = np.hypot(lk.a1 + lk.a2 * np.cos(q2s), lk.a2 * np.sin(q2s))
    psi2 = np.arctan2(lk.a2 * np.sin(q2s), lk.a1 + lk.a2 * np.cos(q2s))
    yh = _best_angle(lo1 + psi2, hi1 + psi2, math.pi / 2, lambda th: r2 * np.sin(th))
    i = int(np.argmax(yh))
    th_h = float(np.clip(math.pi / 2, lo1 + psi2[i], hi1 + psi2[i]))  # direction O→H at the optimum
    q1 = th_h - float(psi2[i])
    q3 = wrap_near(-math.pi / 2 - q1 - float(q2s[i]), m.q_ref[2])
    q3 = min(max(q3, m.q_min[2]), m.q_max[2])
    result["loading_height_m"] = y0 - gy + float(yh[i]) + lk.a3 * math.sin(q1 + float(q2s[i]) + q3)
    return result


def machine_ratings(m: Machine) -> MachineRatings:
    """ISO tool forces (maxima over the range) and the working range of a machine."""
    b = max_tool_force(m, "bucket")
    s = max_tool_force(m, "stick")
    wr = working_range(m)
    return MachineRatings(
        bucket_force_n=b.force_n,
        bucket_force_limiting=b.limiting,
        stick_force_n=s.force_n,
        stick_force_limiting=s.limiting,
        reach_at_ground_m=wr["reach_at_ground_m"],
        max_reach_m=wr["max_reach_m"],
        digging_depth_m=wr["digging_depth_m"],
        cutting_height_m=wr["cutting_height_m"],
        loading_height_m=wr["loading_height_m"],
    )


__all__ = ["MachineRatings", "ToolForceRating", "machine_ratings", "max_tool_force", "tool_force_rating", "working_range"]
