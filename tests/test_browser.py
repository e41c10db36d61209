"""The recording as a user sees it: the bundled Rerun web viewer in headless Chromium.

A short loam dig is saved with `viz.save_rrd`, served with ``rerun FILE --serve-web`` and shot
after the viewer had time to compile and draw (≈ 25 s under the software rasterizer,
/work/shared/reference/dependencies.md). The 2-D side view must hold the arm's yellow and the
plots the P estimate's blue: drawn pixels, not a blank view or the loading screen.

Skipped without Chromium (``/usr/bin/chromium``), playwright, Pillow or the ``rerun``
executable. Slow (≈ 35 s).
"""

from __future__ import annotations

import dataclasses
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = Path("/usr/bin/chromium")
RERUN = Path(sys.executable).with_name("rerun")
LAUNCH_ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist"]
VIEWPORT = {"width": 1600, "height": 1000}
WAIT_S = 25.0

ARM_RGB = (250, 200, 40)  # viz.log: the boom
P_EST_RGB = (40, 140, 255)  # viz.layout: the P estimate's series (and the estimated force arrow)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def shoot(rrd: Path, png: Path, wait_s: float = WAIT_S, time_frac: float | None = None) -> None:
    """Serve ``rrd`` with the bundled web viewer, open it in headless Chromium, wait ``wait_s``,
    and save a screenshot to ``png``. ``time_frac``: click the time bar at that fraction of its
    width first (to show the machine mid-run)."""
    from playwright.sync_api import sync_playwright

    web, grpc = _free_port(), _free_port()
    # the `rerun` script runs the viewer binary as its child: a session of their own, ended together
    server = subprocess.Popen([str(RERUN), str(rrd), "--serve-web", "--web-viewer-port", str(web), "--port", str(grpc)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        time.sleep(2.0)
        assert server.poll() is None, "rerun --serve-web exited"
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=str(CHROMIUM), args=LAUNCH_ARGS)
            try:
                page = browser.new_page(viewport=VIEWPORT)
                page.goto(f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy&renderer=webgl")
                time.sleep(wait_s)
                if time_frac is not None:
                    # the collapsed time panel's bar runs from ≈ 18 % to ≈ 87 % of the width, at the bottom
                    x = VIEWPORT["width"] * (0.185 + 0.685 * time_frac)
                    page.mouse.click(x, VIEWPORT["height"] - 14)
                    time.sleep(3.0)
                page.screenshot(path=str(png))
            finally:
                browser.close()
    finally:
        try:
            os.killpg(server.pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
        try:
            server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(server.pid, signal.SIGKILL)
            server.wait(timeout=30)


def _near(img: np.ndarray, rgb: tuple[int, int, int], tol: int = 40) -> np.ndarray:
    return (np.abs(img[..., :3].astype(int) - np.array(rgb)) <= tol).all(axis=-1)


@pytest.fixture(scope="module")
def shot(tmp_path_factory) -> np.ndarray:
    for what, ok in (("chromium", CHROMIUM.exists()), ("the rerun executable", RERUN.exists())):
        if not ok:
            pytest.skip(f"{what} is not installed")
    pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install playwright)")
    Image = pytest.importorskip("PIL.Image", reason="Pillow is needed to read the screenshot")

    import kinematics as K
    import viz
    from digloop.experiment import run_dig
    from digloop.runlog import RunLogRecorder
    from sim.scenario import load_scenario

    tmp = tmp_path_factory.mktemp("browser")
    sc = dataclasses.replace(load_scenario("loam"), duration_s=4.0)
    rec = RunLogRecorder()
    s = run_dig(sc, K.default_machine(), seed=1, on_tick=rec)
    table = rec.table({"scenario": s.scenario, "machine": s.machine, "machine_source": "default", "seed": s.seed})
    rrd = tmp / "dig.rrd"
    viz.save_rrd(rrd, [(table, {})], K.default_machine())
    png = tmp / "viewer.png"
    shoot(rrd, png)
    return np.asarray(Image.open(png).convert("RGB"))


def test_the_viewer_draws_the_side_view_and_the_plots(shot):
    h, w, _ = shot.shape
    body = shot[int(0.05 * h): int(0.95 * h)]  # without the top bar and the time panel
    left, right = body[:, : w // 2], body[:, w // 2:]
    arm = int(_near(left, ARM_RGB).sum())
    p_est = int(_near(right, P_EST_RGB).sum())
    assert arm > 300, f"the side view shows {arm} arm-coloured pixels: blank or still loading"
    assert p_est > 150, f"the plots show {p_est} P-estimate-coloured pixels: blank or still loading"
    # a drawn viewer has many colours; the loading screen has a handful
    colours = len(np.unique(body.reshape(-1, 3) // 16, axis=0))
    assert colours > 200, f"only {colours} colours: the loading screen?"
