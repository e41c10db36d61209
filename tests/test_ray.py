"""Campaigns on Ray (`digloop.ray_engine`): a local cluster on this machine gives the process
pool's campaign, and a worker that dies is retried with its run neither lost nor duplicated.

Skipped where Ray is not installed (an optional extra: ``pip install ".[ray]"``; CI installs it).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pyarrow as pa
import pytest

ray = pytest.importorskip("ray")

import kinematics as K  # noqa: E402
from runlog import log as runlog  # noqa: E402
from digloop.campaign import log_name, run_campaign  # noqa: E402
from digloop.ray_engine import CHAOS_ENV  # noqa: E402
from sim.scenario import load_scenario  # noqa: E402

SEEDS = (3, 4, 5)


def _same_logs(a_dir, b_dir, seeds):
    for seed in seeds:
        a, _ = runlog.read_run_log(a_dir / log_name(seed))
        b, _ = runlog.read_run_log(b_dir / log_name(seed))
        assert a.column_names == b.column_names
        for name in a.column_names:  # NaN-aware: NaN marks values a tick does not have
            x, y = a.column(name), b.column(name)
            if pa.types.is_floating(x.type):
                assert np.array_equal(x.to_numpy(), y.to_numpy(), equal_nan=True), (seed, name)
            else:
                assert x.to_pylist() == y.to_pylist(), (seed, name)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A local Ray cluster (2 CPUs) started for this module's tests and shut down after them (a
    campaign connects to it rather than starting its own); its path: the fault-injection
    hook's marker file (`digloop.ray_engine.CHAOS_ENV`). The cluster's processes inherit the
    hook's variable from this process's environment as it is at `ray.init`; the variable is
    removed again right after, and the marker file exists, so the hook is disarmed until a
    test deletes the file."""
    marker = tmp_path_factory.mktemp("ray") / "killed"
    marker.touch()
    with pytest.MonkeyPatch.context() as env:
        env.setenv(CHAOS_ENV, str(marker))
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield marker
    ray.shutdown()


@pytest.fixture(scope="module")
def short():
    sc = dataclasses.replace(load_scenario("loam"), duration_s=4.0)
    return sc, K.default_machine()


def test_ray_gives_the_process_pools_campaign(cluster, short, tmp_path):
    sc, m = short
    pool = run_campaign(sc, m, SEEDS, out_dir=tmp_path / "pool", jobs=2)
    on_ray = run_campaign(sc, m, SEEDS, out_dir=tmp_path / "ray", jobs=2, engine="ray")
    assert [s.seed for s in on_ray] == list(SEEDS)
    assert ray.is_initialized()  # the test's cluster, not one of the campaign's own

    def figures(s):  # timing apart; NaN (a figure a run did not produce) as null
        return runlog.strict_json(dataclasses.replace(s, tick_median_us=0.0, tick_p99_us=0.0).as_dict())

    assert [figures(s) for s in on_ray] == [figures(s) for s in pool]
    assert (tmp_path / "pool" / "summary.json").read_bytes() == (tmp_path / "ray" / "summary.json").read_bytes()
    _same_logs(tmp_path / "pool", tmp_path / "ray", SEEDS)


def test_the_cli_runs_a_campaign_on_ray_and_refuses_bad_options(cluster, tmp_path, capsys):
    from digloop.cli import main

    assert main(["dig", "--runs", "2", "--engine", "ray", "--jobs", "2", "--out", str(tmp_path / "c"), "--quiet"]) == 0
    assert (tmp_path / "c" / "summary.json").is_file() and (tmp_path / "c" / log_name(2)).is_file()
    capsys.readouterr()
    for argv, words in ((["dig", "--address", "auto"], "--address: a Ray cluster's address needs --engine ray"),
                        (["dig", "--engine", "ray", "--spawn"], "--spawn: the live viewer follows this process"),
                        (["dig", "--engine", "slurm"], "invalid choice")):
        with pytest.raises(SystemExit) as e:
            code = main(argv)
            raise SystemExit(code)
        assert e.value.code == 2
        err = capsys.readouterr().err.strip()
        assert words in err and "\n" not in err


def test_a_worker_that_dies_is_retried_and_its_run_kept_once(cluster, short, tmp_path):
    """The fault-injection hook, armed by deleting its marker file, kills the first task's
    worker process (``os._exit``, after creating the file again); Ray runs the task again:
    every seed comes back once, with the summary the process pool gives."""
    sc, m = short
    cluster.unlink()
    ticks = []
    got = run_campaign(sc, m, SEEDS[:2], out_dir=tmp_path / "ray", jobs=2, engine="ray", progress=ticks.append)
    assert cluster.exists()  # a worker did die
    assert [s.seed for s in got] == list(SEEDS[:2]) and ticks == [1, 1]
    pool = run_campaign(sc, m, SEEDS[:2], out_dir=tmp_path / "pool", jobs=1)
    assert (tmp_path / "pool" / "summary.json").read_bytes() == (tmp_path / "ray" / "summary.json").read_bytes()
