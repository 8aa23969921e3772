"""The cooperative lift demo (issue 16) against a real supervisor over HTTP: both metamodules
and the large plate are drawn where ``POST /v1/lifts`` says, the clouds chunk by chunk; and
in a headless Chromium the button runs it and the picture shows both robots and the plate.

Set ``ROOMBOTS_LIFT_SCREENSHOT=docs/images/lift_demo.png`` to keep the screenshot.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from roombots.room.lift_plate import LargePlate, grip2connector
from tests.viewer.conftest import Browser, needs_chromium, rgb_of, wait_for
from tests.viewer.conftest import colour_fraction as _colour_fraction
from viewer.app import ViewerHandle, lift_demo

END = 17  # the free end connector of a C0X-held robot


def test_the_lift_demo_draws_both_robots_and_the_plate_where_the_api_says(
        viewer: ViewerHandle) -> None:
    app = viewer.app
    scene = app.scene
    assert scene is not None
    app._run(app.lift_demo)
    reply = app.state.last_lift
    assert reply is not None, app.state.last_error
    assert reply.status == "ok", reply.reason
    assert reply.max_position_error is not None and reply.max_position_error <= 1e-3
    assert "Cooperative lift: ok" in app.result_md.content
    # the plate goes up 20 cm, turns, comes down, and is put down where it lay (+3 cm in y)
    z = reply.plate_poses[:, 2, 3]
    assert z.max() - z[0] == pytest.approx(0.2, abs=1e-9)
    assert reply.plate_poses[-1, 1, 3] - reply.plate_poses[0, 1, 3] == pytest.approx(0.03)
    assert z[-1] == pytest.approx(z[0], abs=1e-9)
    demo = lift_demo()
    # the clouds: one step cloud per chunk, both robots and the plate, in the viewer's boxes
    assert len(scene.step_clouds) == len(reply.clouds) >= 2
    for drawn, c in zip(scene.step_clouds, reply.clouds, strict=True):
        want = {tuple(b) for b in (np.concatenate([c.robots[0], c.robots[1], c.plate])
                                   - demo.origin).tolist()}
        assert {tuple(b) for b in drawn.tolist()} == want
    # the second robot is a metamodule of its own, shown instead of the goal ghost
    assert app._lift_robot is not None and app._lift_robot >= 2
    assert scene.robots[app._lift_robot].frame.visible
    assert not scene.robots[1].frame.visible
    # pause at the top of the lift: both drawn end connectors are on the drawn plate's
    # connectors, which are where the reply's plate pose puts them
    app.player.pause()
    k = int(np.argmax(z))
    t = float(reply.times[k])
    app.player.seek(t)
    wait_for(lambda: abs(app.player.time - t) < 1e-9)
    plate = scene.plates["lift"]
    assert plate.thickness == pytest.approx(demo.plate_size[2])
    shift = demo.room2viewer()
    np.testing.assert_allclose(plate.plate2world, shift @ reply.plate_poses[k], atol=1e-12)
    large = LargePlate(demo.plate_size, (6.0, 3, 1))
    for robot, name in ((0, "y-"), (app._lift_robot, "y+")):
        rot, pos = scene.robots[robot].connector_pose_world(END)
        grip = [plate.plate2world @ large.connector2plate(name) @ grip2connector(r)
                for r in range(4)]
        # face to face: the drawn end connector is a grip frame (one of the 4 rolls) to 1 mm
        best = min(float(np.linalg.norm(g[:3, 3] - pos)) for g in grip)
        assert best <= 1e-3
        assert min(float(np.abs(g[:3, :3] - rot).max()) for g in grip) <= 1e-2
    # at the end both robots have let go and the plate lies at its new place
    app.player.seek(float(reply.times[-1]))
    wait_for(lambda: abs(app.player.time - float(reply.times[-1])) < 1e-9)
    np.testing.assert_allclose(scene.plates["lift"].plate2world,
                               shift @ reply.plate_poses[-1], atol=1e-12)
    assert scene.plates["lift"].plate2world[2, 3] == pytest.approx(
        -0.055 + demo.plate_size[2], abs=1e-9)  # on the viewer's floor (top at z = -0.055)


@pytest.mark.browser
@pytest.mark.slow
@needs_chromium
def test_the_lift_demo_in_the_browser(viewer: ViewerHandle, browser: Browser,
                                      tmp_path: Path) -> None:
    app = viewer.app
    assert app.scene is not None
    cam = app.server.initial_camera
    cam.look_at = (0.0, 0.0, 0.08)
    cam.position = (0.3, -0.8, 0.85)
    cam.up = (0.0, 0.0, 1.0)
    page = browser.open(viewer)
    page.get_by_text("Program").first.click(timeout=60_000)
    button = page.get_by_role("button", name="Cooperative lift")
    button.wait_for(state="visible", timeout=60_000)
    button.click(timeout=90_000, no_wait_after=True)
    wait_for(lambda: app.state.last_lift is not None, 120.0, "the lift")
    reply = app.state.last_lift
    assert reply is not None and reply.status == "ok", app.state.last_error
    page.get_by_text("Cooperative lift: ok").wait_for(timeout=30_000)
    # stop at the top of the turn: both robots hold the raised plate
    app.player.pause()
    turn = next(ph for ph in reply.phases if ph["name"] == "turn")
    app.player.seek(float(turn["t_end"]))
    # only the current chunk's cloud (the past ones, faint, pile up in front)
    rs = app.scene
    with app.server.atomic():
        for i, h in enumerate(rs.step_handles):
            h.visible = i == rs.shown_step
    out = tmp_path / "lift_demo.png"
    png = browser.screenshot(page, out)
    keep = os.environ.get("ROOMBOTS_LIFT_SCREENSHOT")
    if keep:
        Path(keep).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(out, keep)
    rgb = rgb_of(png)
    scene = rgb[int(0.1 * rgb.shape[0]):, : int(0.66 * rgb.shape[1])]
    assert scene.astype(np.float64).std() > 10.0, "the scene looks blank"
    assert _colour_fraction(scene, "blue") > 0.0005, "module 0 (blue) is not in the picture"
    assert _colour_fraction(scene, "orange") > 0.0005, "module 1 (orange) is not in the picture"
    r, g, b = (scene[..., i].astype(np.int32) for i in range(3))
    plate = (r > 200) & (g > 190) & (b < 170) & (r - b > 60)  # the plate's pale yellow
    assert plate.mean() > 0.0005, "the plate is not in the picture"
