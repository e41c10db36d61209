"""The derived constants of a front linkage (`Linkage`) and the angle convention they use.

They are what the geometry's hot paths read; `kinematics.machine` derives them from a machine
file, `kinematics.geometry` computes with them. Kept apart from both so that neither imports the
other's module to get them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Linkage:
    """Derived constants of the linkage, flat floats for the scalar hot paths.

    Local coordinates are in the D-H frames (see module docstring). ``tri`` constants describe
    a cylinder between a point fixed to the previous frame (distance ``rf`` from the joint) and a
    point on the moving frame (distance ``rm``):
    L² = rf² + rm² − 2·rf·rm·cos(q + off)  (Hemami eq. 11 and 14 in law-of-cosines form),
    with ``sgn`` = sign of sin(q + off) on the machine's assembly branch.
    """

    # boom joint (global) and D-H lengths
    x0: float
    y0: float
    a1: float
    a2: float
    a3: float
    # boom cylinder: chassis point A (global), boom point B (boom frame)
    ax: float
    ay: float
    bx: float
    by: float
    b_rf: float
    b_rm: float
    b_off: float
    b_sgn: float
    # stick cylinder: boom point C (boom frame), stick point E (stick frame)
    cx: float
    cy: float
    ex: float
    ey: float
    s_rf: float
    s_rm: float
    s_off: float
    s_sgn: float
    # bucket four-bar, stick frame: cylinder base F, rocker pivot G, bucket joint H = (a2, 0)
    fx: float
    fy: float
    gx: float
    gy: float
    rocker_m: float  # |G K|
    link_m: float  # |K N|
    n_r: float  # |H N|
    n_ang: float  # angle of H→N in the bucket frame
    br_k: float  # side of line G→N that K lies on (+1 left)
    br_f: float  # side of line F→G that K lies on
    br_n: float  # side of line H→K that N lies on



def wrap_near(angle: float, centre: float) -> float:
    """``angle`` shifted by a multiple of 2π into (centre − π, centre + π]."""
    return centre + math.remainder(angle - centre, 2.0 * math.pi)


__all__ = ["Linkage", "wrap_near"]
