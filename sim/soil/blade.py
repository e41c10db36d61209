"""The plant's soil force on a flat blade: the model seen as a soil-bin test would see it.

:func:`blade_force` evaluates `sim.soil.wrench`'s :meth:`SoilModel.wrench` itself on a quiet
realization (`sim.soil.realisation`), for comparing the plant's soil with published
soil-bin drafts (``docs/simulator.md``).
"""

from __future__ import annotations

import dataclasses
import math

from .realisation import SoilRealization
from .table import SoilClass, SoilParams, _require
from .wrench import SoilModel


def blade_force(soil: SoilClass | str, width_m: float, depth_m: float, rake_rad: float, travel_m: float,
                speed_mps: float, params: SoilParams | None = None) -> tuple[float, float]:
    """The plant's soil force on a flat blade: what a soil-bin test of the model would measure.

    A blade ``width_m`` wide, raked at ``rake_rad`` from the horizontal (McKyes' α: π/2 is a
    vertical blade), cutting ``depth_m`` deep in level ground at ``speed_mps``, after it has
    pushed ``travel_m`` through the soil: everything it cut, swollen, piles up ahead of it
    (heap_m3 = swell · w · d · travel) and bears on the failure wedge as a surcharge
    (`SoilModel.wrench`). Evaluated by `SoilModel.wrench` itself, on a realization of ``soil``
    with no scatter (every cov 0, the spatial field 1, no time noise, no rocks) and without
    what only a bucket has (side plates, contents): FEE with the surcharge, the blunt edge, the
    calibration factor, the speed regularisation tanh(v / v₀).

    What the model does not have, and so this cannot show: a rate effect above v₀ (soil-bin
    drafts rise with speed and its square; clay's dynamic strength is ≈ 1.5 × its static), and a
    pile that spills sideways or past the blade's top (the surcharge grows without bound).

    Parameters
    ----------
    soil : SoilClass or str
        The soil (a :data:`SOIL_CLASSES` name is looked up).
    width_m, depth_m : float
        Blade width and cutting depth, m, > 0.
    rake_rad : float
        Blade angle from the horizontal, rad, in (0, π); the model clamps it to
        [``rake_min_rad``, ``rake_max_rad``] as the bucket's.
    travel_m : float
        Distance pushed at that depth, m, ≥ 0 (0: no pile yet).
    speed_mps : float
        Blade speed, m/s, > 0.
    params : SoilParams, optional
        Model constants (default `SoilParams()`, the plant's).

    Returns
    -------
    (horizontal_n, vertical_n) : tuple of float
        The draft H against the motion, N (> 0), and the vertical force on the blade, N, + up.

    Raises
    ------
    ValueError
        Naming the bad argument.
    """
    for name, v, lo_ok in (("width_m", width_m, False), ("depth_m", depth_m, False), ("travel_m", travel_m, True),
                           ("speed_mps", speed_mps, False), ("rake_rad", rake_rad, False)):
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and (v >= 0.0 if lo_ok else v > 0.0)
        _require(ok, name, "must be a finite number " + ("≥ 0" if lo_ok else "> 0"), v)
    _require(rake_rad < math.pi, "rake_rad", "must be < π", rake_rad)
    base = SoilParams() if params is None else params
    quiet = dataclasses.replace(base, cohesion_cov=0.0, tan_friction_cov=0.0, spatial_cov=0.0, noise_cov=0.0,
                                rock_density_per_m=0.0, side_plate_length_m=0.0, content_friction=0.0)
    real = SoilRealization.draw(soil, quiet, 0, -1.0, 1.0, float(width_m), 1.0, rocks=())
    model = SoilModel(real)
    heap = real.soil.swell * width_m * depth_m * travel_m
    # travelling +x: the blade runs from the edge up and back, −e = (−cos α, sin α), so that
    # cos ρ = e·û = cos α (`SoilModel.wrench`'s geometry)
    fx, fy, _ = model.wrench(0.0, -float(depth_m), float(speed_mps), 0.0, -float(rake_rad), 0.0, 0.0, heap, 0.0)
    return -fx, fy

