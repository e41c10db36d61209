"""The force envelope: learning gives the bands it must, incremental equals batch, progress
indexing is invariant to a dig's speed, the tick's lookup interpolates, and files round-trip
exactly and refuse to be anything but a valid, unedited envelope of this version."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import envelope as E
from envelope import store
from conftest import examples


def _profile(s: np.ndarray) -> np.ndarray:
    """A digging-force shape along the path, N: rising through the penetration, a drag
    plateau, falling in the curl."""
    return 60e3 * np.sin(np.pi * s) ** 2 + 20e3 * s


def _run(n: int, rng: np.random.Generator, noise_n: float = 3e3, scale: float = 1.0) -> E.Run:
    """A dig of ``n`` samples (its speed: more samples = slower) with seeded noise."""
    s = np.linspace(0.0, 1.0, n)
    p = scale * _profile(s) + rng.normal(0.0, noise_n, n)
    return E.run_from_samples(s, {"P": p, "Pt": 0.9 * p, "Pn": 0.3 * p, "Fx": -0.8 * p, "Fy": 0.5 * p})


def test_known_values_give_exactly_their_band():
    """Three runs whose values in each bin are known: min, max and count are exactly those of
    the values, bin by bin, and mean and std those of numpy to rounding (they are combined from
    the runs' summaries); each run's summary is its own values'."""
    n_bins = 4
    s = np.repeat((np.arange(n_bins) + 0.5) / n_bins, 2)  # two samples per bin per run
    values = [np.array([1.0, 2.0, 10.0, 11.0, 5.0, 5.0, -3.0, 0.0]) + k for k in range(3)]
    runs = [E.run_from_samples(s, {c: v for c in E.CHANNELS}) for v in values]
    env = E.learn(runs, n_bins=n_bins)
    per_bin = [np.concatenate([v[2 * b:2 * b + 2] for v in values]) for b in range(n_bins)]
    for c in E.CHANNELS:
        st_ = env.stats[c]
        assert st_["min"].tolist() == [x.min() for x in per_bin]
        assert st_["max"].tolist() == [x.max() for x in per_bin]
        assert st_["mean"] == pytest.approx([x.mean() for x in per_bin], rel=1e-12, abs=1e-12)
        assert st_["std"] == pytest.approx([x.std() for x in per_bin], rel=1e-12, abs=1e-12)
        for r, v in zip(env.runs, values):
            pairs = v.reshape(n_bins, 2)
            assert r.stats[c]["max"].tolist() == pairs.max(axis=1).tolist()
            assert r.stats[c]["mean"].tolist() == pairs.mean(axis=1).tolist()
            assert r.stats[c]["m2"] == pytest.approx(((pairs - pairs.mean(axis=1, keepdims=True)) ** 2).sum(axis=1))
    assert env.count.tolist() == [6, 6, 6, 6]
    assert env.meta.runs == (0, 1, 2) and env.index == "progress" and env.n_ref == 1.0


def test_bins_are_half_open_and_the_end_belongs_to_the_last():
    s = np.array([0.0, 0.2499, 0.25, 0.5, 0.75, 1.0])
    env = E.learn([E.run_from_samples(s, {c: np.arange(6.0) for c in E.CHANNELS})], n_bins=4)
    assert env.count.tolist() == [2, 1, 1, 2]
    assert env.stats["P"]["max"].tolist() == [1.0, 2.0, 3.0, 5.0]


@settings(max_examples=examples(25), deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n_runs=st.integers(2, 6))
def test_incremental_learning_equals_batch(seed, n_runs):
    """One more run added to a learner gives bit for bit the envelope of the batch."""
    rng = np.random.default_rng(seed)
    runs = [_run(int(rng.integers(50, 400)), rng) for _ in range(n_runs)]
    for index in E.INDEXES:
        learner = E.EnvelopeLearner(20, index)
        for i, r in enumerate(runs[:-1]):
            learner.add(r, 100 + i)
        before = learner.envelope()
        learner.add(runs[-1], 100 + n_runs - 1)
        inc = learner.envelope()
        batch = E.learn(runs, 20, index, run_ids=range(100, 100 + n_runs))
        assert store.dumps(inc) == store.dumps(batch)
        assert before.meta.runs == tuple(range(100, 100 + n_runs - 1)) and inc.meta.runs == batch.meta.runs


def test_progress_indexing_is_invariant_to_speed_and_sample_indexing_is_not():
    """Learned from digs of one speed, the progress band covers slower and faster digs of the
    same shape; Hemami's sample-indexed band, at least as wide, does not (the force at sample k
    belongs to a different place of the path)."""
    rng = np.random.default_rng(7)
    learned = [_run(500, rng) for _ in range(20)]
    held = [_run(n, rng) for n in (350, 650) for _ in range(3)]  # speed ×1.43 and ×0.77
    prog = E.learn(learned, 40, "progress")
    samp = E.learn(learned, 40, "sample")
    assert samp.n_ref == 500.0
    cmp = E.compare(prog, samp, held)
    assert cmp.coverage_a >= 0.95, cmp
    assert cmp.coverage_b <= 0.8, cmp
    same_speed = [_run(500, rng) for _ in range(3)]
    assert E.compare(prog, samp, same_speed).coverage_b >= 0.95  # at the learning speed they agree


def test_lookup_interpolates_between_bin_centres():
    n = 5
    s = np.repeat((np.arange(n) + 0.5) / n, 1)
    lo_v = np.array([1.0, 3.0, 2.0, 8.0, 4.0])
    runs = [E.run_from_samples(s, {c: lo_v for c in E.CHANNELS}), E.run_from_samples(s, {c: lo_v + 10.0 for c in E.CHANNELS})]
    look = E.learn(runs, n).lookup("P")
    for k in range(n):
        assert look.at((k + 0.5) / n) == (lo_v[k], lo_v[k] + 10.0)
    assert look.at(0.2) == pytest.approx((2.0, 12.0))  # halfway between the centres 0.1 and 0.3
    assert look.at(0.0) == (1.0, 11.0) and look.at(1.0) == (4.0, 14.0)  # constant beyond the ends
    assert all(math.isnan(x) for x in look.at(math.nan))
    assert isinstance(look.at(0.37), E.Band) and type(look.at(0.37).lo) is float


def test_lookup_of_edges_and_empty_bins():
    s = np.array([0.05, 0.95])  # 10 bins: only the first and the last hold samples
    env = E.learn([E.run_from_samples(s, {c: np.array([1.0, 9.0]) for c in E.CHANNELS})], 10)
    look = env.lookup("Fx", "min", "max")
    assert look.lo[:5] == (1.0,) * 5 and look.lo[5:] == (9.0,) * 5  # the nearest bin with samples
    # one run has no spread: its edges are its own highest and mean force
    assert env.lookup("P", "lower", "upper").hi == look.hi
    with pytest.raises(E.EnvelopeError, match="q0.5: an envelope keeps no sample quantiles"):
        env.lookup("P", "q0.5", "max")
    with pytest.raises(E.EnvelopeError, match="channel: expected one of"):
        env.lookup("Mz")
    with pytest.raises(E.EnvelopeError, match="statistic: expected"):
        env.lookup("P", "median")


def test_coverage_and_width():
    s = np.linspace(0, 1, 11)
    env = E.learn([E.run_from_samples(s, {c: np.zeros(11) for c in E.CHANNELS}),
                   E.run_from_samples(s, {c: np.full(11, 2.0) for c in E.CHANNELS})], 5)
    inside = E.run_from_samples(s, {c: np.full(11, 1.0) for c in E.CHANNELS})
    half = E.run_from_samples(s, {c: np.where(s < 0.45, 1.0, 3.0) for c in E.CHANNELS})
    assert E.coverage(env, inside) == 1.0 and E.mean_width(env, inside) == 2.0
    assert E.coverage(env, half) == pytest.approx(5 / 11)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"s": [0.0, 1.5]}, r"^s: every progress value must be finite and in \[0, 1\]"),
    ({"s": [[0.0]]}, r"^s: expected a 1-d sequence"),
    ({"forces": {"P": [1.0, 2.0]}}, r"^forces: missing channel\(s\) Pt, Pn, Fx, Fy"),
    ({"forces": {**{c: [1.0, 2.0] for c in E.CHANNELS}, "Mz": [0.0, 0.0]}}, r"^forces: unknown channel\(s\) Mz"),
    ({"forces": {**{c: [1.0, 2.0] for c in E.CHANNELS}, "Fy": [1.0]}}, r"^forces\.Fy: expected 2 values"),
    ({"forces": {**{c: [1.0, 2.0] for c in E.CHANNELS}, "P": [1.0, math.nan]}}, r"^forces\.P: every force must be finite"),
    ({"k": [0, -1]}, r"^k: expected 2 sample numbers"),
])
def test_bad_runs_name_the_field(kwargs, message):
    args = {"s": [0.0, 1.0], "forces": {c: [1.0, 2.0] for c in E.CHANNELS}, **kwargs}
    with pytest.raises(E.EnvelopeError, match=message):
        E.run_from_samples(**args)


def test_bad_learner_settings_name_the_field():
    with pytest.raises(E.EnvelopeError, match="^n_bins:"):
        E.EnvelopeLearner(0)
    with pytest.raises(E.EnvelopeError, match="^index:"):
        E.EnvelopeLearner(10, "time")
    with pytest.raises(E.EnvelopeError, match=r"^tolerance\.upper: must be a number in \(0, 1\)"):
        E.EnvelopeLearner(10, tolerance=E.Tolerance(upper=1.0))
    with pytest.raises(E.EnvelopeError, match="^tolerance.pool_bins: must be an integer"):
        E.EnvelopeLearner(10, tolerance=E.Tolerance(pool_bins=-1))
    with pytest.raises(E.EnvelopeError, match="^runs: an envelope needs at least one run"):
        E.EnvelopeLearner(10).envelope()
    with pytest.raises(E.EnvelopeError, match="^run: expected an envelope.Run"):
        E.EnvelopeLearner(10).add({"s": []})  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------ files


@pytest.fixture
def env() -> E.Envelope:
    rng = np.random.default_rng(3)
    s = np.linspace(0.0, 1.0, 30)  # 30 samples in 50 bins: some bins stay empty (null in the file)
    runs = [E.run_from_samples(s, {c: rng.normal(1e4, 2e3, 30) for c in E.CHANNELS}) for _ in range(4)]
    return E.learn(runs, 50, run_ids=[11, 12, 13, 14], machine="m", plan="p", soil="loam")


def _same(a: E.Envelope, b: E.Envelope) -> None:
    assert (a.n_bins, a.index, a.n_ref, a.tolerance, a.meta) == (b.n_bins, b.index, b.n_ref, b.tolerance, b.meta)
    assert np.array_equal(a.count, b.count)
    for c in E.CHANNELS:
        for k in ("min", "max", "mean", "std", "lower", "upper"):
            assert np.array_equal(a.statistic(c, k), b.statistic(c, k), equal_nan=True), (c, k)


def test_save_then_load_is_exact(env, tmp_path):
    path = tmp_path / "loam.envelope.json"
    E.save(env, path)
    back = E.load(path)
    _same(env, back)
    assert store.dumps(back) == path.read_text()
    assert (env.count == 0).any() and "null" in path.read_text()  # empty bins are written as null
    assert [p.name for p in tmp_path.iterdir()] == ["loam.envelope.json"]  # no temporary left


def test_a_truncated_file_is_a_clear_error(env, tmp_path):
    path = tmp_path / "e.json"
    E.save(env, path)
    text = path.read_text()
    path.write_text(text[: len(text) // 2])
    with pytest.raises(E.EnvelopeError, match=r"e\.json: line \d+, column \d+: not valid JSON"):
        E.load(path)


def test_an_edited_file_fails_its_checksum(env, tmp_path):
    path = tmp_path / "e.json"
    E.save(env, path)
    data = json.loads(path.read_text())
    data["runs"][0]["stats"]["P"]["max"][0] = (data["runs"][0]["stats"]["P"]["max"][0] or 0.0) * 2.0 + 1.0
    path.write_text(json.dumps(data))
    with pytest.raises(E.EnvelopeError, match=r"e\.json: sha256: checksum does not match"):
        E.load(path)


@pytest.mark.parametrize(("edit", "message"), [
    (lambda d: d.update(version=3), r"version: this digloop reads version 2, the file is version 3"),
    (lambda d: d.update(version=1), r"version: the file is version 1 \(no per-run summaries.*learn the envelope again"),
    (lambda d: d.update(format="something else"), r"format: expected 'digloop-envelope'"),
    (lambda d: d.pop("runs"), r"runs: missing"),
    (lambda d: d.update(extra=1), r"extra: unknown key"),
])
def test_wrong_version_format_or_keys_are_clear_errors(env, edit, message):
    data = json.loads(store.dumps(env))
    edit(data)
    with pytest.raises(E.EnvelopeError, match=message):
        E.loads(json.dumps(data), "f.json")


def _resigned(content: dict) -> str:
    content["sha256"] = store._digest(content)
    return json.dumps(content)


def test_a_consistent_but_invalid_file_is_refused(env):
    """With a valid checksum (a writer bug, not an edit) the content is still checked."""
    content = store.to_dict(env)
    content["runs"][1]["count"] = content["runs"][1]["count"][:-1]
    with pytest.raises(E.EnvelopeError, match=r"f\.json: runs\[1\]\.count: expected shape \(50,\)"):
        E.loads(_resigned(content), "f.json")
    content = store.to_dict(env)
    content["runs"][0]["stats"]["P"]["min"][0] = None if env.runs[0].count[0] else 1.0
    with pytest.raises(E.EnvelopeError, match=r"runs\[0\]\.stats\.P\.min: null exactly where the run has no samples"):
        E.loads(_resigned(content), "f.json")
    content = store.to_dict(env)
    content["runs"][0]["stats"]["Fy"]["m2"][3] = -1.0
    with pytest.raises(E.EnvelopeError, match=r"runs\[0\]\.stats\.Fy\.m2: expected numbers ≥ 0"):
        E.loads(_resigned(content), "f.json")
    content = store.to_dict(env)
    content["meta"]["runs"] = content["meta"]["runs"][:-1]
    with pytest.raises(E.EnvelopeError, match=r"runs: expected a list of 3 runs \(one per meta.runs\)"):
        E.loads(_resigned(content), "f.json")
    content = store.to_dict(env)
    content["tolerance"]["confidence"] = 2.0
    with pytest.raises(E.EnvelopeError, match=r"f\.json: tolerance\.confidence: must be a number in \(0, 1\)"):
        E.loads(_resigned(content), "f.json")


def test_nan_in_json_and_unreadable_files(tmp_path):
    with pytest.raises(E.EnvelopeError, match="NaN is not a number JSON allows"):
        E.loads('{"format": NaN}', "f.json")
    with pytest.raises(E.EnvelopeError, match="cannot read"):
        E.load(tmp_path / "missing.json")
    (tmp_path / "bin.json").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(E.EnvelopeError, match="not a text"):
        E.load(tmp_path / "bin.json")
    with pytest.raises(E.EnvelopeError, match="expected a JSON object"):
        E.loads("[1, 2]", "f.json")


@pytest.mark.parametrize("fail_at", ["write", "fsync", "replace"])
def test_an_interrupted_save_leaves_the_previous_file(env, tmp_path, monkeypatch, fail_at):
    path = tmp_path / "e.json"
    E.save(env, path)
    good = path.read_text()
    other = E.learn([E.run_from_samples([0.0, 1.0], {c: [1.0, 2.0] for c in E.CHANNELS})], 5)

    class Interrupted(Exception):
        pass

    def boom(*a, **k):
        raise Interrupted(fail_at)

    if fail_at == "write":
        real_fdopen = os.fdopen

        class HalfWriter:  # writes half of the text into the temporary, then the writer dies
            def __init__(self, f):
                self.f = f

            def __enter__(self):
                return self

            def __exit__(self, *exc):
                self.f.close()

            def write(self, text):
                self.f.write(text[: len(text) // 2])
                self.f.flush()
                boom()

        monkeypatch.setattr(store.os, "fdopen", lambda fd, *a, **k: HalfWriter(real_fdopen(fd, *a, **k)))
    elif fail_at == "fsync":
        monkeypatch.setattr(store.os, "fsync", boom)
    else:
        monkeypatch.setattr(store.os, "replace", boom)
    with pytest.raises(Interrupted):
        E.save(other, path)
    assert path.read_text() == good
    assert sorted(p.name for p in tmp_path.iterdir()) == ["e.json"]  # the temporary is gone
    _same(E.load(path), env)


def test_the_envelope_is_pure(monkeypatch):
    """envelope/ imports nothing of the controller, the simulator or the tools (docs/architecture.md)."""
    from test_imports import GRAPH

    bad = sorted(f"{n} imports {d}" for n, deps in GRAPH.items() if n.startswith("envelope") for d in deps
                 if not d.startswith("envelope"))
    assert not bad, bad
    assert any(n.startswith("envelope") for n in GRAPH)


def test_sample_indexed_position_clips_and_scales():
    rng = np.random.default_rng(1)
    env = E.learn([_run(200, rng), _run(300, rng)], 10, "sample")
    assert env.n_ref == 250.0
    assert env.position(0.3, 125.0) == 0.5 and env.position(0.3, 400.0) == 1.0
    assert E.learn([_run(200, rng)], 10).position(0.3, 125.0) == 0.3
    assert env.stats["P"]["mean"].shape == (10,) and env.count.sum() == 500


# ------------------------------------------------------------------------- the edges' meaning


_BLOCK = 10  # bins per learning: the edge is read at its middle, whose window stays inside it


def _learnings(rng: np.random.Generator, n_runs: int, reps: int, rho: float = 0.0) -> np.ndarray:
    """``reps`` independent learnings of ``n_runs`` runs side by side along the bins, each
    `_BLOCK` bins of N(0, 1) values, AR(1) along the bins with ``rho``."""
    e = rng.normal(size=(n_runs, reps, _BLOCK))
    x = np.empty_like(e)
    x[..., 0] = e[..., 0]
    for k in range(1, _BLOCK):
        x[..., k] = rho * x[..., k - 1] + math.sqrt(1.0 - rho * rho) * e[..., k]
    return x.reshape(n_runs, reps * _BLOCK)


@pytest.mark.parametrize("n_runs", [2, 3, 6, 20])
def test_tolerance_bounds_hit_their_confidence_on_a_known_distribution(n_runs):
    """Values N(0, 1), independent across runs and bins: the upper edge lies above the p = 0.99
    quantile z_p, and the lower below −z_p, in a fraction γ = 0.9 of 6000 independent
    learnings (±0.016 is 4 standard errors of the binomial fraction)."""
    from scipy.special import ndtri

    tol = E.Tolerance(upper=0.99, lower=0.99, confidence=0.9, pool_bins=2)
    z = float(ndtri(0.99))
    x = _learnings(np.random.default_rng(20 + n_runs), n_runs, 6000)
    mid = slice(_BLOCK // 2, None, _BLOCK)
    assert np.mean(E.tolerance_bound(x, tol, upper=True)[mid] >= z) == pytest.approx(0.9, abs=0.016)
    assert np.mean(E.tolerance_bound(x, tol, upper=False)[mid] <= -z) == pytest.approx(0.9, abs=0.016)


def test_correlated_neighbours_lose_degrees_of_freedom():
    """Neighbouring bins correlated (AR(1), ρ = 0.8, as a run's soil field makes them): the
    pooled spread counts fewer degrees of freedom, and the coverage stays near γ where pooling
    as if independent (ρ taken as 0) falls short."""
    from scipy.special import ndtri

    tol = E.Tolerance(upper=0.99, lower=0.99, confidence=0.9, pool_bins=2)
    z = float(ndtri(0.99))
    x = _learnings(np.random.default_rng(5), 3, 6000, rho=0.8)
    mid = slice(_BLOCK // 2, None, _BLOCK)
    hit = np.mean(E.tolerance_bound(x, tol)[mid] >= z)
    naive = np.mean(E.tolerance_bound(x, tol, rho=0.0)[mid] >= z)
    assert hit == pytest.approx(0.9, abs=0.025)
    assert naive < hit - 0.02, (naive, hit)


def test_more_runs_narrow_the_edges_towards_the_quantile():
    """The upper edge of a known N(10, 2²) falls towards μ + z_p σ = 14.65 as runs are added,
    always above the runs' mean, and an edge of 50 runs is within 10 % of it."""
    rng = np.random.default_rng(9)
    x = rng.normal(10.0, 2.0, size=(50, 40))
    edges = [float(np.median(E.tolerance_bound(x[:n], E.DEFAULT_TOLERANCE))) for n in (3, 6, 20, 50)]
    assert edges == sorted(edges, reverse=True)
    assert edges[-1] == pytest.approx(10.0 + 2.326 * 2.0, rel=0.1)


def test_a_learner_from_an_envelope_goes_on_as_the_batch(env, tmp_path):
    """Started from a saved envelope of 4 runs and given 3 more, the learner's envelope is the
    batch's of all 7, bit for bit (the file holds each run's summary exactly)."""
    rng = np.random.default_rng(4)
    s = np.linspace(0.0, 1.0, 30)
    first = [E.run_from_samples(s, {c: rng.normal(1e4, 2e3, 30) for c in E.CHANNELS}) for _ in range(4)]
    more = [_run(int(n), rng) for n in (80, 120, 60)]
    start = E.learn(first, 50, run_ids=[1, 2, 3, 4], machine="m", plan="p", soil="loam")
    E.save(start, tmp_path / "e.json")
    learner = E.EnvelopeLearner.from_envelope(E.load(tmp_path / "e.json"))
    for i, r in enumerate(more):
        learner.add(r, 5 + i)
    assert learner.runs == 7
    refined = learner.envelope("m", "p", "loam")
    batch = E.learn(first + more, 50, run_ids=range(1, 8), machine="m", plan="p", soil="loam")
    assert store.dumps(refined) == store.dumps(batch)
    with pytest.raises(E.EnvelopeError, match="^index: only a progress-indexed envelope can learn on"):
        E.EnvelopeLearner.from_envelope(E.learn(more, 10, "sample"))
