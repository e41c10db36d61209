"""Saves killed for real (SIGKILL: no ``finally``, no handler runs) leave the previous file intact.

`tests/test_fuzz.py` interrupts `envelope.store.atomic_write` with exceptions at any byte; these
tests kill a separate writer process at the points of the write that matter — before any byte,
mid-file, after the last byte but before fsync, after fsync but before the rename — and a
``digloop dig`` campaign while it writes its run logs. What SIGKILL cannot clean up is the hidden
temporary beside the target (``.<name>.*.tmp``); no loader reads those (they do not end in the
target's suffix), and the next save goes through.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from envelope import store

# The writer: saves PAYLOAD over TARGET through atomic_write, reporting each stage on stdout and
# waiting for a line on stdin before going on, so that the parent kills it exactly there.
_WRITER = textwrap.dedent(
    """
    import os, sys
    from envelope.store import atomic_write

    target, payload = sys.argv[1], open(sys.argv[2], "rb").read()

    def stage(name):
        print(name, flush=True)
        sys.stdin.readline()

    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd):
        real_fsync(fd)
        stage("synced")

    def replace(a, b):
        real_replace(a, b)
        stage("replaced")

    os.fsync, os.replace = fsync, replace

    def write(f):
        stage("opened")
        half = len(payload) // 2
        f.write(payload[:half])
        f.flush()
        stage("half")
        f.write(payload[half:])
        f.flush()
        stage("written")

    atomic_write(target, write)
    print("done", flush=True)
    """
)

_STAGES = ("opened", "half", "written", "synced")


def _envelope_texts(tmp_path: Path) -> tuple[bytes, bytes]:
    """Two different valid envelope files (the old one on disk, the new one to be saved)."""
    import numpy as np

    import envelope as E

    rng = np.random.default_rng(7)
    s = np.linspace(0.0, 1.0, 200)
    runs = [E.run_from_samples(s, {c: rng.normal(5e4, 1e4, s.size) for c in E.CHANNELS}) for _ in range(5)]
    old = E.learn(runs, 20, run_ids=[1, 2, 3, 4, 5], machine="m", plan="p", soil="loam")
    new = E.learn(runs, 40, run_ids=[1, 2, 3, 4, 5], machine="m", plan="p", soil="loam")
    return store.dumps(old).encode(), store.dumps(new).encode()


def _kill_writer_at(tmp_path: Path, stage: str) -> tuple[Path, bytes, bytes]:
    """Put the old envelope at ``env.json``, start the writer saving the new one over it, let it
    run up to ``stage`` (one of `_STAGES` or ``"replaced"``) and SIGKILL it there; returns the
    target and the two texts."""
    old, new = _envelope_texts(tmp_path)
    target = tmp_path / "env.json"
    target.write_bytes(old)
    payload = tmp_path / "new.bin"
    payload.write_bytes(new)
    proc = subprocess.Popen([sys.executable, "-c", _WRITER, str(target), str(payload)],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        while (got := proc.stdout.readline().strip()) != stage:
            assert got in _STAGES, (got, proc.poll())
            proc.stdin.write("\n")
            proc.stdin.flush()
        proc.send_signal(signal.SIGKILL)
        assert proc.wait(timeout=30) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
    return target, old, new


@pytest.mark.parametrize("stage", _STAGES)
def test_a_writer_killed_mid_save_leaves_the_previous_file(tmp_path, stage):
    target, old, new = _kill_writer_at(tmp_path, stage)
    assert target.read_bytes() == old
    assert store.load(target).n_bins == 20
    left = sorted(p.name for p in tmp_path.iterdir() if p.name not in ("env.json", "new.bin"))
    assert len(left) == 1 and left[0].startswith(".env.json.") and left[0].endswith(".tmp"), left
    store.save(store.loads(new.decode()), target)  # the next save goes through beside the leftover
    assert store.load(target).n_bins == 40


def test_a_writer_killed_after_the_rename_leaves_the_new_file(tmp_path):
    """Killed once the rename is done (before the directory's fsync): the new file is whole."""
    target, _, new = _kill_writer_at(tmp_path, "replaced")
    assert target.read_bytes() == new
    assert sorted(p.name for p in tmp_path.iterdir()) == ["env.json", "new.bin"]


def test_a_campaign_killed_while_it_writes_keeps_every_finished_log(tmp_path):
    """``digloop dig --runs 4 --jobs 1`` killed with SIGKILL once its second run log exists:
    every ``run_*.parquet`` in the output reads whole (`runlog.read_run_log`), nothing
    else but hidden temporaries is there, and ``summary.json`` (written at the end) is absent
    rather than partial."""
    from runlog import read_run_log

    out = tmp_path / "runs"
    proc = subprocess.Popen([sys.executable, "-m", "digloop", "dig", "--runs", "4", "--jobs", "1", "--out", str(out),
                             "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and proc.poll() is None:
            if len(list(out.glob("run_*.parquet"))) >= 2:
                break
            time.sleep(0.05)
        assert proc.poll() is None, proc.stderr.read().decode()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    logs = sorted(out.glob("run_*.parquet"))
    assert len(logs) >= 2
    for log in logs:
        table, meta = read_run_log(log)
        assert table.num_rows > 0 and json.loads(json.dumps(meta))
    others = [p.name for p in out.iterdir() if p not in logs]
    assert all(n.startswith(".") and n.endswith(".tmp") for n in others), others
    assert not (out / "summary.json").exists()
    assert os.access(logs[0], os.R_OK)
