"""The per-step soil wrench on the bucket: the stateful model the plant calls every step.

:class:`SoilModel` wraps the frozen draws of one run (`sim.soil.realisation`) with the little
state that evolves — the time noise, the rocks still in place, the dislodge events — and
evaluates :meth:`SoilModel.wrench`, the soil's force and moment on the bucket, every plant
step. The hot path is plain floats and :mod:`math`; everything that needs numpy (the FEE
minimisation over β, the random fields) was precomputed by the draw.

The model, as :meth:`SoilModel.wrench` evaluates it. The wrench ``(Fx, Fy, Mz)`` is what the
soil applies **to the bucket**, at the tool point (cutting edge).

Geometry. e = (cos φ, sin φ) is the direction bucket joint → tool point (φ =
``bucket_angle_rad``), û = v / |v| the direction of travel. The blade runs from the
tool point back along −e; FEE's rake ρ is the angle between that blade and −û (so a
vertical blade moving horizontally has ρ = 90°, a blade leaning back like a ramp a small
ρ): cos ρ = (−e)·(−û) = e·û. ρ is clamped to [rake_min_rad, rake_max_rad]. n̂ is the
unit normal to û on the blade's side (n̂·(−e) ≥ 0) — "up" towards the free surface in
FEE's picture.

Forces (all lumped at the tool point):

* FEE (Reece 1964; McKyes 1985) with depth d = max(0, surface − tip_y) and surcharge
  q = γ_loose g · heap_m3 / (w · heap_length_m); H = F sin(ρ+δ) acts along −û.
  V = F cos(ρ+δ) acts along −n̂: into the soil for ρ+δ < 90° (a raked blade is drawn
  in), out of it for ρ+δ > 90° — the sign the wedge's force balance gives.
* Side plates (Balovnev): 2 · d · L · [K0 (γ g d / 2 + q) tan δ + c_a], along −û.
* Blunt edge / teeth: k (c + γ g d) · w · min(d, t_edge), along −û.
* Contents: μ · fill · capacity · γ_loose · g · min(1, d / ramp), along −û. The
  contents' weight is NOT included (the arm dynamics carries the payload mass).

Zones: if the tool point lies in a :class:`SoilZone`'s box (x and depth below the
original surface; the last such zone wins), that zone's per-run γ, c, φ, δ, c_a
replace the main soil's in FEE, the side plates and the edge; the contents and the
heap's surcharge keep the main soil's loose density. With no zones this path is not
entered.

All soil terms are scaled by calibration · m(x) · noise · tanh(|v| / v0) · κ: at zero
speed the soil force is exactly 0 and it never pushes the bucket along its motion.
Above ground (d = 0) the soil part is exactly 0. κ ∈ [0, 1] is the lip's contact with the
face it bears on (`sim.terrain.lip_contact`: 1 for a blade moving into it, v_c / (|v| + v_c)
for one backing straight out of it; the caller's, 1 by default).

Rocks: the bucket meets a rock along its chord, the segment from the tool point back
to the bucket joint (``chord_m``, the machine's a3; the bucket's bottom and back lie
just outside it, so the chord is the outline a little short): a rock whose circle
contains a point of the chord pushes the chord's point nearest its centre out
radially with stiffness × penetration (opposing motion into the rock; a rock hit on its
top pushes the bucket up and over it, and the bucket rides it until its heel is past,
instead of its body passing through). A contact behind the tool point adds its moment
about the tool point, Mz. When that force exceeds the rock's break force the rock
breaks loose (an event recorded): from then on its force is capped at the break force
and falls linearly with the tip's travel in contact, to zero after
``rock_release_m``, when the rock is removed. A rock stronger
than the machine keeps producing the spring force; the hydraulics stall.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

from .realisation import SoilRealization, _TimeNoise
from .table import GRAVITY_M_S2, Rock, RockEvent, SoilClass, SoilParams, SoilZone


class _SoilConsts(NamedTuple):
    """The constants of one soil (the main soil or a zone's) that the resistance reads."""

    gamma_g: float  # γ g, N/m³
    cohesion_pa: float  # c
    adhesion_pa: float  # c_a
    fee_table: list[float]  # SoilRealization.fee_table, row-major (t, ρ)
    metal_friction_rad: float  # δ
    tan_delta: float  # tan δ
    k0: float  # Jaky's K0 = 1 − sin φ


@dataclass(frozen=True, slots=True)
class WrenchBreakdown:
    """Components of the last :meth:`SoilModel.wrench` call (ground truth for logs/tests).

    Soil terms are before the common scale. The returned force is
    −scale · [(fee_horizontal_n + side_n + edge_n + content_n) û + fee_vertical_n n̂] plus the
    rock force (û the direction of travel, n̂ its normal on the blade's side).

    Attributes
    ----------
    depth_m : float
        Cut depth d, m.
    rake_rad : float
        Rake angle ρ used (after clamping), rad.
    surcharge_pa : float
        Surcharge q from the heap, Pa.
    fee_n : float
        FEE force F, N.
    fee_horizontal_n, fee_vertical_n : float
        H and V, N.
    side_n : float
        Side-plate friction, N.
    edge_n : float
        Blunt edge / teeth penetration resistance, N.
    content_n : float
        Contents friction, N.
    scale : float
        calibration × m(x) × noise × tanh(|v| / v0) × κ (κ the face contact).
    spatial_multiplier, noise_multiplier : float
        m(x) and the time-noise multiplier.
    rock_fx_n, rock_fy_n : float
        Rock contact force on the bucket, N.
    zone : int or None
        Index of the :class:`SoilZone` whose soil acted (into
        :attr:`SoilRealization.zones`), None for the main soil (or no soil force).
    rock_mz_nm : float
        Moment of the rock contact forces about the tool point, N·m (a rock touching the
        bucket's chord behind the tool point).
    """

    depth_m: float
    rake_rad: float
    surcharge_pa: float
    fee_n: float
    fee_horizontal_n: float
    fee_vertical_n: float
    side_n: float
    edge_n: float
    content_n: float
    scale: float
    spatial_multiplier: float
    noise_multiplier: float
    rock_fx_n: float
    rock_fy_n: float
    zone: int | None = None
    rock_mz_nm: float = 0.0


class SoilModel:
    """One seeded run of the soil: frozen draws plus the little state that evolves.

    The evolving state is the Ornstein–Uhlenbeck noise value and its random stream, the set
    of rocks still in place, the dislodge events and the model time. :meth:`reset` restores
    the initial state, so a run can be replayed bit-identically.

    Parameters
    ----------
    realization : SoilRealization
        The draws (see :meth:`realize`).
    chord_m : float
        Length of the bucket's chord, tool point → bucket joint (the machine's ``a3``), m, along
        which rocks touch the bucket; 0: the tool point alone.
    """

    __slots__ = (
        "realization", "_noise", "_t_s", "_alive", "_held", "_inv_release", "_events", "_rock_x", "_rock_y",
        "_rock_r", "_rock_fb", "_rock_r_max", "_field", "_field_last", "_field_x0",
        "_field_inv_dx", "_soil_consts", "_n_rake", "_rake0", "_inv_drake", "_inv_dmix",
        "_rake_min", "_rake_max",
        "_side_len2", "_edge_k", "_edge_t", "_content_k", "_content_inv_ramp", "_q_per_m3",
        "_width", "_cal", "_inv_v0",
        "_stiffness", "_last", "_last_mix_cell", "_zones", "_zone_x_lo", "_zone_x_hi", "_chord",
    )

    def __init__(self, realization: SoilRealization, chord_m: float = 0.0) -> None:
        if not (math.isfinite(chord_m) and chord_m >= 0.0):
            raise ValueError(f"chord_m: must be finite and >= 0, got {chord_m!r}")
        self.realization = realization
        self._chord = float(chord_m)
        r, p, s = realization, realization.params, realization.soil
        g = GRAVITY_M_S2
        # Hot-path constants as plain floats/lists (attribute + list access beats numpy
        # scalars by ~3x at this size).
        self._field = list(r.spatial_multiplier)
        self._field_last = len(self._field) - 1
        self._field_x0 = r.x_min_m
        self._field_inv_dx = 1.0 / r.spatial_dx_m
        self._n_rake = len(r.rake_grid_rad)
        self._rake0 = r.rake_grid_rad[0]
        self._inv_drake = (self._n_rake - 1) / (r.rake_grid_rad[-1] - r.rake_grid_rad[0])
        self._inv_dmix = float(len(r.mix_grid) - 1)
        self._last_mix_cell = len(r.mix_grid) - 2
        self._rake_min = p.rake_min_rad
        self._rake_max = p.rake_max_rad
        # Jaky: K0 = 1 − sin φ (at-rest earth-pressure coefficient on the side plates)
        self._soil_consts = _SoilConsts(s.density_kg_m3 * g, s.cohesion_pa, s.adhesion_pa,
                                        list(r.fee_table), s.metal_friction_rad,
                                        math.tan(s.metal_friction_rad), 1.0 - math.sin(s.friction_rad))
        self._side_len2 = 2.0 * p.side_plate_length_m
        self._edge_k = p.edge_bearing_factor * r.width_m
        self._edge_t = p.edge_thickness_m
        # contents mass = fill · capacity · γ_loose; friction = μ m g
        self._content_k = p.content_friction * r.capacity_m3 * s.loose_density_kg_m3 * g
        self._content_inv_ramp = 1.0 / p.content_ramp_depth_m
        # q = γ_loose g h_heap, h_heap = heap_m3 / (w L_heap)
        self._q_per_m3 = s.loose_density_kg_m3 * g / (r.width_m * p.heap_length_m)
        self._width = r.width_m
        self._cal = p.calibration
        self._inv_v0 = 1.0 / p.regularisation_speed_m_s
        self._stiffness = p.rock_stiffness_n_m
        self._inv_release = 1.0 / p.rock_release_m
        self._rock_x = [rk.x_m for rk in r.rocks]
        self._rock_y = [rk.y_m for rk in r.rocks]
        self._rock_r = [rk.radius_m for rk in r.rocks]
        self._rock_fb = [rk.break_force_n for rk in r.rocks]
        self._rock_r_max = max(self._rock_r, default=0.0)
        # zones, last first (the later zone wins): box, original-surface profile and the
        # soil constants that replace the main soil's inside the box
        zones = []
        for i, (zone, zs, ztab, zground, zdx) in enumerate(zip(
                r.zones, r.zone_soils, r.zone_fee_tables, r.zone_ground, r.zone_ground_dx_m)):
            consts = _SoilConsts(zs.density_kg_m3 * g, zs.cohesion_pa, zs.adhesion_pa, list(ztab),
                                 zs.metal_friction_rad, math.tan(zs.metal_friction_rad),
                                 1.0 - math.sin(zs.friction_rad))
            zones.append((zone.x_min_m, zone.x_max_m, zone.depth_min_m, zone.depth_max_m,
                          list(zground), 1.0 / zdx, len(zground) - 1, i, consts))
        zones.reverse()
        self._zones = zones
        self._zone_x_lo = min((z[0] for z in zones), default=0.0)
        self._zone_x_hi = max((z[1] for z in zones), default=0.0)
        self.reset()

    @classmethod
    def realize(cls, soil: SoilClass | str, params: SoilParams, seed: int, x_min_m: float,
                x_max_m: float, width_m: float, capacity_m3: float,
                ground_y_m: float | Callable[[float], float] = 0.0,
                rocks: tuple[Rock, ...] | list[Rock] | None = None,
                extra_rocks: tuple[Rock, ...] | list[Rock] = (),
                zones: tuple[SoilZone, ...] | list[SoilZone] = (), chord_m: float = 0.0) -> SoilModel:
        """Draw a :class:`SoilRealization` (same arguments as :meth:`SoilRealization.draw`)
        and wrap it in a fresh model; ``chord_m`` as for the model."""
        return cls(SoilRealization.draw(soil, params, seed, x_min_m, x_max_m, width_m,
                                        capacity_m3, ground_y_m, rocks, extra_rocks, zones), chord_m)

    def reset(self) -> None:
        """Restore the initial state: noise stream from its seed, all rocks back, no events,
        time 0."""
        self._noise = _TimeNoise(self.realization.seed, self.realization.params)
        self._t_s = 0.0
        self._alive = [True] * len(self._rock_x)
        # the share of its break force a rock that has broken loose still resists with (1.0
        # while it holds)
        self._held = [1.0] * len(self._rock_x)
        self._events: list[RockEvent] = []
        self._last = None

    @property
    def events(self) -> tuple[RockEvent, ...]:
        """Rock dislodge events so far, in order."""
        return tuple(self._events)

    @property
    def rocks_in_place(self) -> tuple[Rock, ...]:
        """Rocks still in the ground (one that broke loose stays until it has been shoved
        ``rock_release_m``)."""
        return tuple(rk for rk, a in zip(self.realization.rocks, self._alive) if a)

    @property
    def time_s(self) -> float:
        """Model time, the sum of all ``dt_s`` passed to :meth:`wrench`, s."""
        return self._t_s

    @property
    def noise_multiplier(self) -> float:
        """Current value of the time-correlated shear-failure multiplier (dimensionless)."""
        return self._noise.m

    def breakdown(self) -> WrenchBreakdown:
        """Components of the last :meth:`wrench` call (all zero before the first call)."""
        if self._last is None:
            return WrenchBreakdown(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0,
                                   self._noise.m, 0.0, 0.0)
        return WrenchBreakdown(*self._last)

    # Long by choice: the cut's geometry and m(x) written in, -0.6 % of the plant step's instructions (callgrind)
    def wrench(self, tip_x_m: float, tip_y_m: float, tip_vx_m_s: float, tip_vy_m_s: float,
               bucket_angle_rad: float, surface_y_m: float, fill_frac: float,
               heap_m3: float, dt_s: float, contact: float = 1.0) -> tuple[float, float, float]:
        """Soil wrench on the bucket for one simulator step (the plant's hot path).

        Advances the time noise by ``dt_s`` (on its grid, `NOISE_GRID_S`), checks rock contacts
        (may dislodge a rock and record an event), and evaluates the cutting resistance.

        The geometry, the forces, the zones and the rocks are stated in the module docstring
        (`sim.soil.wrench`). The stages: the time noise, the rocks, the soil at the tip, the
        cut's geometry, its resistance, the common scale.

        Parameters
        ----------
        tip_x_m, tip_y_m : float
            Tool-point position, m.
        tip_vx_m_s, tip_vy_m_s : float
            Tool-point velocity, m/s.
        bucket_angle_rad : float
            φ, direction of the line bucket joint → tool point from +x, rad (CCW).
        surface_y_m : float
            Height of the uncut ground at the lip, m
            (``Terrain.surface_at_lip_y``).
        fill_frac : float
            Bucket fill, loose volume / heaped capacity (``BucketFill.fill_frac``).
        heap_m3 : float
            Loose volume heaped ahead of the lip, m³ (``BucketFill.heap_m3``).
        dt_s : float
            Time step since the previous call, s (advances the noise; 0 leaves it).
        contact : float
            κ ∈ [0, 1], the lip's contact with the face (`sim.terrain.lip_contact`, which
            also gives the heading ``surface_y_m`` is measured with); 1: a blade moving into
            the soil, as in a soil bin.

        Returns
        -------
        tuple of float
            (Fx_n, Fy_n, Mz_nm): force on the bucket, N, and moment about the tool point,
            N·m — the soil's terms are lumped at the tool point, so Mz is the rocks' alone.
        """
        noise = self._noise
        if dt_s > 0.0:
            noise.advance(dt_s)
            self._t_s += dt_s
        speed = math.hypot(tip_vx_m_s, tip_vy_m_s)
        if self._rock_x:
            rock_fx, rock_fy, rock_mz = self._rock_wrench(tip_x_m, tip_y_m, bucket_angle_rad,
                                                          speed, dt_s)
        else:
            rock_fx = rock_fy = rock_mz = 0.0

        d = surface_y_m - tip_y_m
        if d <= 0.0 or speed <= 0.0:
            # Above ground nothing but rocks; at standstill the regularised soil force is 0.
            self._last = (max(d, 0.0), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0,
                          noise.m, rock_fx, rock_fy, None, rock_mz)
            return (rock_fx, rock_fy, rock_mz)

        # --- soil constants at the tip: the main soil's, or the winning zone's
        zone_i = None
        soil = self._soil_consts
        if self._zones and self._zone_x_lo <= tip_x_m <= self._zone_x_hi:
            zone_i, soil = self._soil_at(tip_x_m, tip_y_m)
        # --- the cut's geometry: direction of travel û, clamped rake ρ, blade-side normal n̂
        # (this stage and m(x) below are written in, not calls: the plant calls this every
        # step in the ground)
        ux = tip_vx_m_s / speed
        uy = tip_vy_m_s / speed
        ex = math.cos(bucket_angle_rad)
        ey = math.sin(bucket_angle_rad)
        # cos ρ = (−e)·(−û) = e·û
        cos_rho = ex * ux + ey * uy
        if cos_rho > 1.0:
            cos_rho = 1.0
        elif cos_rho < -1.0:
            cos_rho = -1.0
        rho = math.acos(cos_rho)
        if rho < self._rake_min:
            rho = self._rake_min
        elif rho > self._rake_max:
            rho = self._rake_max
        # n̂ = û rotated +90° if that lies on the blade's side (n̂·(−e) ≥ 0), else −90°.
        if ex * uy - ey * ux >= 0.0:
            nx, ny = -uy, ux
        else:
            nx, ny = uy, -ux
        q, fee_f, h_fee, v_fee, side, edge, content = self._resistance(soil, d, rho, heap_m3,
                                                                       fill_frac)
        # --- m(x) at the tool point: linear interpolation, clamped (dimensionless)
        field = self._field
        f = (tip_x_m - self._field_x0) * self._field_inv_dx
        if f <= 0.0:
            m_x = field[0]
        elif f >= self._field_last:
            m_x = field[self._field_last]
        else:
            i = math.floor(f)  # int(f) for f > 0, a cheaper call
            m0 = field[i]
            m_x = m0 + (f - i) * (field[i + 1] - m0)

        scale = self._cal * m_x * noise.m * math.tanh(speed * self._inv_v0) * contact
        tang = scale * (h_fee + side + edge + content)
        norm = scale * v_fee
        fx = rock_fx - (tang * ux + norm * nx)
        fy = rock_fy - (tang * uy + norm * ny)
        self._last = (d, rho, q, fee_f, h_fee, v_fee, side, edge, content, scale, m_x,
                      noise.m, rock_fx, rock_fy, zone_i, rock_mz)
        return (fx, fy, rock_mz)

    def _rock_wrench(self, tip_x_m: float, tip_y_m: float, bucket_angle_rad: float,
                     speed: float, dt_s: float) -> tuple[float, float, float]:
        """The rocks' force (Fx, Fy), N, and moment Mz about the tool point, N·m, on the chord."""
        rock_fx = 0.0
        rock_fy = 0.0
        rock_mz = 0.0
        # rocks against the bucket's chord, tool point → bucket joint (length chord_m; 0: the
        # tool point alone): only those whose x lies within the largest radius of it
        r_max = self._rock_r_max
        chord = self._chord
        ex = math.cos(bucket_angle_rad)
        ey = math.sin(bucket_angle_rad)
        heel_x = tip_x_m - chord * ex
        x_lo, x_hi = (tip_x_m, heel_x) if tip_x_m <= heel_x else (heel_x, tip_x_m)
        j = bisect.bisect_left(self._rock_x, x_lo - r_max)
        j_end = bisect.bisect_right(self._rock_x, x_hi + r_max)
        while j < j_end:
            if self._alive[j]:
                # the chord's point nearest the rock's centre: tip − t e, t in [0, chord]
                t = (tip_x_m - self._rock_x[j]) * ex + (tip_y_m - self._rock_y[j]) * ey
                t = 0.0 if t < 0.0 else (chord if t > chord else t)
                ddx = tip_x_m - t * ex - self._rock_x[j]
                ddy = tip_y_m - t * ey - self._rock_y[j]
                dist = math.hypot(ddx, ddy)
                pen = self._rock_r[j] - dist
                if pen > 0.0:
                    f = self._stiffness * pen
                    held = self._held[j]
                    if held == 1.0 and f > self._rock_fb[j]:
                        held = 1.0 - speed * dt_s * self._inv_release
                        self._events.append(RockEvent(j, self.realization.rocks[j], f, self._t_s))
                    elif held < 1.0:
                        held -= speed * dt_s * self._inv_release
                    if held < 1.0:
                        if held <= 0.0:
                            self._alive[j] = False
                            held = 0.0
                        self._held[j] = held
                        fb = self._rock_fb[j]
                        f = held * (f if f < fb else fb)
                    if f > 0.0:
                        if dist > 0.0:
                            gx, gy = f * ddx / dist, f * ddy / dist
                        else:  # the chord through the centre: push straight up
                            gx, gy = 0.0, f
                        rock_fx += gx
                        rock_fy += gy
                        # its moment about the tool point: (−t e) × g
                        rock_mz -= t * (ex * gy - ey * gx)
            j += 1
        return (rock_fx, rock_fy, rock_mz)

    def _soil_at(self, tip_x_m: float, tip_y_m: float) -> tuple[int | None, _SoilConsts]:
        """The winning zone's index and soil constants at the tool point, else the main soil's."""
        for x_lo, x_hi, d_lo, d_hi, ground, inv_gdx, g_last, zi, consts in self._zones:
            if x_lo <= tip_x_m <= x_hi:
                f = (tip_x_m - x_lo) * inv_gdx
                if f <= 0.0:
                    y0 = ground[0]
                elif f >= g_last:
                    y0 = ground[g_last]
                else:
                    i = int(f)
                    y0 = ground[i] + (f - i) * (ground[i + 1] - ground[i])
                if d_lo <= y0 - tip_y_m <= d_hi:
                    return (zi, consts)
        return (None, self._soil_consts)

    def _resistance(self, soil: _SoilConsts, d: float, rho: float, heap_m3: float,
                    fill_frac: float) -> tuple[float, float, float, float, float, float, float]:
        """The unscaled soil terms of a cut d deep at rake ρ: (q, F, H, V, side, edge, content)."""
        gamma_g, coh, adh, tab, delta, tan_delta, k0 = soil
        # --- FEE from the table: F = w d S G(ρ, t), S = P + c + c_a, t = P / S
        if heap_m3 > 0.0:
            q = self._q_per_m3 * heap_m3
        else:
            q = 0.0
        gd = gamma_g * d
        p_term = gd + 2.0 * q
        s_term = p_term + coh + adh
        ft = p_term / s_term * self._inv_dmix
        fr = (rho - self._rake0) * self._inv_drake
        # int() of both, as math.floor: both are ≥ 0 (P ≥ 0 and S > 0; ρ ≥ rake_min, the
        # grid's first node), where the two agree, and floor is the cheaper call
        it = math.floor(ft)
        ir = math.floor(fr)
        if it > self._last_mix_cell:
            it = self._last_mix_cell
        if ir >= self._n_rake - 1:
            ir = self._n_rake - 2
        wt = ft - it
        wr = fr - ir
        k = it * self._n_rake + ir
        g00 = tab[k]
        g01 = tab[k + 1]
        g10 = tab[k + self._n_rake]
        g11 = tab[k + self._n_rake + 1]
        g_lo = g00 + wr * (g01 - g00)
        g_hi = g10 + wr * (g11 - g10)
        fee_f = self._width * d * s_term * (g_lo + wt * (g_hi - g_lo))
        # Reece 1964; McKyes 1985: H = F sin(ρ+δ), V = F cos(ρ+δ)
        h_fee = fee_f * math.sin(rho + delta)
        v_fee = fee_f * math.cos(rho + delta)
        # Balovnev: two side plates, area d·L each, shear K0 σ_v tan δ + c_a with the mean
        # vertical stress σ_v = γ g d / 2 + q
        side = self._side_len2 * d * (k0 * (0.5 * gd + q) * tan_delta + adh)
        # blunt edge: bearing pressure k (c + γ g d) on area w · min(d, t_edge)
        edge = self._edge_k * (coh + gd) * (d if d < self._edge_t else self._edge_t)
        # contents shoved by the incoming soil: μ m g, ramped in over content_ramp_depth_m
        ramp = d * self._content_inv_ramp
        if ramp > 1.0:
            ramp = 1.0
        if fill_frac > 0.0:
            content = self._content_k * fill_frac * ramp
        else:
            content = 0.0
        return (q, fee_f, h_fee, v_fee, side, edge, content)
