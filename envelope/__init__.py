"""The force envelope: the band of normal digging forces along the dig path, learned from
repeated runs (`band`), stored as versioned, checksummed JSON (`store`), queried every tick."""

from .band import (
    CHANNELS,
    DEFAULT_BINS,
    DEFAULT_QUANTILES,
    FORMAT_VERSION,
    INDEXES,
    Band,
    BandLookup,
    Comparison,
    Envelope,
    EnvelopeError,
    EnvelopeLearner,
    EnvelopeMeta,
    Run,
    band_along,
    compare,
    coverage,
    learn,
    mean_width,
    run_from_samples,
)
from .store import load, loads, save

__all__ = [
    "CHANNELS", "DEFAULT_BINS", "DEFAULT_QUANTILES", "FORMAT_VERSION", "INDEXES", "Band", "BandLookup",
    "Comparison", "Envelope", "EnvelopeError", "EnvelopeLearner", "EnvelopeMeta", "Run", "band_along", "compare",
    "coverage", "learn", "load", "loads", "mean_width", "run_from_samples", "save",
]
