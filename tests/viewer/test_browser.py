"""End to end in a real headless Chromium: the page connects, "Find path" pressed in the
page reaches the supervisor, the scene gets the path, and the screenshot shows the robot.

Set ``ROOMBOTS_SCREENSHOT=docs/images/viewer.png`` to keep the screenshot.
"""

from __future__ import annotations

import io
import os
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from tests.viewer.conftest import RunningSupervisor, free_port
from viewer.app import ViewerSettings, start_viewer

CHROMIUM = "/usr/bin/chromium"
ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--no-first-run",
    "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
]

pytestmark = [
    pytest.mark.browser,
    pytest.mark.slow,
    pytest.mark.skipif(not Path(CHROMIUM).exists(),
                       reason=f"Debian's chromium is not installed at {CHROMIUM}"),
]


def _wait(predicate, timeout: float, what: str) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def _colour_fraction(rgb: np.ndarray, kind: str) -> float:
    r, g, b = (rgb[..., i].astype(np.int32) for i in range(3))
    if kind == "blue":  # module 0
        mask = (b > 110) & (b > r + 50) & (b > g + 25)
    else:  # module 1: orange
        mask = (r > 140) & (r > g + 35) & (g > b + 15)
    return float(mask.mean())


def test_find_path_in_the_browser(supervisor: RunningSupervisor, tmp_path: Path) -> None:
    sync_api = pytest.importorskip("playwright.sync_api")
    from PIL import Image

    handle = start_viewer(supervisor.url, port=free_port(),
                          settings=ViewerSettings(start_move=supervisor.start,
                                                  goal_move=supervisor.goal))
    app = handle.app
    try:
        _wait(lambda: app.state.connected, 30.0, "the viewer to reach the supervisor")
        with sync_api.sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
            try:
                context = browser.new_context(viewport={"width": 1280, "height": 800})
                page = context.new_page()
                page.goto(handle.url)
                button = page.get_by_role("button", name="Find path")
                button.wait_for(state="visible", timeout=60_000)
                _wait(lambda: len(handle.server.get_clients()) >= 1, 30.0, "the page's socket")
                requests = app.state.requests
                button.click(timeout=90_000, no_wait_after=True)
                _wait(lambda: app.state.last_path is not None, 60.0, "the path")
                assert app.state.requests == requests + 1
                reply = app.state.last_path
                assert reply is not None and reply.status == "found", app.state.last_error
                assert app.scene is not None
                assert len(app.scene.step_clouds) == len(reply.steps) >= 1
                assert app.player.timeline is not None
                assert app.player.timeline.label == "path"
                page.get_by_text("Path: found").wait_for(timeout=30_000)
                # Stop mid-way through the last step so the robot and the clouds both show.
                _wait(lambda: not app.player.playing, 60.0, "the animation to end")
                tl = app.player.timeline
                app.player.seek(0.5 * (tl.step_starts[-1] + tl.duration))
                page.evaluate("document.querySelectorAll('.mantine-Notification-root')"
                              ".forEach(e => e.remove())")
                page.wait_for_timeout(1500)
                png = page.screenshot()
                # A click on the floor in front of the robot stacks a box on it.
                n = len(app.obstacles)
                page.mouse.click(420, 640)
                _wait(lambda: len(app.obstacles) == n + 1, 30.0, "a clicked box")
                added = {tuple(b) for b in app.obstacles.tolist()} - set()
                assert any(b[2] == 0 for b in added)
            finally:
                browser.close()
    finally:
        handle.stop()

    out = tmp_path / "viewer.png"
    out.write_bytes(png)
    keep = os.environ.get("ROOMBOTS_SCREENSHOT")
    if keep:
        Path(keep).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(out, keep)
    rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
    h, w, _ = rgb.shape
    assert (h, w) == (800, 1280)
    scene = rgb[int(0.2 * h):, : int(0.66 * w)]  # left of the control panel
    assert scene.astype(np.float64).std() > 10.0, "the scene looks blank"
    # at least a few hundred pixels of each module colour (the clouds in front tint them)
    assert _colour_fraction(scene, "blue") > 0.0005, "module 0 (blue) is not in the picture"
    assert _colour_fraction(scene, "orange") > 0.0005, "module 1 (orange) is not in the picture"
