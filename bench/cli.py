"""Benchmark: the command line's wall time, as a user waits for it.

    python bench/cli.py [--repeat N]

* ``dig_wall_s``: ``digloop dig`` (one loam dig, the scenario's seed, nothing written), from
  starting the process to its exit (imports, the controller's set-up, the dig, the printout);
* ``main_job_wall_s``: the README's main job, ``digloop dig --learn 6 --runs 4 --out DIR
  --rrd DIR/digs.rrd`` (6 learning digs, 4 digs with the learned envelope, their run logs,
  ``summary.json`` and a Rerun recording), in a fresh temporary folder each time;
* ``dig_cold_wall_s``: the same dig with an empty design cache (``XDG_CACHE_HOME`` a fresh
  folder: `digloop.design_cache`), as the first dig after an install or a change of the
  machine pays it; ``dig_wall_s`` finds the design cached;
* ``baseline_python_numpy_wall_s``: ``python -c "import numpy"`` timed in the same run, and
  each figure's ratio to it (``*_per_baseline``), which travel between machines better than
  the seconds do.

Each command runs ``--repeat`` times (default 5) as a subprocess of this interpreter
(``python -m digloop``, ``--quiet``), interleaved so that a busy neighbour slows all of them
alike; the figure is the median. The commands run as on a user's machine, where Python keeps
the compiled bytecode of the project's modules (``__pycache__``) from the first run on: without
``PYTHONDONTWRITEBYTECODE`` (some containers set it, and then every run compiles the sources
again), after one untimed run of ``digloop dig`` that writes the caches. Target: ``dig_wall_s`` ≤ 2 s. The last line is one JSON
object of the figures.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

# this file's folder would shadow the packages when run as a script
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

REPEAT = 5
DIGLOOP = [sys.executable, "-m", "digloop"]
# the environment of the timed commands: this one's, without PYTHONDONTWRITEBYTECODE
USER_ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def wall_s(argv: list[str], env: dict[str, str] | None = None) -> float:
    """Seconds from starting ``argv`` to its exit (it must succeed; its output is discarded);
    ``env``: variables set for it on top of `USER_ENV`."""
    t = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env={**USER_ENV, **(env or {})})
    return time.perf_counter() - t


def main_job(folder: str) -> list[str]:
    """The README's main job, writing into ``folder``."""
    return [*DIGLOOP, "dig", "--learn", "6", "--runs", "4", "--out", folder, "--rrd", os.path.join(folder, "digs.rrd"),
            "--quiet"]


def measure(repeat: int) -> dict[str, float]:
    """The medians of ``repeat`` interleaved runs of each command, and their ratios."""
    times: dict[str, list[float]] = {k: [] for k in ("baseline_python_numpy_wall_s", "dig_wall_s", "dig_cold_wall_s",
                                                       "main_job_wall_s")}
    wall_s([*DIGLOOP, "dig", "--quiet"])  # writes the bytecode caches (and the design cache), untimed
    for _ in range(repeat):
        times["baseline_python_numpy_wall_s"].append(wall_s([sys.executable, "-c", "import numpy"]))
        times["dig_wall_s"].append(wall_s([*DIGLOOP, "dig", "--quiet"]))
        with tempfile.TemporaryDirectory() as cache:
            times["dig_cold_wall_s"].append(wall_s([*DIGLOOP, "dig", "--quiet"], {"XDG_CACHE_HOME": cache}))
        with tempfile.TemporaryDirectory() as d:
            times["main_job_wall_s"].append(wall_s(main_job(os.path.join(d, "runs"))))
    fig = {k: round(statistics.median(v), 3) for k, v in times.items()}
    base = fig["baseline_python_numpy_wall_s"]
    fig["dig_per_baseline"] = round(fig["dig_wall_s"] / base, 1)
    fig["dig_cold_per_baseline"] = round(fig["dig_cold_wall_s"] / base, 1)
    fig["main_job_per_baseline"] = round(fig["main_job_wall_s"] / base, 1)
    fig["repeat"] = repeat
    fig["cpu_count"] = os.cpu_count() or 1
    return fig


def main() -> None:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=REPEAT, help=f"runs of each command (default: {REPEAT})")
    args = ap.parse_args()
    fig = measure(max(1, args.repeat))
    print(f"median of {fig['repeat']} runs each, {fig['cpu_count']} CPUs")
    print(f"  python -c 'import numpy'      {fig['baseline_python_numpy_wall_s']:7.3f} s")
    print(f"  digloop dig (one loam dig)    {fig['dig_wall_s']:7.3f} s  ({fig['dig_per_baseline']:.1f} × baseline; target ≤ 2 s)")
    print(f"  … with no design cached       {fig['dig_cold_wall_s']:7.3f} s  ({fig['dig_cold_per_baseline']:.1f} × baseline)")
    print(f"  the README's main job         {fig['main_job_wall_s']:7.3f} s  ({fig['main_job_per_baseline']:.1f} × baseline)")
    print(json.dumps(fig))


if __name__ == "__main__":
    main()
