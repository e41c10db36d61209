"""The seeded draw of one dig's soil: per-run parameters, the spatial field, rocks and zones.

:meth:`SoilRealization.draw` turns a nominal soil (`sim.soil.table`) and a seed into the
frozen draws of one run: a per-run soil (lognormal cohesion and adhesion, normal tan φ;
Phoon & Kulhawy 1999), a spatially correlated strength multiplier m(x), the rocks (a Poisson
draw, or scripted ones), the FEE table of `sim.soil.earthmoving` for that soil, and the
per-run soil, table and original-surface profile of each :class:`SoilZone`. Everything that
needs numpy happens here, once per run.

The time-correlated noise is the one draw that is not frozen: ``_TimeNoise`` replays its
stream (the fourth of the run's, from the same seed) on its grid `NOISE_GRID_S`, for the
stateful model of `sim.soil.wrench` to advance step by step.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .earthmoving import _fee_table
from .table import NOISE_GRID_S, Rock, SoilClass, SoilParams, SoilZone, _require, soil_class

#: Node spacing of the original-surface profile a zone keeps to measure depth, m.
ZONE_GROUND_DX_M = 0.01


def _lognormal_sigma(cov: float) -> float:
    # A lognormal with mean 1 and coefficient of variation COV has log-σ² = ln(1 + COV²).
    return math.sqrt(math.log1p(cov * cov))


@dataclass(frozen=True, slots=True)
class SoilRealization:
    """The frozen draws of one seeded run (built by :meth:`draw`).

    Attributes
    ----------
    nominal : SoilClass
        The soil class as given.
    soil : SoilClass
        The per-run soil: cohesion and adhesion times one lognormal draw (COV
        ``params.cohesion_cov``), tan φ times a clipped normal draw (COV
        ``params.tan_friction_cov``); γ, δ, swell nominal.
    params : SoilParams
        Model constants.
    seed : int
        The seed everything was drawn from.
    width_m : float
        Bucket cutting width, m.
    capacity_m3 : float
        Heaped bucket capacity, m³ (turns ``fill_frac`` into a contents mass).
    x_min_m, x_max_m : float
        Extent of the stochastic fields along x, m (clamped outside).
    spatial_multiplier : tuple of float
        m(x) at ``x_min_m + k · spatial_dx_m``; mean 1, lognormal, exponential correlation.
    spatial_dx_m : float
        Node spacing of ``spatial_multiplier``, m.
    rocks : tuple of Rock
        Rocks sorted by x.
    rake_grid_rad : tuple of float
        Rake nodes of the FEE table, rad (uniform, ``rake_min_rad``…``rake_max_rad``).
    mix_grid : tuple of float
        Nodes of t = P / (P + c + c_a) in [0, 1] (uniform), P = γ g d + 2q.
    fee_table : tuple of float
        min over β of t N_γ + (1 − t) (c N_c + c_a N_a) / (c + c_a) for the per-run soil,
        row-major (t, ρ). Then F = w d (P + c + c_a) · table — an exact rewriting of FEE.
    zones : tuple of SoilZone
        Boxes of different ground, in order (later ones win where they overlap).
    zone_soils : tuple of SoilClass
        The per-run soil of each zone (the same draws as ``soil``: cohesion and adhesion times
        the one lognormal factor, tan φ times the one normal factor).
    zone_fee_tables : tuple of tuple of float
        ``fee_table`` of each zone's per-run soil (same grids).
    zone_ground : tuple of tuple of float
        Original surface height of each zone at ``x_min_m + k · ZONE_GROUND_DX_M`` (the
        last node at ``x_max_m``; spacing ``zone_ground_dx_m``), m.
    zone_ground_dx_m : tuple of float
        That spacing per zone, m (≤ `ZONE_GROUND_DX_M`).

    The time-noise stream is not stored: :class:`SoilModel` re-derives it from ``seed``.
    """

    nominal: SoilClass
    soil: SoilClass
    params: SoilParams
    seed: int
    width_m: float
    capacity_m3: float
    x_min_m: float
    x_max_m: float
    spatial_multiplier: tuple[float, ...]
    spatial_dx_m: float
    rocks: tuple[Rock, ...]
    rake_grid_rad: tuple[float, ...]
    mix_grid: tuple[float, ...]
    fee_table: tuple[float, ...]
    zones: tuple[SoilZone, ...] = ()
    zone_soils: tuple[SoilClass, ...] = ()
    zone_fee_tables: tuple[tuple[float, ...], ...] = ()
    zone_ground: tuple[tuple[float, ...], ...] = ()
    zone_ground_dx_m: tuple[float, ...] = ()

    @classmethod
    def draw(cls, soil: SoilClass | str, params: SoilParams, seed: int, x_min_m: float,
             x_max_m: float, width_m: float, capacity_m3: float,
             ground_y_m: float | Callable[[float], float] = 0.0,
             rocks: tuple[Rock, ...] | list[Rock] | None = None,
             extra_rocks: tuple[Rock, ...] | list[Rock] = (),
             zones: tuple[SoilZone, ...] | list[SoilZone] = ()) -> SoilRealization:
        """Draw one run from ``numpy.random.default_rng(seed)``.

        The generator is split (``Generator.spawn``) into independent streams for the
        parameters, the spatial field, the rocks and the time noise, so changing e.g. the
        field extent does not change the rocks.

        Parameters
        ----------
        soil : SoilClass or str
            Nominal soil (a :data:`SOIL_CLASSES` name is looked up).
        params : SoilParams
            Model constants.
        seed : int
            Non-negative integer seed.
        x_min_m, x_max_m : float
            Extent of the cut along x, m (the field is clamped outside).
        width_m : float
            Bucket cutting width, m.
        capacity_m3 : float
            Heaped bucket capacity, m³.
        ground_y_m : float or callable, optional
            Original ground height, m, or a function x → height (e.g.
            ``Terrain.surface_y``); rock depths are measured below it.
        rocks : sequence of Rock, optional
            Use exactly these rocks instead of the Poisson draw (scripted scenarios/tests).
        extra_rocks : sequence of Rock, optional
            Scripted rocks added to the Poisson draw (or to ``rocks``); the drawn rocks are the
            same as without them.
        zones : sequence of SoilZone, optional
            Boxes of different ground; depths are measured below ``ground_y_m``. No zones: the
            realization and every force are exactly those of a run without this argument.

        Returns
        -------
        SoilRealization

        Raises
        ------
        ValueError
            Naming the bad argument.
        """
        if isinstance(soil, str):
            soil = soil_class(soil)
        _check_draw(seed, x_min_m, x_max_m, width_m, capacity_m3)
        ground = ground_y_m if callable(ground_y_m) else (lambda _x, _y=float(ground_y_m): _y)

        rng_params, rng_field, rng_rocks, _ = _streams(int(seed))
        factors = _per_run_factors(rng_params, params)
        run_soil = _per_run_soil(soil, factors)
        field, dx = _spatial_field(rng_field, params, x_min_m, x_max_m)
        rocks = _run_rocks(rng_rocks, params, x_min_m, x_max_m, ground, rocks, extra_rocks)
        rake_grid, mix_grid, table = _fee_table(run_soil, params)
        zones = tuple(zones)
        zone_soils, zone_tables, zone_ground, zone_dx = _zone_draws(zones, factors, params, ground)
        return cls(nominal=soil, soil=run_soil, params=params, seed=int(seed),
                   width_m=float(width_m), capacity_m3=float(capacity_m3),
                   x_min_m=float(x_min_m), x_max_m=float(x_max_m),
                   spatial_multiplier=field, spatial_dx_m=dx, rocks=rocks,
                   rake_grid_rad=rake_grid, mix_grid=mix_grid, fee_table=table,
                   zones=zones, zone_soils=tuple(zone_soils),
                   zone_fee_tables=tuple(zone_tables), zone_ground=tuple(zone_ground),
                   zone_ground_dx_m=tuple(zone_dx))

    def zone_at(self, x_m: float, y_m: float) -> int | None:
        """Index of the zone whose box holds the point (x, y), m — the last such zone — or
        None (the main soil). The depth is the original surface height at x minus y."""
        for i in range(len(self.zones) - 1, -1, -1):
            zone = self.zones[i]
            if zone.x_min_m <= x_m <= zone.x_max_m:
                depth = _zone_ground_at(self.zone_ground[i], zone.x_min_m,
                                        self.zone_ground_dx_m[i], x_m) - y_m
                if zone.depth_min_m <= depth <= zone.depth_max_m:
                    return i
        return None

    def spatial_multiplier_at(self, x_m: float) -> float:
        """m(x), linearly interpolated, clamped outside [x_min_m, x_max_m] (dimensionless)."""
        f = (x_m - self.x_min_m) / self.spatial_dx_m
        last = len(self.spatial_multiplier) - 1
        if f <= 0.0:
            return self.spatial_multiplier[0]
        if f >= last:
            return self.spatial_multiplier[last]
        i = int(f)
        m0 = self.spatial_multiplier[i]
        return m0 + (f - i) * (self.spatial_multiplier[i + 1] - m0)


def _zone_ground_at(heights: tuple[float, ...] | list[float], x0_m: float, dx_m: float,
                    x_m: float) -> float:
    """Original surface height at x_m from a zone's profile (linear, clamped), m."""
    f = (x_m - x0_m) / dx_m
    last = len(heights) - 1
    if f <= 0.0:
        return heights[0]
    if f >= last:
        return heights[last]
    i = int(f)
    return heights[i] + (f - i) * (heights[i + 1] - heights[i])


def _check_draw(seed: int, x_min_m: float, x_max_m: float, width_m: float,
                capacity_m3: float) -> None:
    """Raise ValueError naming the first bad scalar argument of :meth:`SoilRealization.draw`."""
    _require(isinstance(seed, (int, np.integer)) and not isinstance(seed, bool)
             and seed >= 0, "seed", "must be a non-negative int", seed)
    _require(math.isfinite(x_min_m) and math.isfinite(x_max_m) and x_max_m > x_min_m,
             "x_max_m", "must be finite and > x_min_m", x_max_m)
    _require(math.isfinite(width_m) and width_m > 0.0, "width_m", "must be finite and > 0",
             width_m)
    _require(math.isfinite(capacity_m3) and capacity_m3 > 0.0, "capacity_m3",
             "must be finite and > 0", capacity_m3)


class _RunFactors(NamedTuple):
    """The per-run draws that scale a nominal soil: cohesion (and adhesion) and tan φ."""

    c_factor: float
    phi_factor: float


def _per_run_factors(rng: np.random.Generator, params: SoilParams) -> _RunFactors:
    """Draw the run's cohesion and tan φ factors from the parameter stream."""
    # Per-run draws (Phoon & Kulhawy 1999 COVs): lognormal cohesion with mean = nominal,
    # normal tan φ; both clipped at ±3σ. Adhesion follows cohesion (c_a ≈ α c_u).
    s_c = _lognormal_sigma(params.cohesion_cov)
    z_c, z_phi = np.clip(rng.standard_normal(2), -3.0, 3.0)
    c_factor = math.exp(s_c * float(z_c) - 0.5 * s_c * s_c)
    phi_factor = 1.0 + params.tan_friction_cov * float(z_phi)
    return _RunFactors(c_factor, phi_factor)


def _per_run_soil(nominal: SoilClass, factors: _RunFactors) -> SoilClass:
    """The run's soil: ``nominal`` with its cohesion, adhesion and tan φ scaled by the draws."""
    tan_phi = math.tan(nominal.friction_rad) * factors.phi_factor
    return dataclasses.replace(
        nominal, cohesion_pa=nominal.cohesion_pa * factors.c_factor,
        adhesion_pa=nominal.adhesion_pa * factors.c_factor, friction_rad=math.atan(tan_phi))


def _spatial_field(rng: np.random.Generator, params: SoilParams, x_min_m: float,
                   x_max_m: float) -> tuple[tuple[float, ...], float]:
    """Draw m(x) on its grid over [x_min_m, x_max_m]: the nodes and their spacing, m."""
    # Spatial multiplier: exponential covariance exp(−|Δx|/ℓ) sampled exactly by an AR(1)
    # on the grid, z_{k+1} = a z_k + √(1−a²) ε_k with a = exp(−Δx/ℓ); m = exp(s z − s²/2).
    n_nodes = max(2, math.ceil((x_max_m - x_min_m) / params.spatial_cell_m) + 1)
    dx = (x_max_m - x_min_m) / (n_nodes - 1)
    a = math.exp(-dx / params.spatial_correlation_m)
    b = math.sqrt(1.0 - a * a)
    eps = rng.standard_normal(n_nodes)
    z = np.empty(n_nodes)
    z[0] = eps[0]
    for k in range(1, n_nodes):
        z[k] = a * z[k - 1] + b * eps[k]
    s_m = _lognormal_sigma(params.spatial_cov)
    return tuple(np.exp(s_m * z - 0.5 * s_m * s_m).tolist()), dx


def _run_rocks(rng: np.random.Generator, params: SoilParams, x_min_m: float, x_max_m: float,
               ground: Callable[[float], float], rocks: tuple[Rock, ...] | list[Rock] | None,
               extra_rocks: tuple[Rock, ...] | list[Rock]) -> tuple[Rock, ...]:
    """The run's rocks sorted by x: ``rocks`` (else the Poisson draw) plus ``extra_rocks``."""
    if rocks is None:
        rocks = _draw_rocks(rng, params, x_min_m, x_max_m, ground)
    extra_rocks = tuple(extra_rocks)
    for i, rk in enumerate(extra_rocks):
        _require(isinstance(rk, Rock), f"extra_rocks[{i}]", "must be a Rock", rk)
    return tuple(sorted(tuple(rocks) + extra_rocks, key=lambda r: r.x_m))


def _zone_draws(zones: tuple[SoilZone, ...], factors: _RunFactors, params: SoilParams,
                ground: Callable[[float], float]):
    """Per zone: its per-run soil, FEE table, original-surface profile and that profile's
    spacing (four lists, in zone order)."""
    zone_soils, zone_tables, zone_ground, zone_dx = [], [], [], []
    for i, zone in enumerate(zones):
        _require(isinstance(zone, SoilZone), f"zones[{i}]", "must be a SoilZone", zone)
        z_soil = _per_run_soil(zone.soil, factors)
        zone_soils.append(z_soil)
        zone_tables.append(_fee_table(z_soil, params)[2])
        n = max(1, math.ceil((zone.x_max_m - zone.x_min_m) / ZONE_GROUND_DX_M))
        zdx = (zone.x_max_m - zone.x_min_m) / n
        zone_ground.append(tuple(float(ground(zone.x_min_m + k * zdx))
                                 for k in range(n + 1)))
        zone_dx.append(zdx)
    return zone_soils, zone_tables, zone_ground, zone_dx


def _streams(seed: int) -> list[np.random.Generator]:
    """The four independent streams of a run: parameters, spatial field, rocks, time noise.

    All from ``numpy.random.default_rng(seed)`` (``Generator.spawn``), never the global RNG.
    """
    return np.random.default_rng(seed).spawn(4)


def _draw_rocks(rng: np.random.Generator, params: SoilParams, x_min_m: float, x_max_m: float,
                ground: Callable[[float], float]) -> tuple[Rock, ...]:
    # Homogeneous Poisson process in x; radius and break force uniform over their ranges;
    # centre depth uniform between the radius (just buried) and rock_max_depth_m.
    n = int(rng.poisson(params.rock_density_per_m * (x_max_m - x_min_m)))
    xs = rng.uniform(x_min_m, x_max_m, n)
    radii = rng.uniform(params.rock_radius_min_m, params.rock_radius_max_m, n)
    u_depth = rng.uniform(0.0, 1.0, n)
    breaks = rng.uniform(params.rock_break_min_n, params.rock_break_max_n, n)
    out = []
    for x, r, u, fb in zip(xs.tolist(), radii.tolist(), u_depth.tolist(), breaks.tolist()):
        depth = r + u * max(0.0, params.rock_max_depth_m - r)
        out.append(Rock(x, float(ground(x)) - depth, r, fb))
    return tuple(out)


class _TimeNoise:
    """The run's time-correlated shear-failure multiplier ``m``, from the seed at time 0.

    An Ornstein–Uhlenbeck ξ (correlation time ``noise_tau_s``, stationary N(0, 1)) on the grid
    t_k = k · `NOISE_GRID_S`, drawn from the fourth of the run's streams (`_streams`) and
    linear between grid points, so a run sees the same path at any plant step; the
    multiplier is the lognormal m = exp(s ξ − s²/2), s from ``noise_cov``.
    """

    __slots__ = ("_s", "_half_s2", "_inv_grid", "_a", "_b", "_rng", "_normals",
                 "_normal_i", "_xi", "_xi_prev", "_k", "_u", "m")

    _NORMAL_BLOCK = 4096

    def __init__(self, seed: int, params: SoilParams) -> None:
        self._s = _lognormal_sigma(params.noise_cov)
        self._half_s2 = 0.5 * self._s * self._s
        # the noise lives on a fixed time grid (NOISE_GRID_S), whatever the plant's step
        self._inv_grid = 1.0 / NOISE_GRID_S
        self._a = math.exp(-NOISE_GRID_S / params.noise_tau_s)
        self._b = math.sqrt(1.0 - self._a * self._a)
        self._rng = _streams(seed)[3]
        self._normals = self._rng.standard_normal(self._NORMAL_BLOCK).tolist()
        # OU started from its stationary distribution N(0, 1).
        self._xi = self._xi_prev = self._normals[0]
        self._normal_i = 1
        self._k = 0  # the grid point ξ_k = _xi, ξ_{k−1} = _xi_prev
        self._u = 0.0  # model time in grid periods
        self.m = math.exp(self._s * self._xi - self._half_s2)

    def advance(self, dt_s: float) -> None:
        """Advance the noise by ``dt_s`` > 0, s, and update ``m``."""
        # ξ on the grid t_k = k·NOISE_GRID_S (exact OU steps, ξ_k = a ξ_{k−1} + √(1−a²) ε_k,
        # one normal per grid point), linear between grid points: the same path at any plant step
        u = self._u + dt_s * self._inv_grid
        self._u = u
        k = self._k
        if k < u:
            xi = self._xi
            i = self._normal_i
            # the loop's constants and the block read once (a 2 ms step takes two grid points)
            block = self._NORMAL_BLOCK
            a, b, normals = self._a, self._b, self._normals
            while k < u:
                if i >= block:
                    normals = self._normals = self._rng.standard_normal(block).tolist()
                    i = 0
                xi_prev = xi
                xi = a * xi + b * normals[i]
                i += 1
                k += 1
            self._xi_prev = xi_prev
            self._xi = xi
            self._normal_i = i
            self._k = k
        if u == k:
            xi = self._xi
        else:
            xi = self._xi_prev + (u - (k - 1)) * (self._xi - self._xi_prev)
        self.m = math.exp(self._s * xi - self._half_s2)
