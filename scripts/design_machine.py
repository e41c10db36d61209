"""Parametric backhoe front linkage → schema-1 machine TOML.

The pin positions of real machines are not published; a machine is *designed* here from a few
named parameters (D-H lengths, cylinder attachment offsets in the D-H body frames, four-bar link
lengths, cylinder retracted lengths and strokes), and ``scripts/fit_machine.py`` tunes those
parameters so the computed working range and ISO tool forces match a spec sheet.

Frames (``docs/architecture.md``): boom frame at the boom joint O, x towards the stick joint D;
stick frame at D, x towards the bucket joint H; bucket frame at H, x towards the tool point T.
In each frame +y is the *top* side of the body (the side the stick cylinder, bucket cylinder
and four-bar sit on). The boom cylinder base A is given relative to O in the global frame.

The design family (what a real backhoe looks like):

* boom cylinder A → B, extending raises the boom (q1 increasing, dL/dq1 > 0);
* stick cylinder C → E, E on the stick's tail behind D; extending crowds the stick
  (q2 decreasing, dL/dq2 < 0);
* bucket cylinder F → K, K the rocker ↔ link pin; rocker G–K on the stick, link K–N to the
  bucket; extending curls the bucket (q3 decreasing). The four-bar is assembled on fixed
  branches: K left of the line F → G, N right of the line H → K (stick frame).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

# Assembly branches of the bucket four-bar (see module docstring).
BR_F = 1.0  # K on the left of F → G
BR_N = -1.0  # N on the right of H → K


@dataclass(frozen=True)
class Design:
    # boom joint (global, m) and D-H lengths (m)
    x0: float
    y0: float
    a1: float
    a2: float
    a3: float
    # reference pose, rad (``with_reference_pose`` sets it from fractions of the strokes)
    q1: float
    q2: float
    q3: float
    # boom cylinder: base A relative to the boom joint (global), rod pin B in the boom frame
    ax: float
    ay: float
    bx: float
    by: float
    # stick cylinder: base C in the boom frame, rod pin E in the stick frame
    cx: float
    cy: float
    ex: float
    ey: float
    # bucket cylinder base F and rocker pivot G in the stick frame; link pin N in the bucket frame
    fx: float
    fy: float
    gx: float
    gy: float
    nx: float
    ny: float
    rocker: float  # |G K|, m
    link: float  # |K N|, m
    # cylinder retracted (pin-to-pin) lengths (m); strokes are given with the Extras
    boom_lmin: float
    stick_lmin: float
    bucket_lmin: float

    def with_vector(self, names, values) -> "Design":
        return replace(self, **dict(zip(names, map(float, values))))


def _rot(th: float, p):
    c, s = math.cos(th), math.sin(th)
    return (c * p[0] - s * p[1], s * p[0] + c * p[1])


def _add(a, b):
    return (a[0] + b[0], a[1] + b[1])


def circle_meet(p, r0, q, r1, side):
    """Intersection of circle(p, r0) and circle(q, r1), on the ``side`` (+1 left of p → q)."""
    dx, dy = q[0] - p[0], q[1] - p[1]
    d = math.hypot(dx, dy)
    a = (r0 * r0 - r1 * r1 + d * d) / (2 * d)
    h2 = r0 * r0 - a * a
    if h2 < 0:
        raise ValueError("four-bar does not close")
    h = side * math.sqrt(h2)
    ux, uy = dx / d, dy / d
    return (p[0] + a * ux - h * uy, p[1] + a * uy + h * ux)


def _circle_meet_v(px, py, r0, qx, qy, r1, side):
    """Vectorised `circle_meet`; NaN where the circles do not meet."""
    dx, dy = qx - px, qy - py
    d = np.hypot(dx, dy)
    a = (r0 * r0 - r1 * r1 + d * d) / (2 * d)
    h2 = r0 * r0 - a * a
    h = side * np.sqrt(np.where(h2 >= 0.0, h2, np.nan))
    ux, uy = dx / d, dy / d
    return px + a * ux - h * uy, py + a * uy + h * ux


# ---------------------------------------------------------------------------------------------
# Cylinder length → joint angle on the design family's branches


def boom_angle(d: Design, length):
    """q1 for boom-cylinder pin-to-pin ``length`` (NaN where not assemblable); also q1 + off."""
    rf, rm = math.hypot(d.ax, d.ay), math.hypot(d.bx, d.by)
    off = math.atan2(d.by, d.bx) - math.atan2(d.ay, d.ax)
    c = (rf * rf + rm * rm - np.asarray(length) ** 2) / (2 * rf * rm)
    psi = np.arccos(np.where(np.abs(c) <= 1.0, c, np.nan))  # q1 + off ∈ (0, π): extension raises
    q = psi - off
    return np.remainder(q + math.pi, 2 * math.pi) - math.pi, psi


def stick_angle(d: Design, length):
    """q2 for stick-cylinder ``length``; also q2 + off (∈ (−π, 0): extension crowds)."""
    cfx, cfy = d.cx - d.a1, d.cy
    rf, rm = math.hypot(cfx, cfy), math.hypot(d.ex, d.ey)
    off = math.atan2(d.ey, d.ex) - math.atan2(cfy, cfx)
    c = (rf * rf + rm * rm - np.asarray(length) ** 2) / (2 * rf * rm)
    psi = -np.arccos(np.where(np.abs(c) <= 1.0, c, np.nan))
    q = psi - off
    # represent q2 in (−3π/2, π/2]: the stick folds below the boom line
    return np.remainder(q + 1.5 * math.pi, 2 * math.pi) - 1.5 * math.pi, psi


def bucket_fourbar(d: Design, length):
    """Bucket four-bar at bucket-cylinder ``length``, stick frame.

    Returns ``(q3, kx, ky, nx, ny)`` arrays; NaN where the four-bar does not close.
    """
    L = np.asarray(length, dtype=float)
    kx, ky = _circle_meet_v(d.fx, d.fy, L, d.gx, d.gy, d.rocker, BR_F)
    n_r = math.hypot(d.nx, d.ny)
    nx, ny = _circle_meet_v(d.a2, 0.0, n_r, kx, ky, d.link, BR_N)
    q3 = np.arctan2(ny, nx - d.a2) - math.atan2(d.ny, d.nx)
    q3 = np.remainder(q3 + 1.25 * math.pi, 2 * math.pi) - 1.25 * math.pi  # in (−5π/4, 3π/4]
    return q3, kx, ky, nx, ny


def with_reference_pose(d: Design, strokes, fractions=(0.5, 0.5, 0.5)) -> tuple[Design, float]:
    """The design with its reference pose at the given fractions of each stroke (0 = retracted),
    and the four-bar side ``k_side`` for `pins`."""
    lb = d.boom_lmin + fractions[0] * strokes[0]
    ls = d.stick_lmin + fractions[1] * strokes[1]
    lu = d.bucket_lmin + fractions[2] * strokes[2]
    q1 = float(boom_angle(d, lb)[0])
    q2 = float(stick_angle(d, ls)[0])
    q3, kx, ky, nx, ny = (float(v) for v in bucket_fourbar(d, lu))
    if not all(map(math.isfinite, (q1, q2, q3))):
        raise ValueError("reference pose not assemblable")
    cross = (nx - d.gx) * (ky - d.gy) - (ny - d.gy) * (kx - d.gx)
    return replace(d, q1=q1, q2=q2, q3=q3), (1.0 if cross > 0 else -1.0)


def pins(d: Design, k_side: float = -1.0) -> dict[str, tuple[float, float]]:
    """Global pins in the reference pose."""
    O = (d.x0, d.y0)
    t1, t2, t3 = d.q1, d.q1 + d.q2, d.q1 + d.q2 + d.q3
    D = _add(O, _rot(t1, (d.a1, 0.0)))
    H = _add(D, _rot(t2, (d.a2, 0.0)))
    T = _add(H, _rot(t3, (d.a3, 0.0)))
    G = _add(D, _rot(t2, (d.gx, d.gy)))
    N = _add(H, _rot(t3, (d.nx, d.ny)))
    K = circle_meet(G, d.rocker, N, d.link, k_side)
    return {
        "boom_joint": O,
        "boom_cyl_base": _add(O, (d.ax, d.ay)),
        "boom_cyl_rod": _add(O, _rot(t1, (d.bx, d.by))),
        "stick_cyl_base": _add(O, _rot(t1, (d.cx, d.cy))),
        "stick_joint": D,
        "stick_cyl_rod": _add(D, _rot(t2, (d.ex, d.ey))),
        "bucket_cyl_base": _add(D, _rot(t2, (d.fx, d.fy))),
        "rocker_pivot": G,
        "bucket_joint": H,
        "linkage_pin": K,
        "link_pin": N,
        "tool_point": T,
    }


def design_fields() -> tuple[str, ...]:
    return tuple(f.name for f in fields(Design))


@dataclass(frozen=True)
class Extras:
    """What the linkage parameters do not fix: cylinders, masses, bucket, hydraulics."""

    name: str
    source: str
    bores: tuple[float, float, float]  # m
    rods: tuple[float, float, float]  # m
    counts: tuple[int, int, int]
    strokes: tuple[float, float, float]  # m
    masses: dict  # body → kg (boom, stick, bucket, rocker, link, *_cylinder)
    cogs: dict  # body → local (x, y) in its D-H frame (boom, stick, bucket)
    bucket_width: float
    bucket_capacity: float
    working_pressure: float
    holding_pressure: float
    # key → source comment; keys: count, bore, rod, stroke, lmin, mass_<body>, cog_<body>,
    # mass_cyl, width, capacity, working, holding, pins (defaults: "designed")
    comments: dict
    header: tuple[str, ...] = ()  # comment lines at the top of the file


def _fmt(p) -> str:
    return f"[{p[0]:.4f}, {p[1]:.4f}]"


def _c(c: dict, key: str, i: int | None = None, default: str = "designed") -> str:
    v = c.get(key, default)
    if isinstance(v, (tuple, list)):
        v = v[i if i is not None else 0]
    return v


def to_toml(d: Design, e: Extras, k_side: float = -1.0) -> str:
    P = pins(d, k_side)
    O, D, H = P["boom_joint"], P["stick_joint"], P["bucket_joint"]
    t1, t2, t3 = d.q1, d.q1 + d.q2, d.q1 + d.q2 + d.q3
    frames = {"boom": (O, t1), "stick": (D, t2), "bucket": (H, t3)}
    c = e.comments
    lines = [f"# {h}" if h else "#" for h in e.header]
    if lines:
        lines.append("")
    lines += [
        "schema = 1",
        f'name = "{e.name}"',
        f'source = "{e.source}"',
        'origin = "ground under the slew axis"',
        "ground_y = 0.0          # m, the ground the machine stands on",
        "slew_axis_x = 0.0       # m, reach is measured from the slew axis",
        "",
        f"# Pins in the reference pose (q1, q2, q3 = {math.degrees(d.q1):.1f}°, {math.degrees(d.q2):.1f}°, "
        f"{math.degrees(d.q3):.1f}°),",
        f"# {_c(c, 'pins', default='designed with scripts/fit_machine.py (not published by the maker)')}.",
        "[pins]",
    ]
    pin_comment = {
        "boom_joint": _c(c, "pin_boom_joint"),
        "stick_joint": _c(c, "pin_stick_joint"),
        "bucket_joint": _c(c, "pin_bucket_joint"),
        "tool_point": _c(c, "pin_tool_point"),
    }
    for k, v in P.items():
        lines.append(f"{k:<16}= {_fmt(v):<20}  # {pin_comment.get(k, 'designed')}")
    names = ("boom", "stick", "bucket")
    lmins = (d.boom_lmin, d.stick_lmin, d.bucket_lmin)
    for i, n in enumerate(names):
        lines += [
            "",
            f"[cylinders.{n}]",
            f"count = {e.counts[i]:<16}  # {_c(c, 'count', i)}",
            f"bore = {e.bores[i]:<17.4f}  # m, {_c(c, 'bore', i)}",
            f"rod = {e.rods[i]:<18.4f}  # m, {_c(c, 'rod', i)}",
            f"length_min = {lmins[i]:<11.4f}  # m, {_c(c, 'lmin', i)}",
            f"length_max = {lmins[i] + e.strokes[i]:<11.4f}  # m, length_min + stroke {e.strokes[i]} m ({_c(c, 'stroke', i)})",
        ]
    for n in names:
        origin, th = frames[n]
        g = _add(origin, _rot(th, e.cogs[n]))
        lines += [
            "",
            f"[bodies.{n}]",
            f"mass = {e.masses[n]:<17.1f}  # kg, {_c(c, 'mass_' + n)}",
            f"cog = {_fmt(g):<18}  # m, {_c(c, 'cog_' + n)} (local [{e.cogs[n][0]:.3f}, {e.cogs[n][1]:.3f}] in the {n} frame)",
        ]
    for n in ("rocker", "link"):
        a, b = (P["rocker_pivot"], P["linkage_pin"]) if n == "rocker" else (P["linkage_pin"], P["link_pin"])
        g = ((a[0] + b[0]) / 2, (a[1] + b[1]) / 2)
        lines += [
            "",
            f"[bodies.{n}]",
            f"mass = {e.masses[n]:<17.1f}  # kg, {_c(c, 'mass_' + n)}",
            f"cog = {_fmt(g):<18}  # m, mid-span, designed",
        ]
    for n in names:
        lines += ["", f"[bodies.{n}_cylinder]", f"mass = {e.masses[n + '_cylinder']:<17.1f}  # kg, one cylinder; {_c(c, 'mass_cyl')}"]
    lines += [
        "",
        "[bucket]",
        f"width = {e.bucket_width:<16}  # m, {_c(c, 'width')}",
        f"capacity = {e.bucket_capacity:<13}  # m³ heaped, {_c(c, 'capacity')}",
        "",
        "[hydraulics]",
        f"working_pressure = {e.working_pressure:<10.4g} # Pa, {_c(c, 'working')}",
        f"holding_pressure = {e.holding_pressure:<10.4g} # Pa, {_c(c, 'holding')}",
        "",
    ]
    return "\n".join(lines)
