"""The force envelope: per bin of path progress, the band of digging forces seen in normal digs.

Hemami, Seward & Quayle (1999, §6) observe that for a given bucket, trajectory and soil every
point of the dig path has a maximum and a minimum normal excavation force: above the band the
bucket is about to stick, below it the bucket moves without loading. They index the band by
sample number, which holds "to a certain degree" only, because the digging speed varies from
dig to dig. Here the index is the dig's path progress s ∈ [0, 1] (`controller.trajectory`:
s = ℓ / ℓ_total of the nominal plan), which a slower or faster dig passes through at the same
places; sample-indexed envelopes (Hemami's) are built by the same code for comparison, with
s = k / n_ref (k the sample number from the start of the dig, n_ref the learning runs' median
length in samples).

The value (`Envelope`): ``n_bins`` equal bins of s; per channel (`CHANNELS`) and bin the
minimum, maximum, chosen quantiles, mean, standard deviation (population, ddof = 0) and the
sample count, and the metadata of what it was learned from (`EnvelopeMeta`).

Learning (`EnvelopeLearner`, `learn`): the learner keeps every run's samples in the order the
runs came and computes the statistics from them, so one more run added to a learner gives
exactly (bit for bit) the envelope a batch of all runs gives.

Query (`Envelope.lookup`): the band at s, linear between bin centres (constant beyond the
first and last centre), from plain-float tuples prepared once: O(1) and no numpy in the tick.

Metrics (`coverage`, `mean_width`, `compare`): the fraction of a held-out run's samples inside
the band and the band's mean width along that run.

Persistence is in `envelope.store`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

#: Force channels of an envelope, N: the digging force P (seed 000 eq. 19–25: what the bucket
#: exerts on the soil), its components along the path tangent (``Pt``) and normal to it
#: (``Pn``; P_t = P cos γ, P_n = P sin γ), and the wrench components the soil applies to the
#: bucket (``Fx``, ``Fy``, machine frame).
CHANNELS = ("P", "Pt", "Pn", "Fx", "Fy")
#: Ways of indexing the band: by path progress (digloop's) or by sample number (Hemami's).
INDEXES = ("progress", "sample")
FORMAT_VERSION = 1
DEFAULT_BINS = 50
DEFAULT_QUANTILES = (0.05, 0.5, 0.95)


class EnvelopeError(ValueError):
    """An envelope, its inputs or its file is not valid; the message names the field."""


class Run(NamedTuple):
    """The samples of one dig that an envelope is learned from or measured against.

    Attributes
    ----------
    s : numpy.ndarray, shape (n,)
        Path progress of each sample, in [0, 1].
    k : numpy.ndarray, shape (n,)
        Sample number from the start of the dig (0, 1, …; for sample-indexed envelopes).
    forces : dict of str to numpy.ndarray, shape (n,)
        One array per channel of `CHANNELS`, N.
    """

    s: np.ndarray
    k: np.ndarray
    forces: dict[str, np.ndarray]


def run_from_samples(s: Sequence[float], forces: dict[str, Sequence[float]], k: Sequence[int] | None = None) -> Run:
    """A `Run` from per-sample sequences, validated (raises `EnvelopeError` naming the field).

    Parameters
    ----------
    s : sequence of float
        Path progress of each sample, in [0, 1].
    forces : dict of str to sequence of float
        A sequence per channel of `CHANNELS` (all of them), each as long as ``s``, N.
    k : sequence of int, optional
        Sample numbers; default 0, 1, 2, … in order.
    """
    s_arr = np.asarray(s, dtype=float)
    if s_arr.ndim != 1:
        raise EnvelopeError(f"s: expected a 1-d sequence, got shape {s_arr.shape}")
    if not np.all(np.isfinite(s_arr)) or s_arr.size and (s_arr.min() < 0.0 or s_arr.max() > 1.0):
        raise EnvelopeError("s: every progress value must be finite and in [0, 1]")
    k_arr = np.arange(s_arr.size, dtype=float) if k is None else np.asarray(k, dtype=float)
    if k_arr.shape != s_arr.shape or not np.all(np.isfinite(k_arr)) or (k_arr.size and k_arr.min() < 0):
        raise EnvelopeError(f"k: expected {s_arr.size} sample numbers ≥ 0")
    missing = [c for c in CHANNELS if c not in forces]
    if missing:
        raise EnvelopeError(f"forces: missing channel(s) {', '.join(missing)} (expected {', '.join(CHANNELS)})")
    extra = sorted(set(forces) - set(CHANNELS))
    if extra:
        raise EnvelopeError(f"forces: unknown channel(s) {', '.join(extra)} (expected {', '.join(CHANNELS)})")
    out = {}
    for c in CHANNELS:
        a = np.asarray(forces[c], dtype=float)
        if a.shape != s_arr.shape:
            raise EnvelopeError(f"forces.{c}: expected {s_arr.size} values, got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise EnvelopeError(f"forces.{c}: every force must be finite")
        out[c] = a
    return Run(s_arr, k_arr, out)


@dataclass(frozen=True, slots=True)
class EnvelopeMeta:
    """What an envelope was learned from.

    Parameters
    ----------
    machine : str
        The machine's name.
    plan : str
        A label of the dig plan (e.g. its length and depth), for people.
    soil : str
        The soil or scenario label.
    runs : tuple of int
        The seeds (or other identifiers) of the learning runs, in the order they were added.
    format_version : int
        The file format version the envelope follows (`FORMAT_VERSION`).
    """

    machine: str = ""
    plan: str = ""
    soil: str = ""
    runs: tuple[int, ...] = ()
    format_version: int = FORMAT_VERSION


class Band(NamedTuple):
    """The band at one progress value: lower and upper bound, N."""

    lo: float
    hi: float


@dataclass(frozen=True, slots=True)
class BandLookup:
    """The band of one channel between two of its statistics, ready for the tick.

    Built by `Envelope.lookup`; `at` is O(1) on plain floats (no numpy, no lists). Bins with no
    samples take the band of the nearest bin that has them.
    """

    n_bins: int
    lo: tuple[float, ...]
    hi: tuple[float, ...]
    _last: int = field(init=False, repr=False, compare=False, default=0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_last", self.n_bins - 1)

    def at(self, s: float) -> Band:
        """The band at progress ``s``: linear between bin centres (k + 0.5)/n, constant beyond
        the first and the last; NaN for a NaN ``s``."""
        if s != s:
            return Band(math.nan, math.nan)
        x = s * self.n_bins - 0.5
        if x <= 0.0:
            return Band(self.lo[0], self.hi[0])
        last = self._last
        if x >= last:
            return Band(self.lo[last], self.hi[last])
        i = int(x)
        t = x - i
        lo, hi = self.lo, self.hi
        return Band(lo[i] + t * (lo[i + 1] - lo[i]), hi[i] + t * (hi[i + 1] - hi[i]))


@dataclass(frozen=True)
class Envelope:
    """Per bin of progress and per channel: min, max, quantiles, mean, std and count.

    Parameters
    ----------
    n_bins : int
        Number of equal bins of s ∈ [0, 1].
    index : str
        ``"progress"`` or ``"sample"`` (`INDEXES`).
    n_ref : float
        For a sample-indexed envelope the number of samples that maps to s = 1 (the learning
        runs' median length); 1.0 for a progress-indexed one.
    quantiles : tuple of float
        The quantile levels kept, each in (0, 1), increasing.
    count : numpy.ndarray, shape (n_bins,)
        Samples per bin.
    stats : dict of str to dict of str to numpy.ndarray
        ``stats[channel][name]`` for name in ``min``, ``max``, ``mean``, ``std`` (each shape
        (n_bins,)) and ``q`` (shape (len(quantiles), n_bins)); NaN where a bin has no samples.
    meta : EnvelopeMeta
    """

    n_bins: int
    index: str
    n_ref: float
    quantiles: tuple[float, ...]
    count: np.ndarray
    stats: dict[str, dict[str, np.ndarray]]
    meta: EnvelopeMeta = EnvelopeMeta()

    def __post_init__(self) -> None:
        _check_shape(self.n_bins, self.index, self.n_ref, self.quantiles)
        if self.count.shape != (self.n_bins,):
            raise EnvelopeError(f"count: expected {self.n_bins} bins, got shape {self.count.shape}")
        for c in CHANNELS:
            if c not in self.stats:
                raise EnvelopeError(f"stats: missing channel {c}")
            for name in ("min", "max", "mean", "std"):
                if self.stats[c][name].shape != (self.n_bins,):
                    raise EnvelopeError(f"stats.{c}.{name}: expected {self.n_bins} bins")
            if self.stats[c]["q"].shape != (len(self.quantiles), self.n_bins):
                raise EnvelopeError(f"stats.{c}.q: expected shape ({len(self.quantiles)}, {self.n_bins})")

    def position(self, s: float, k: float) -> float:
        """The coordinate this envelope is indexed by: ``s`` for a progress-indexed one,
        k / n_ref (clipped to [0, 1]) for a sample-indexed one."""
        if self.index == "progress":
            return s
        x = k / self.n_ref
        return 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)

    def lookup(self, channel: str = "P", lo: str = "min", hi: str = "max", widen_bins: int = 0) -> BandLookup:
        """The band of ``channel`` between statistics ``lo`` and ``hi`` for the tick.

        Parameters
        ----------
        channel : str
            One of `CHANNELS`.
        lo, hi : str
            ``"min"``, ``"max"``, ``"mean"`` or ``"q<level>"`` (e.g. ``"q0.05"``, one of the
            envelope's quantiles).
        widen_bins : int
            Each bin's band spans those of the ``widen_bins`` bins either side (the lower edge
            their minimum, the upper their maximum): a tolerance on where along the path a
            force peak falls, which the extremes of a few runs place only roughly.
        """
        if isinstance(widen_bins, bool) or not isinstance(widen_bins, int) or widen_bins < 0:
            raise EnvelopeError(f"widen_bins: must be an integer ≥ 0, got {widen_bins!r}")
        a = np.asarray(_filled(self.statistic(channel, lo), self.count))
        b = np.asarray(_filled(self.statistic(channel, hi), self.count))
        if widen_bins:
            from scipy.ndimage import maximum_filter1d, minimum_filter1d  # ≈ 0.3 s to import: only here

            size = 2 * widen_bins + 1
            a = minimum_filter1d(a, size, mode="nearest")
            b = maximum_filter1d(b, size, mode="nearest")
        return BandLookup(self.n_bins, tuple(a.tolist()), tuple(b.tolist()))

    def statistic(self, channel: str, name: str) -> np.ndarray:
        """One statistic of one channel per bin (see `lookup` for the names)."""
        if channel not in CHANNELS:
            raise EnvelopeError(f"channel: expected one of {', '.join(CHANNELS)}, got {channel!r}")
        st = self.stats[channel]
        if name in ("min", "max", "mean", "std"):
            return st[name]
        if name.startswith("q"):
            try:
                level = float(name[1:])
            except ValueError:
                level = math.nan
            for j, ql in enumerate(self.quantiles):
                if ql == level:
                    return st["q"][j]
            raise EnvelopeError(f"{name}: the envelope keeps the quantiles {', '.join(f'q{q:g}' for q in self.quantiles)}")
        raise EnvelopeError(f"statistic: expected min, max, mean, std or q<level>, got {name!r}")


def _check_shape(n_bins: object, index: object, n_ref: object, quantiles: object) -> None:
    if isinstance(n_bins, bool) or not isinstance(n_bins, int) or not 1 <= n_bins <= 100_000:
        raise EnvelopeError(f"n_bins: must be an integer in 1…100000, got {n_bins!r}")
    if index not in INDEXES:
        raise EnvelopeError(f"index: must be one of {', '.join(INDEXES)}, got {index!r}")
    if isinstance(n_ref, bool) or not isinstance(n_ref, (int, float)) or not (math.isfinite(n_ref) and n_ref > 0):
        raise EnvelopeError(f"n_ref: must be a finite number > 0, got {n_ref!r}")
    q = tuple(quantiles)  # type: ignore[arg-type]
    if not all(isinstance(x, (int, float)) and not isinstance(x, bool) and 0.0 < x < 1.0 for x in q):
        raise EnvelopeError(f"quantiles: each must be in (0, 1), got {q!r}")
    if any(b <= a for a, b in zip(q, q[1:])):
        raise EnvelopeError(f"quantiles: must increase, got {q!r}")


def _filled(values: np.ndarray, count: np.ndarray) -> tuple[float, ...]:
    """``values`` as plain floats, bins without samples taking the nearest bin's value."""
    have = np.flatnonzero(count > 0)
    if have.size == 0:
        return tuple(math.nan for _ in range(values.size))
    # for each bin the bins with samples on either side; the nearer wins (the lower on a tie)
    idx = np.arange(values.size)
    right = np.minimum(np.searchsorted(have, idx), have.size - 1)
    left = np.maximum(right - 1, 0)
    nearest = np.where(np.abs(have[left] - idx) <= np.abs(have[right] - idx), have[left], have[right])
    return tuple(float(v) for v in values[nearest])


class EnvelopeLearner:
    """Learns an envelope from runs added one at a time; `envelope` after any number of `add`
    calls equals `learn` of the same runs in the same order, exactly.

    Parameters
    ----------
    n_bins : int
        Number of equal bins of s.
    index : str
        ``"progress"`` or ``"sample"``.
    quantiles : sequence of float
        Quantile levels to keep, in (0, 1), increasing.
    """

    def __init__(self, n_bins: int = DEFAULT_BINS, index: str = "progress", quantiles: Sequence[float] = DEFAULT_QUANTILES) -> None:
        _check_shape(n_bins, index, 1.0, quantiles)
        self.n_bins = n_bins
        self.index = index
        self.quantiles = tuple(float(q) for q in quantiles)
        self._runs: list[Run] = []
        self._ids: list[int] = []

    def add(self, run: Run, run_id: int | None = None) -> None:
        """Add one run (its samples, and an identifier such as its seed for the metadata)."""
        if not isinstance(run, Run):
            raise EnvelopeError(f"run: expected an envelope.Run, got {type(run).__name__}")
        self._runs.append(run)
        self._ids.append(len(self._ids) if run_id is None else int(run_id))

    @property
    def runs(self) -> int:
        """How many runs have been added."""
        return len(self._runs)

    def envelope(self, machine: str = "", plan: str = "", soil: str = "") -> Envelope:
        """The envelope of every run added so far (raises `EnvelopeError` without runs).

        Parameters
        ----------
        machine, plan, soil : str
            Labels for the metadata.
        """
        if not self._runs:
            raise EnvelopeError("runs: an envelope needs at least one run")
        n = self.n_bins
        if self.index == "progress":
            n_ref = 1.0
            pos = [r.s for r in self._runs]
        else:
            n_ref = float(np.median([r.k.size for r in self._runs]))
            n_ref = n_ref if n_ref > 0 else 1.0
            pos = [np.clip(r.k / n_ref, 0.0, 1.0) for r in self._runs]
        x = np.concatenate(pos)
        # bin k holds [k/n, (k+1)/n); s = 1 falls in the last bin
        b = np.minimum((x * n).astype(np.int64), n - 1)
        order = np.argsort(b, kind="stable")
        b_sorted = b[order]
        count = np.bincount(b, minlength=n)
        starts = np.searchsorted(b_sorted, np.arange(n))
        stats: dict[str, dict[str, np.ndarray]] = {}
        for c in CHANNELS:
            v = np.concatenate([r.forces[c] for r in self._runs])[order]
            lo = np.full(n, math.nan)
            hi = np.full(n, math.nan)
            mean = np.full(n, math.nan)
            std = np.full(n, math.nan)
            q = np.full((len(self.quantiles), n), math.nan)
            for k in np.flatnonzero(count):
                seg = v[starts[k]:starts[k] + count[k]]
                lo[k], hi[k] = seg.min(), seg.max()
                mean[k] = seg.mean()
                std[k] = seg.std()
                q[:, k] = np.quantile(seg, self.quantiles)
            stats[c] = {"min": lo, "max": hi, "mean": mean, "std": std, "q": q}
        meta = EnvelopeMeta(machine, plan, soil, tuple(self._ids))
        return Envelope(n, self.index, n_ref, self.quantiles, count.astype(np.int64), stats, meta)


def learn(
    runs: Iterable[Run],
    n_bins: int = DEFAULT_BINS,
    index: str = "progress",
    quantiles: Sequence[float] = DEFAULT_QUANTILES,
    run_ids: Sequence[int] | None = None,
    machine: str = "",
    plan: str = "",
    soil: str = "",
) -> Envelope:
    """The envelope of ``runs`` (batch learning; the same as adding them to a learner one by one).

    Parameters
    ----------
    runs : iterable of Run
    n_bins : int
        Number of equal bins of s.
    index : str
        ``"progress"`` or ``"sample"``.
    quantiles : sequence of float
        Quantile levels to keep.
    run_ids : sequence of int, optional
        Identifiers (seeds) of the runs, for the metadata; default 0, 1, ….
    machine, plan, soil : str
        Labels for the metadata.
    """
    learner = EnvelopeLearner(n_bins, index, quantiles)
    runs = list(runs)
    ids = list(range(len(runs))) if run_ids is None else list(run_ids)
    if len(ids) != len(runs):
        raise EnvelopeError(f"run_ids: expected {len(runs)} identifiers, got {len(ids)}")
    for r, i in zip(runs, ids):
        learner.add(r, i)
    return learner.envelope(machine, plan, soil)


def band_along(env: Envelope, run: Run, channel: str = "P", lo: str = "min", hi: str = "max") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lower edge, upper edge, value) at each sample of ``run``, vectorised: the band of
    `Envelope.lookup` interpolated as `BandLookup.at` does, at the run's progress (or sample
    number for a sample-indexed envelope).

    Parameters
    ----------
    env : Envelope
    run : Run
    channel : str
        One of `CHANNELS`.
    lo, hi : str
        The edges' statistics (`Envelope.lookup`).
    """
    look = env.lookup(channel, lo, hi)
    x = run.s if env.index == "progress" else np.clip(run.k / env.n_ref, 0.0, 1.0)
    centres = (np.arange(env.n_bins) + 0.5) / env.n_bins
    lo_v = np.interp(x, centres, np.asarray(look.lo))
    hi_v = np.interp(x, centres, np.asarray(look.hi))
    return lo_v, hi_v, run.forces[channel]


def coverage(env: Envelope, run: Run, channel: str = "P", lo: str = "min", hi: str = "max") -> float:
    """Fraction of ``run``'s samples whose ``channel`` lies inside the band [lo, hi].

    Parameters
    ----------
    env : Envelope
    run : Run
        A run the envelope was not learned from (held out).
    channel : str
        One of `CHANNELS`.
    lo, hi : str
        The band's statistics (see `Envelope.lookup`).
    """
    lo_v, hi_v, v = band_along(env, run, channel, lo, hi)
    if v.size == 0:
        return math.nan
    return float(np.mean((v >= lo_v) & (v <= hi_v)))


def mean_width(env: Envelope, run: Run, channel: str = "P", lo: str = "min", hi: str = "max") -> float:
    """Mean width hi − lo of the band along ``run``'s samples, N.

    Parameters
    ----------
    env : Envelope
    run : Run
    channel : str
        One of `CHANNELS`.
    lo, hi : str
        The band's statistics (see `Envelope.lookup`).
    """
    lo_v, hi_v, v = band_along(env, run, channel, lo, hi)
    return float(np.mean(hi_v - lo_v)) if v.size else math.nan


class Comparison(NamedTuple):
    """Coverage (fraction) and mean band width (N) of two envelopes on the same held-out runs."""

    coverage_a: float
    coverage_b: float
    width_a: float
    width_b: float


def compare(a: Envelope, b: Envelope, runs: Sequence[Run], channel: str = "P", lo: str = "min", hi: str = "max") -> Comparison:
    """Both envelopes' coverage and mean width over all samples of ``runs`` (pooled).

    Parameters
    ----------
    a, b : Envelope
    runs : sequence of Run
        Held-out runs.
    channel : str
        One of `CHANNELS`.
    lo, hi : str
        The band's statistics (see `Envelope.lookup`).
    """
    def pooled(env: Envelope) -> tuple[float, float]:
        parts = [band_along(env, r, channel, lo, hi) for r in runs]
        lo_v = np.concatenate([p[0] for p in parts])
        hi_v = np.concatenate([p[1] for p in parts])
        v = np.concatenate([p[2] for p in parts])
        if v.size == 0:
            return math.nan, math.nan
        return float(np.mean((v >= lo_v) & (v <= hi_v))), float(np.mean(hi_v - lo_v))

    ca, wa = pooled(a)
    cb, wb = pooled(b)
    return Comparison(ca, cb, wa, wb)


__all__ = [
    "CHANNELS", "DEFAULT_BINS", "DEFAULT_QUANTILES", "FORMAT_VERSION", "INDEXES", "Band", "BandLookup",
    "Comparison", "Envelope", "EnvelopeError", "EnvelopeLearner", "EnvelopeMeta", "Run", "band_along", "compare",
    "coverage", "learn", "mean_width", "run_from_samples",
]
