"""End to end in a real headless Chromium: the page connects, "Find path" pressed in the
page reaches the supervisor, the scene gets the path, and the screenshot shows the robot.

Set ``ROOMBOTS_SCREENSHOT=docs/images/viewer.png`` to keep the screenshot.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from tests.viewer.conftest import (
    Browser,
    RunningSupervisor,
    colour_fraction,
    needs_chromium,
    rgb_of,
    wait_for,
)
from viewer.app import ViewerHandle

pytestmark = [pytest.mark.browser, pytest.mark.slow, needs_chromium]


def test_find_path_in_the_browser(supervisor: RunningSupervisor, viewer: ViewerHandle,
                                  browser: Browser, tmp_path: Path) -> None:
    app = viewer.app
    page = browser.open(viewer)
    button = page.get_by_role("button", name="Find path")
    button.wait_for(state="visible", timeout=60_000)
    requests = app.state.requests
    button.click(timeout=90_000, no_wait_after=True)
    wait_for(lambda: app.state.last_path is not None, 60.0, "the path")
    assert app.state.requests == requests + 1
    reply = app.state.last_path
    assert reply is not None and reply.status == "found", app.state.last_error
    assert app.scene is not None
    assert len(app.scene.step_clouds) == len(reply.steps) >= 1
    assert app.player.timeline is not None
    assert app.player.timeline.label == "path"
    page.get_by_text("Path: found").wait_for(timeout=30_000)
    # Stop mid-way through the last step so the robot and the clouds both show.
    wait_for(lambda: not app.player.playing, 60.0, "the animation to end")
    tl = app.player.timeline
    app.player.seek(0.5 * (tl.step_starts[-1] + tl.duration))
    png = browser.screenshot(page, tmp_path / "viewer.png")
    # A click on the floor in front of the robot stacks a box on it.
    n = len(app.obstacles)
    page.mouse.click(420, 640)
    wait_for(lambda: len(app.obstacles) == n + 1, 30.0, "a clicked box")
    added = {tuple(b) for b in app.obstacles.tolist()} - set()
    assert any(b[2] == 0 for b in added)

    keep = os.environ.get("ROOMBOTS_SCREENSHOT")
    if keep:
        Path(keep).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(tmp_path / "viewer.png", keep)
    rgb = rgb_of(png)
    h, w, _ = rgb.shape
    assert (h, w) == (800, 1280)
    scene = rgb[int(0.2 * h):, : int(0.66 * w)]  # left of the control panel
    assert scene.astype(float).std() > 10.0, "the scene looks blank"
    # at least a few hundred pixels of each module colour (the clouds in front tint them)
    assert colour_fraction(scene, "blue") > 0.0005, "module 0 (blue) is not in the picture"
    assert colour_fraction(scene, "orange") > 0.0005, "module 1 (orange) is not in the picture"
