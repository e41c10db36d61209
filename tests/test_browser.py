"""The recording as a user sees it: the bundled Rerun web viewer in headless Chromium.

A short loam dig is saved with `viz.save_rrd`, opened in the web viewer that ``rerun
--serve-web`` serves (the recording itself over HTTP from the test, `_serve_folder`) and shot
once the viewer has drawn it. Not ``rerun FILE --serve-web``: with a file to serve the
executable keeps one core busy the whole time (24.8 CPU-s in 25 s with no browser connected,
measured on rerun 0.41.0), which doubled this test's CPU and slowed the tests beside it; without
one it idles. The viewer's WASM bundle (43 MB) starts slowly under the software rasterizer
(20–25 s on one host, 1–3 min on a slower one with the other core busy), so the test waits for
the thing itself: it polls screenshots until the 2-D side view holds the
arm's yellow and the plots the P estimate's blue (drawn pixels, not a blank view or the loading
screen), with a generous deadline (`DEADLINE_S`), and asserts on the last shot.

Skipped without Chromium (``/usr/bin/chromium``), playwright, Pillow or the ``rerun``
executable. Slow: the viewer draws after 35 s to 3 min of a software-rendered page, by load.
"""

from __future__ import annotations

import dataclasses
import functools
import io
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.parse
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Callable

import numpy as np
import pytest

CHROMIUM = Path("/usr/bin/chromium")
RERUN = Path(sys.executable).with_name("rerun")
LAUNCH_ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist"]
VIEWPORT = {"width": 1600, "height": 1000}
DEADLINE_S = 240.0  # for the viewer to draw (a loaded 2-core machine: ≈ 40 s); the poll ends as soon as it has
POLL_S = 2.0  # between two screenshots while waiting (each shot and its analysis take CPU the other tests need)

ARM_RGB = (250, 200, 40)  # viz.log: the boom
P_EST_RGB = (40, 140, 255)  # viz.layout: the P estimate's series (and the estimated force arrow)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _until(ready: Callable[[], object], deadline: float, what: str):
    """Call ``ready`` until it returns something truthy (returned) or ``deadline`` (monotonic
    seconds) passes (AssertionError naming ``what``)."""
    while True:
        got = ready()
        if got:
            return got
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: not within the deadline")
        time.sleep(POLL_S)


class _CorsHandler(SimpleHTTPRequestHandler):
    """Static files, readable from another origin (the viewer's page is on rerun's port)."""

    def end_headers(self) -> None:
        self.send_header("Access-Control-Allow-Origin", "*")
        super().end_headers()

    def log_message(self, *args) -> None:
        pass


def _serve_folder(folder: Path) -> ThreadingHTTPServer:
    """An HTTP server of ``folder`` on a free local port, in a daemon thread (``shutdown()`` it)."""
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(_CorsHandler, directory=str(folder)))
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    return httpd


def _listening(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def _near(img: np.ndarray, rgb: tuple[int, int, int], tol: int = 40) -> np.ndarray:
    return (np.abs(img[..., :3].astype(int) - np.array(rgb)) <= tol).all(axis=-1)


def drawn(img: np.ndarray) -> dict[str, int]:
    """What a shot shows: arm-coloured pixels in the side view (left half), P-estimate-coloured
    pixels in the plots (right half), and distinct colours (a drawn viewer has many; the loading
    screen a handful), all without the top bar and the time panel."""
    h, w, _ = img.shape
    body = img[int(0.05 * h): int(0.95 * h)]
    left, right = body[:, : w // 2], body[:, w // 2:]
    return {
        "arm": int(_near(left, ARM_RGB).sum()),
        "p_est": int(_near(right, P_EST_RGB).sum()),
        "colours": _colours(body),
    }


def _colours(img: np.ndarray) -> int:
    """Distinct colours at 4 bits a channel: each pixel packed into one 12-bit number and counted
    (``np.unique(..., axis=0)`` on the rows gives the same and took 5 s a 1600×1000 shot)."""
    q = img[..., :3].astype(np.int32) // 16
    return int(np.count_nonzero(np.bincount((q[..., 0] * 256 + q[..., 1] * 16 + q[..., 2]).ravel(), minlength=4096)))


def is_drawn(img: np.ndarray) -> bool:
    d = drawn(img)
    return d["arm"] > 300 and d["p_est"] > 150 and d["colours"] > 200


def _grab(page) -> np.ndarray:
    from PIL import Image

    # playwright's own 30 s limit on one screenshot is not the test's: a loaded machine's
    # software-rendered page can take longer to capture (seen: over 30 s with both cores busy)
    return np.asarray(Image.open(io.BytesIO(page.screenshot(timeout=DEADLINE_S * 1000.0))).convert("RGB"))


def shoot(rrd: Path, png: Path, deadline_s: float = DEADLINE_S, time_frac: float | None = None) -> None:
    """Serve ``rrd`` with the bundled web viewer, open it in headless Chromium, wait until the
    viewer has drawn it (at most ``deadline_s``), and save a screenshot to ``png`` (the last one
    taken if it never drew). ``time_frac``: then click the time bar at that fraction of its width
    (to show the machine mid-run) and shoot once the view has changed."""
    from playwright.sync_api import sync_playwright

    deadline = time.monotonic() + deadline_s
    web, grpc = _free_port(), _free_port()
    files = _serve_folder(rrd.parent)
    url = f"http://127.0.0.1:{files.server_address[1]}/{urllib.parse.quote(rrd.name)}"
    # the `rerun` script runs the viewer binary as its child: a session of their own, ended together
    # (--port: its gRPC server, unused here, on a free port rather than the default one)
    server = subprocess.Popen([str(RERUN), "--serve-web", "--web-viewer-port", str(web), "--port", str(grpc)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        _until(lambda: server.poll() is not None or _listening(web), deadline, "rerun --serve-web")
        assert server.poll() is None, "rerun --serve-web exited"
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=str(CHROMIUM), args=LAUNCH_ARGS)
            try:
                page = browser.new_page(viewport=VIEWPORT)
                page.goto(f"http://127.0.0.1:{web}/?url={urllib.parse.quote(url, safe='')}&renderer=webgl")
                last = [_grab(page)]

                def shown(before: np.ndarray | None = None) -> bool:
                    last[0] = _grab(page)
                    return is_drawn(last[0]) and (before is None or not np.array_equal(last[0], before))

                try:
                    _until(shown, deadline, "the viewer drawing the recording")
                    if time_frac is not None:
                        # the collapsed time panel's bar runs from ≈ 18 % to ≈ 87 % of the width, at the bottom
                        before = last[0]
                        page.mouse.click(VIEWPORT["width"] * (0.185 + 0.685 * time_frac), VIEWPORT["height"] - 14)
                        _until(lambda: shown(before), deadline, "the viewer showing the clicked time")
                except AssertionError:
                    pass  # the last shot is saved; the test's assertions say what it lacks
                from PIL import Image

                Image.fromarray(last[0]).save(png)
            finally:
                browser.close()
    finally:
        files.shutdown()
        try:
            os.killpg(server.pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
        try:
            server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(server.pid, signal.SIGKILL)
            server.wait(timeout=30)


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
    from runlog import RunLogRecorder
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
    d = drawn(shot)
    assert d["arm"] > 300, f"the side view shows {d['arm']} arm-coloured pixels: blank or still loading"
    assert d["p_est"] > 150, f"the plots show {d['p_est']} P-estimate-coloured pixels: blank or still loading"
    assert d["colours"] > 200, f"only {d['colours']} colours: the loading screen?"
