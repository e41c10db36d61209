"""Soil classes and the digging-resistance model of the plant simulator.

The package's layers, each importing only those above it in this list:

* `sim.soil.table` — the records: :class:`SoilClass` and the default soil table
  :data:`SOIL_CLASSES` of ``docs/sources.md``, the model's constants :class:`SoilParams`,
  :class:`Rock`, :class:`RockEvent`, :class:`SoilZone`.
* `sim.soil.earthmoving` — :func:`fee` / :func:`fee_at_beta`, Reece's Fundamental
  Earthmoving Equation with McKyes' factors (Reece 1964; McKyes 1985, *Soil Cutting and
  Tillage*), exactly as the reference states it (the boundary/offline path), and its
  (t, ρ) table for the hot path.
* `sim.soil.realisation` — :class:`SoilRealization`, the seeded draw of one dig's soil:
  per-run parameters, a spatially correlated strength multiplier, Poisson-placed (and
  scripted) rocks, :class:`SoilZone` boxes of different ground, the time noise's stream.
* `sim.soil.wrench` — :class:`SoilModel`, the state that evolves in a run, and
  :meth:`SoilModel.wrench`, the soil's wrench on the bucket the simulator calls every plant
  step (plain floats and :mod:`math`; everything numpy was precomputed by the draw).
* `sim.soil.blade` — :func:`blade_force`, the model's force on a flat blade (a soil-bin test).

Conventions (``docs/architecture.md``): SI units, x forward (towards the bucket), y up, angles
counter-clockwise positive. The wrench ``(Fx, Fy, Mz)`` is what the soil applies **to the
bucket**, at the tool point (cutting edge).
"""

from .blade import blade_force
from .earthmoving import FeeResult, fee, fee_at_beta
from .realisation import SoilRealization
from .table import (
    GRAVITY_M_S2,
    NOISE_GRID_S,
    NOISE_TAU_MIN_S,
    SOIL_CLASSES,
    Rock,
    RockEvent,
    SoilClass,
    SoilParams,
    SoilZone,
    soil_class,
)
from .wrench import SoilModel, WrenchBreakdown

__all__ = [
    "GRAVITY_M_S2",
    "NOISE_GRID_S",
    "NOISE_TAU_MIN_S",
    "SoilClass",
    "SOIL_CLASSES",
    "soil_class",
    "FeeResult",
    "fee",
    "fee_at_beta",
    "SoilParams",
    "Rock",
    "RockEvent",
    "SoilZone",
    "SoilRealization",
    "WrenchBreakdown",
    "SoilModel",
    "blade_force",
]
