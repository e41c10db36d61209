"""Benchmark: whether a change kept the closed loop's behaviour, bit for bit, at revisions.

    python bench/behaviour_hash.py [REV ...]      (no revision: this checkout)

Eight closed-loop digs — loam seed 1, faults seed 3 and loam_mismatch seed 5 on the fixed plan;
boulder seeds 4 and 5, clay_lens seed 1, loam seed 7 and low_ground seed 2 with the envelope
logic on an envelope learned from 20 loam digs (seeds 100–119) — each hashed tick by tick
(SHA-256 over every `controller.loop.TickInfo` field but the latencies, every field of the
plant's `SimMachine.ground_truth`, and the dig's summary without its wall times). A restructuring that leaves the
behaviour alone gives the same hashes; any change to a float anywhere in the loop changes
them. Each revision runs in a temporary worktree of this repository.

The last line is one JSON object: ``hashes`` per revision (per dig, 16 hex digits) and
``identical`` (all revisions agree).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import os
import re
import struct
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# this folder holds a bench named controller.py: the packages come from the path given
if sys.path and Path(sys.path[0]).resolve() == Path(__file__).resolve().parent:
    sys.path.pop(0)
FIXED = (("loam", 1), ("faults", 3), ("loam_mismatch", 5))
WITH_ENVELOPE = (("boulder", 4), ("boulder", 5), ("clay_lens", 1), ("loam", 7), ("low_ground", 2))
SKIPPED_FIELDS = ("tick_median_us", "tick_p99_us")  # the summary's wall times


def _feed(h, obj) -> None:
    """``obj`` into the hash ``h``: floats by their bits, containers element by element."""
    import numpy as np

    if isinstance(obj, float):
        h.update(struct.pack("<d", obj))
    elif isinstance(obj, (bool, int, str)) or obj is None:
        h.update(repr(obj).encode())
    elif isinstance(obj, np.ndarray):
        h.update(np.ascontiguousarray(obj, dtype=float).tobytes())
    elif isinstance(obj, (tuple, list)):
        h.update(b"(")
        for x in obj:
            _feed(h, x)
        h.update(b")")
    else:
        h.update(repr(obj).encode())


def _dig_hash(name: str, seed: int, envelope=None) -> str:
    from digloop.experiment import run_dig

    h = hashlib.sha256()

    def on_tick(info, plant):
        for key, value in info._asdict().items():
            if "latency" not in key:
                _feed(h, value)
        truth = plant.ground_truth()
        _feed(h, tuple(getattr(truth, f.name) for f in dataclasses.fields(truth)))

    summary = run_dig(name, seed=seed, on_tick=on_tick, envelope=envelope).as_dict()
    h.update(json.dumps({k: v for k, v in summary.items() if k not in SKIPPED_FIELDS}, sort_keys=True,
                        default=str).encode())
    return h.hexdigest()[:16]


def hashes() -> dict[str, str]:
    """The eight digs' hashes, in this process (the packages it imports)."""
    from digloop.envelopes import learn_from_digs

    out = {f"{n}{s}": _dig_hash(n, s) for n, s in FIXED}
    env = learn_from_digs("loam", runs=20, seed=100)
    out.update({f"{n}{s}+env": _dig_hash(n, s, env) for n, s in WITH_ENVELOPE})
    return out


def at_revision(rev: str, scratch: Path) -> dict[str, str]:
    """The hashes at ``rev``, computed in a temporary worktree."""
    tree = scratch / re.sub(r"\W", "_", rev)
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "-q", "--detach", str(tree), rev], check=True)
    try:
        env = {**os.environ, "PYTHONPATH": str(tree)}
        run = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--here"], cwd=tree, env=env,
                             capture_output=True, text=True, check=True)
        return json.loads(run.stdout.strip().splitlines()[-1])
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], check=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("revs", nargs="*", help="git revisions (none: this checkout)")
    ap.add_argument("--here", action="store_true", help=argparse.SUPPRESS)  # inside a worktree
    args = ap.parse_args()
    if args.here:
        print(json.dumps(hashes()))
        return
    if not args.revs:
        found = {"checkout": hashes()}
    else:
        with tempfile.TemporaryDirectory() as scratch:
            found = {rev: at_revision(rev, Path(scratch)) for rev in args.revs}
    for rev, h in found.items():
        print(f"{rev}: " + ", ".join(f"{k} {v}" for k, v in h.items()), flush=True)
    print(json.dumps({"hashes": found, "identical": len({json.dumps(h, sort_keys=True) for h in found.values()}) == 1}))


if __name__ == "__main__":
    main()
