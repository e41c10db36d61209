"""1-D terrain height profile and bucket fill for the plant simulator.

The ground is a height profile h(x) on a uniform grid (≈ 2.5 cm cells,
``docs/sources.md``). Each node stands for one cell of width ``cell_m``
centred on it, so the bank volume of a strip is ``w Σ h_i · cell_m`` (rectangle rule) and a
cut removes exactly what it lowers. Between nodes :meth:`Terrain.surface_y` interpolates
linearly.

A :class:`Terrain` is the mutable state of one run: it owns the node heights and lowers them
in place (``copy()`` for an independent one); they are kept as a list of floats, not an
array, since the plant step reads and writes single nodes, where a list's index costs a
fraction of ``ndarray.item`` and of an array's scalar assignment (callgrind). :class:`BucketFill` tracks what the bucket holds
and the spoil heaped ahead of its lip.

Conventions (``docs/architecture.md``): SI units, x forward (towards the bucket), y up.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["DEFAULT_CELL_M", "LIP_REACH_CELLS", "LIP_SEPARATION_SPEED_M_S", "LIP_TURN_TRAVEL_M", "lip_contact",
           "lip_heading", "Terrain", "BucketFill"]

#: Default height-profile cell, m (reference: "≈ 2.5 cm cells").
DEFAULT_CELL_M = 0.025

#: How far the lip looks along the ground on the side it heads to, cells. The cut lowers the
#: node within half a cell of the tip; 1.5 cells always reach the next node, which it has not.
LIP_REACH_CELLS = 1.5

#: Tip travel in x over which the lip turns from one side to the other, m (`lip_heading`).
#: Far above the tip's motion in a contact oscillation at the plant step (a 70 kN swing on a
#: tool point of ≈ 2 t at 250 Hz moves it ≈ 15 µm), and short beside a cell, so a bucket
#: that backs off a face leaves it within 5 mm.
LIP_TURN_TRAVEL_M = 0.005


#: Below this speed a lip backing out of a face still rubs it, m/s (`lip_contact`): the same
#: order as the soil's speed regularisation (1 cm/s, `sim.soil.SoilParams`), a tenth of it, so
#: that a bucket backing out at a few mm/s is all but free of the face.
LIP_SEPARATION_SPEED_M_S = 0.001


def lip_heading(heading: float, dx_m: float, travel_m: float = LIP_TURN_TRAVEL_M) -> float:
    """The side the lip faces after the tip moved ``dx_m`` in x: a play operator.

    ``heading`` ∈ [0, 1] (0: towards −x, 1: towards +x) moves by dx / ``travel_m`` and is
    clamped: a tip that keeps going one way faces that way; one that turns faces the other
    way after ``travel_m`` of travel, whatever its speed. It depends on the path only (rate
    independent) — no velocity threshold to dither about, so a tip oscillating in place by
    δ ≪ ``travel_m`` moves it by δ / ``travel_m`` and the contact cannot switch faces at the
    plant step (`Terrain.surface_at_lip_y`).
    """
    h = heading + dx_m / travel_m
    if h <= 0.0:
        return 0.0
    if h >= 1.0:
        return 1.0
    return h


def lip_contact(heading: float, vx_m_s: float, vy_m_s: float) -> tuple[float, float]:
    """Which face the lip bears on as it moves at (vx, vy), and how much: (facing, contact κ).

    Soil resists a blade moving into it, not one moving away from it (it cannot pull a blade
    back, its adhesion aside). ``heading`` (`lip_heading`) weighs the two faces, h the one on
    the +x side and 1 − h the one on the −x side; each bears on the blade by its weight times
    the share of the motion that does not leave it. That share is 1 − a, with a = max(0, vx) /
    (|v| + v_c) leaving the −x face and max(0, −vx) / (|v| + v_c) the +x one:
    w₊ = h (1 − a₊), w₋ = (1 − h)(1 − a₋). The contact κ = w₊ + w₋ ∈ [0, 1] scales the soil's
    force (`sim.soil.SoilModel.wrench`), and ``facing`` = w₊ / κ is the heading
    `Terrain.surface_at_lip_y` measures the depth with. A blade moving towards the face the
    heading names, or straight up or down, meets it as before (κ = 1, facing = heading); one
    backing straight out of it meets it less the faster it goes (κ = v_c / (|v| + v_c): 0.2 at
    4 mm/s), at an angle in proportion to the motion that still presses on it.

    v_c = `LIP_SEPARATION_SPEED_M_S` makes κ continuous in v through rest: a lip creeping back by
    less than that still rubs the face it was cutting (the face's elastic rebound), so a bucket
    stalled against a face or a rock, whose tip dithers about rest, meets the soil's damping
    alike both ways, as before, and no force switches on and off with the sign of a velocity
    at the plant step (`docs/simulator.md`, "Soil contact").
    """
    speed = math.hypot(vx_m_s, vy_m_s)
    inv = 1.0 / (speed + LIP_SEPARATION_SPEED_M_S)
    w_plus = heading * (1.0 + vx_m_s * inv if vx_m_s < 0.0 else 1.0)
    w_minus = (1.0 - heading) * (1.0 - vx_m_s * inv if vx_m_s > 0.0 else 1.0)
    contact = w_plus + w_minus
    return w_plus / contact, contact


def _require(ok: bool, field: str, what: str, value: object) -> None:
    """Raise ValueError naming ``field`` unless ``ok``."""
    if not ok:
        raise ValueError(f"{field} {what}, got {value!r}")


def _finite(field: str, value: float) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{field} must be a number, got {value!r}") from None
    _require(math.isfinite(x), field, "must be finite", value)
    return x


class Terrain:
    """Height profile h(x) on a uniform grid over [x_min_m, x_max_m].

    The grid has ``n = round((x_max − x_min) / cell)`` cells (at least one); the actual
    spacing ``cell_m`` is adjusted so that the nodes land exactly on both ends. Use the named
    constructors :meth:`flat` and :meth:`from_points`.

    Parameters
    ----------
    x_min_m : float
        First node, m.
    cell_m : float
        Node spacing, m, > 0.
    heights_m : numpy.ndarray, shape (n + 1,)
        Heights at the nodes, m (copied).
    """

    __slots__ = ("_x_min", "_dx", "_inv_dx", "_h", "_last")

    def __init__(self, x_min_m: float, cell_m: float, heights_m: np.ndarray) -> None:
        x_min = _finite("x_min_m", x_min_m)
        dx = _finite("cell_m", cell_m)
        _require(dx > 0.0, "cell_m", "must be > 0", cell_m)
        h = np.array(heights_m, dtype=float)
        _require(h.ndim == 1 and h.size >= 2, "heights_m",
                 "must be a 1-D array of at least 2 nodes", h.shape)
        _require(bool(np.all(np.isfinite(h))), "heights_m", "must all be finite",
                 "non-finite values")
        self._x_min = x_min
        self._dx = dx
        self._inv_dx = 1.0 / dx
        self._h: list[float] = h.tolist()
        self._last = h.size - 1

    # --- constructors -----------------------------------------------------------------------

    @staticmethod
    def _grid(x_min_m: float, x_max_m: float, cell_m: float) -> tuple[float, float, int]:
        x_min = _finite("x_min_m", x_min_m)
        x_max = _finite("x_max_m", x_max_m)
        cell = _finite("cell_m", cell_m)
        _require(cell > 0.0, "cell_m", "must be > 0", cell_m)
        _require(x_max > x_min, "x_max_m", f"must be > x_min_m = {x_min!r}", x_max_m)
        n = max(1, round((x_max - x_min) / cell))
        return x_min, (x_max - x_min) / n, n

    @classmethod
    def flat(cls, height_m: float, x_min_m: float, x_max_m: float,
             cell_m: float = DEFAULT_CELL_M) -> Terrain:
        """Level ground at ``height_m`` over [x_min_m, x_max_m].

        Parameters
        ----------
        height_m : float
            Ground height y, m.
        x_min_m, x_max_m : float
            Extent, m, x_max_m > x_min_m.
        cell_m : float, optional
            Requested cell width, m, > 0.

        Returns
        -------
        Terrain

        Raises
        ------
        ValueError
            Naming the bad argument.
        """
        y = _finite("height_m", height_m)
        x_min, dx, n = cls._grid(x_min_m, x_max_m, cell_m)
        return cls(x_min, dx, np.full(n + 1, y))

    @classmethod
    def from_points(cls, xs: Sequence[float], ys: Sequence[float],
                    cell_m: float = DEFAULT_CELL_M) -> Terrain:
        """Piecewise-linear ground through the points, over [xs[0], xs[-1]].

        Parameters
        ----------
        xs : sequence of float
            Abscissae, m, at least two, strictly increasing.
        ys : sequence of float
            Heights, m, same length as ``xs``.
        cell_m : float, optional
            Requested cell width, m, > 0.

        Returns
        -------
        Terrain

        Raises
        ------
        ValueError
            Naming the bad argument (lengths, ordering, non-finite values).
        """
        try:
            x = np.asarray(xs, dtype=float)
            y = np.asarray(ys, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"xs and ys must be sequences of numbers, got {xs!r}, {ys!r}") \
                from None
        _require(x.ndim == 1 and x.size >= 2, "xs", "must hold at least 2 points", list(x))
        _require(y.shape == x.shape, "ys", f"must have the length of xs ({x.size})", list(y))
        _require(bool(np.all(np.isfinite(x))), "xs", "must all be finite", list(x))
        _require(bool(np.all(np.isfinite(y))), "ys", "must all be finite", list(y))
        bad = np.nonzero(np.diff(x) <= 0.0)[0]
        _require(bad.size == 0, "xs", "must increase strictly",
                 f"{x[bad[0] + 1]!r} after {x[bad[0]]!r}" if bad.size else None)
        x_min, dx, n = cls._grid(float(x[0]), float(x[-1]), cell_m)
        nodes = x_min + dx * np.arange(n + 1)
        nodes[-1] = x[-1]
        return cls(x_min, dx, np.interp(nodes, x, y))

    def copy(self) -> Terrain:
        """An independent terrain with the same current profile."""
        return Terrain(self._x_min, self._dx, self._h)

    # --- queries ----------------------------------------------------------------------------

    @property
    def x_min_m(self) -> float:
        """First node, m."""
        return self._x_min

    @property
    def x_max_m(self) -> float:
        """Last node, m."""
        return self._x_min + self._last * self._dx

    @property
    def cell_m(self) -> float:
        """Node spacing (cell width), m."""
        return self._dx

    @property
    def xs_m(self) -> np.ndarray:
        """Node abscissae, m, shape (n + 1,) (a new array)."""
        return self._x_min + self._dx * np.arange(self._last + 1)

    @property
    def heights_m(self) -> np.ndarray:
        """Node heights, m, shape (n + 1,) (a new array; the terrain's own heights are private)."""
        return np.array(self._h)

    def heights_tuple(self) -> tuple[float, ...]:
        """Node heights, m, as a tuple (one copy of the terrain's own; `heights_m` makes three
        on the way to a tuple)."""
        return tuple(self._h)

    def area_m2(self) -> float:
        """Σ h_i · cell_m, m² — the profile's area above y = 0 in the rectangle rule that
        :meth:`cut` uses (times a width it is a bank volume)."""
        return float(np.array(self._h).sum()) * self._dx

    def surface_y(self, x_m: float) -> float:
        """Ground height at ``x_m``, m: linear between nodes, end values outside.

        Scalar fast path (no arrays created).
        """
        h = self._h
        f = (x_m - self._x_min) * self._inv_dx
        if f <= 0.0:
            return h[0]
        if f >= self._last:
            return h[self._last]
        i = math.floor(f)  # int(f) for f > 0, and a cheaper call
        h0 = h[i]
        return h0 + (f - i) * (h[i + 1] - h0)

    def surface_max_y(self, x_lo_m: float, x_hi_m: float) -> float:
        """Highest ground over [x_lo_m, x_hi_m], m: the maximum of the linear profile there.

        Continuous in both ends (the ends' interpolated heights and the nodes strictly
        between them); ends outside the grid read the end values. Scalar fast path.
        """
        h = self._h
        last = self._last
        # `surface_y` at both ends, written in (the plant step calls this once or twice)
        f_lo = (x_lo_m - self._x_min) * self._inv_dx
        f_hi = (x_hi_m - self._x_min) * self._inv_dx
        i = math.floor(f_lo)
        if f_lo <= 0.0:
            y = h[0]
        elif f_lo >= last:
            y = h[last]
        else:
            h0 = h[i]
            y = h0 + (f_lo - i) * (h[i + 1] - h0)
        if f_hi <= 0.0:
            y_hi = h[0]
        elif f_hi >= last:
            y_hi = h[last]
        else:
            j = math.floor(f_hi)
            h0 = h[j]
            y_hi = h0 + (f_hi - j) * (h[j + 1] - h0)
        if y_hi > y:
            y = y_hi
        # the nodes strictly between the ends
        i += 1
        i_end = math.ceil(f_hi)
        if i < 0:
            i = 0
        if i_end > last + 1:
            i_end = last + 1
        while i < i_end:
            v = h[i]
            if v > y:
                y = v
            i += 1
        return y

    def surface_at_lip_y(self, x_m: float, heading: float) -> float:
        """Height of the ground the lip is cutting into, m — the depth reference for the soil.

        After :meth:`cut` the node nearest the tip is already lowered to the tip path, so
        :meth:`surface_y` at the tip reads (part of) the cut floor and the depth would
        saw-tooth over every cell. The lip instead meets the highest ground within
        `LIP_REACH_CELLS` cells on the side it is heading to: S₋ = max over [x − r, x] (the
        face when the bucket is dragged towards −x), S₊ = max over [x, x + r]. The side is
        ``heading`` ∈ [0, 1] (0: towards −x, 1: towards +x), and in between the two are
        blended linearly: S = S₋ + heading (S₊ − S₋).

        ``heading`` is a state of the contact, not the sign of the velocity (see
        `lip_heading`): a surface switched by the sign of vx lets a tip whose x-velocity
        crosses zero — the curl, where the motion is mostly vertical and the soil's normal
        force pushes the tip sideways — alternate between the face and the floor from one
        plant step to the next, a 0 ↔ full-force limit cycle. With ``heading`` a function of
        the path, S is continuous in the tip position and the contact state.

        Parameters
        ----------
        x_m : float
            Tip x, m.
        heading : float
            Which side the lip faces, in [0, 1] (`lip_heading`).

        Returns
        -------
        float
            Ground height, m.
        """
        r = LIP_REACH_CELLS * self._dx
        if heading <= 0.0:
            return self.surface_max_y(x_m - r, x_m)
        if heading >= 1.0:
            return self.surface_max_y(x_m, x_m + r)
        s_lo = self.surface_max_y(x_m - r, x_m)
        return s_lo + heading * (self.surface_max_y(x_m, x_m + r) - s_lo)

    # --- mutation ---------------------------------------------------------------------------

    def cut(self, x0_m: float, x1_m: float, y_path_m: float, width_m: float) -> float:
        """Lower the ground to the tip path between two tip positions; return the bank volume.

        The tip moved from ``x0_m`` to ``x1_m`` (either direction) at height ``y_path_m``
        (pass the lower of the two tip heights). Every node whose cell
        [x_i − cell/2, x_i + cell/2) overlaps [min(x0, x1), max(x0, x1)] is cut:
        swept = w Σ max(0, h_i − y_path) · cell, then h_i = min(h_i, y_path). A tip at rest
        (x0 = x1) cuts its own cell, so a plunge is not lost. Consecutive steps share at most
        one node, which the first of them has already lowered, so nothing is counted twice;
        a horizontal pass over length L at depth D removes w · D · (L + one cell at most).
        Positions outside the grid are clamped to it.

        Parameters
        ----------
        x0_m, x1_m : float
            Tip x at the start and end of the step, m.
        y_path_m : float
            Height of the tip path, m.
        width_m : float
            Cutting width w, m, > 0.

        Returns
        -------
        float
            Bank volume swept, m³ (≥ 0).

        Raises
        ------
        ValueError
            If an argument is not finite or ``width_m`` ≤ 0.
        """
        if not (math.isfinite(x0_m) and math.isfinite(x1_m) and math.isfinite(y_path_m)):
            raise ValueError(f"x0_m, x1_m and y_path_m must be finite, got "
                             f"{x0_m!r}, {x1_m!r}, {y_path_m!r}")
        if not width_m > 0.0:
            raise ValueError(f"width_m must be > 0, got {width_m!r}")
        lo, hi = (x0_m, x1_m) if x0_m <= x1_m else (x1_m, x0_m)
        # node i's cell overlaps [lo, hi] ⇔ x_i + dx/2 > lo and x_i − dx/2 ≤ hi
        i0 = math.floor((lo - self._x_min) * self._inv_dx + 0.5)
        i1 = math.floor((hi - self._x_min) * self._inv_dx + 0.5)
        last = self._last
        i0 = 0 if i0 < 0 else (last if i0 > last else i0)
        i1 = 0 if i1 < 0 else (last if i1 > last else i1)
        h = self._h
        swept = 0.0
        for i in range(i0, i1 + 1):
            hi_ = h[i]
            if hi_ > y_path_m:
                swept += hi_ - y_path_m
                h[i] = y_path_m
        return width_m * swept * self._dx

    def deposit(self, x_lo_m: float, x_hi_m: float, bank_m3: float, width_m: float) -> float:
        """Raise the ground evenly over [x_lo_m, x_hi_m] by a bank volume; return the rise.

        The nodes whose cells overlap the span (the rule of :meth:`cut`; positions outside the
        grid clamped to it, so at least one node) are raised by
        bank / (w · n_nodes · cell_m): in the rectangle rule the profile gains exactly
        ``bank_m3 / width_m`` of area, so what a later :meth:`cut` takes from it is the bank
        volume deposited — the terrain is a ledger of bank volume (material that fell loose
        is counted as the bank volume it was; see docs/simulator.md on the site's ground).

        Parameters
        ----------
        x_lo_m, x_hi_m : float
            The span, m, x_lo_m ≤ x_hi_m.
        bank_m3 : float
            Bank volume, m³, ≥ 0.
        width_m : float
            Width of the strip it lands on, m, > 0 (the bucket's).

        Returns
        -------
        float
            The rise of each node, m.

        Raises
        ------
        ValueError
            If an argument is not finite, the span is reversed, ``bank_m3`` < 0 or
            ``width_m`` ≤ 0.
        """
        if not (math.isfinite(x_lo_m) and math.isfinite(x_hi_m) and x_lo_m <= x_hi_m):
            raise ValueError(f"x_lo_m, x_hi_m must be finite with x_lo_m <= x_hi_m, got {x_lo_m!r}, {x_hi_m!r}")
        if not (math.isfinite(bank_m3) and bank_m3 >= 0.0):
            raise ValueError(f"bank_m3 must be finite and >= 0, got {bank_m3!r}")
        if not (math.isfinite(width_m) and width_m > 0.0):
            raise ValueError(f"width_m must be finite and > 0, got {width_m!r}")
        last = self._last
        i0 = min(max(math.floor((x_lo_m - self._x_min) * self._inv_dx + 0.5), 0), last)
        i1 = min(max(math.floor((x_hi_m - self._x_min) * self._inv_dx + 0.5), 0), last)
        rise = bank_m3 / (width_m * (i1 - i0 + 1) * self._dx)
        h = self._h
        for i in range(i0, i1 + 1):
            h[i] += rise
        return rise

    def raise_to(self, heights_m: np.ndarray) -> float:
        """Raise the profile to at least ``heights_m`` node by node (h = max(h, heights));
        return the area added, m² (rectangle rule, as :meth:`area_m2`).

        Parameters
        ----------
        heights_m : numpy.ndarray, shape (n + 1,)
            Heights, m, finite.

        Returns
        -------
        float

        Raises
        ------
        ValueError
            If the shape is not the profile's or a height is not finite.
        """
        h = np.asarray(heights_m, dtype=float)
        cur = np.array(self._h)
        _require(h.shape == cur.shape, "heights_m", f"must have the shape {cur.shape}", h.shape)
        _require(bool(np.all(np.isfinite(h))), "heights_m", "must all be finite", "non-finite values")
        new = np.maximum(cur, h)
        added = float((new - cur).sum()) * self._dx
        self._h = new.tolist()
        return added


class BucketFill:
    """What the bucket holds, and the spoil heaped ahead of its lip (mutable, one run).

    Bank material entering the bucket swells (loose = bank × swell) and fills it up to its
    heaped capacity; what does not fit heaps ahead of the lip (``heap_m3``, loose), where it
    adds surcharge to the cutting resistance until it is spilled.

    Parameters
    ----------
    capacity_m3 : float
        Heaped capacity (SAE J296 / ISO 7451), m³ of loose material, > 0.
    swell : float
        Loose / bank volume, ≥ 1.
    density_kg_m3 : float
        Bank density, kg/m³, > 0 (payload = bank density × bank volume inside).

    Attributes
    ----------
    heap_m3 : float
        Loose volume heaped ahead of the lip, m³.
    fill_frac : float
        Loose volume / heaped capacity, in [0, 1].
    payload_kg : float
        Mass in the bucket, kg: bank density × bank volume inside (the heap excluded).

    The three are read-only (change them through `add`, `spill_heap`, `dump`); they are
    plain attributes, kept up to date by those, rather than properties, as the plant reads
    them every step and a property's call costs several times an attribute's read
    (callgrind).
    """

    __slots__ = ("_capacity", "_swell", "_density", "_loose", "heap_m3", "fill_frac", "payload_kg")

    def __init__(self, capacity_m3: float, swell: float, density_kg_m3: float) -> None:
        cap = _finite("capacity_m3", capacity_m3)
        sw = _finite("swell", swell)
        rho = _finite("density_kg_m3", density_kg_m3)
        _require(cap > 0.0, "capacity_m3", "must be > 0", capacity_m3)
        _require(sw >= 1.0, "swell", "must be >= 1 (loose/bank volume)", swell)
        _require(rho > 0.0, "density_kg_m3", "must be > 0", density_kg_m3)
        self._capacity = cap
        self._swell = sw
        self._density = rho
        self._loose = 0.0
        self.heap_m3 = 0.0
        self.fill_frac = 0.0
        self.payload_kg = 0.0

    def _contents_changed(self) -> None:
        """The derived attributes, after ``_loose`` changed."""
        self.fill_frac = self._loose / self._capacity
        self.payload_kg = self._density * self._loose / self._swell

    @classmethod
    def for_soil(cls, capacity_m3: float, soil) -> BucketFill:
        """An empty bucket for a soil with ``swell`` and ``density_kg_m3`` (a ``SoilClass``)."""
        return cls(capacity_m3, soil.swell, soil.density_kg_m3)

    @property
    def capacity_m3(self) -> float:
        """Heaped capacity, m³ (loose)."""
        return self._capacity

    @property
    def swell(self) -> float:
        """Loose / bank volume."""
        return self._swell

    @property
    def density_kg_m3(self) -> float:
        """Bank density, kg/m³."""
        return self._density

    @property
    def loose_m3(self) -> float:
        """Loose volume in the bucket, m³ (≤ capacity)."""
        return self._loose

    @property
    def bank_m3(self) -> float:
        """Bank volume in the bucket, m³: loose / swell."""
        return self._loose / self._swell

    def add(self, bank_volume_m3: float) -> float:
        """Take in bank material swept by the cut.

        Parameters
        ----------
        bank_volume_m3 : float
            Bank volume, m³, ≥ 0 (e.g. the return of :meth:`Terrain.cut`).

        Returns
        -------
        float
            Loose volume that overflowed to the heap this call, m³.

        Raises
        ------
        ValueError
            If ``bank_volume_m3`` is negative or not finite.
        """
        if not (bank_volume_m3 >= 0.0 and math.isfinite(bank_volume_m3)):
            raise ValueError(f"bank_volume_m3 must be finite and >= 0, got {bank_volume_m3!r}")
        loose = bank_volume_m3 * self._swell
        room = self._capacity - self._loose
        if loose <= room:
            self._loose += loose
            overflow = 0.0
        else:
            self._loose = self._capacity
            overflow = loose - room
            self.heap_m3 += overflow
        # `_contents_changed` written in (this runs every step the bucket cuts)
        self.fill_frac = self._loose / self._capacity
        self.payload_kg = self._density * self._loose / self._swell
        return overflow

    def spill_heap(self) -> float:
        """Drop the heap (the bucket left the cut); return its bank volume, m³."""
        bank = self.heap_m3 / self._swell
        self.heap_m3 = 0.0
        return bank

    def dump(self) -> float:
        """Empty the bucket (and drop any heap); return the bank volume dumped, m³.

        The heap's volume is not included (see :meth:`spill_heap` to account for it first).
        """
        bank = self._loose / self._swell
        self._loose = 0.0
        self.heap_m3 = 0.0
        self._contents_changed()
        return bank
