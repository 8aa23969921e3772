"""The walk viewer (issue 14): the room drawn by :class:`viewer.room_scene.RoomScene` (boxes,
sites, picking, room-frame robots), and the "Walk" folder against a real supervisor on the
full SRS database: the walk over the bridge preset's gap is found, played with the robot on
the sites the API names, the root swapped at every unlock; and, in a headless Chromium, the
"Plan walk" button runs it and the picture shows the robot standing on the room.

Set ``ROOMBOTS_WALK_SCREENSHOT=docs/images/walk_viewer.png`` to keep the screenshot.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import viser

from roombots import model
from roombots.model.constants import BOX, LOCK_S
from roombots.room import builders
from roombots.room.footholds import Fixed, Foothold, site2world, submodule_poses_world
from roombots.room.room import Room
from tests.viewer.conftest import (
    Browser,
    RunningSupervisor,
    colour_fraction,
    needs_chromium,
    rgb_of,
    wait_for,
)
from viewer.app import ViewerHandle
from viewer.room_scene import RoomScene, exposed_solid
from viewer.walk_panel import CLICK_MODES, FROM_TEXT, WalkPanel, read_room

BRIDGE_START = (1, 2, 1, 0, 0, -1, 0)
BRIDGE_GOAL = (6, 2, 1, 0, 0, -1)
U_MOVE = (0.0, 0.0, 1.0, 1.0, 0.0, 0.0)
C0X, C3X = 0, 1  # rows of RoomRobot.connector_poses


def _boxes(handle: object) -> set[tuple[int, ...]]:
    pos = np.asarray(handle.batched_positions)  # type: ignore[attr-defined]
    return {tuple(b) for b in np.rint(pos / BOX).astype(np.int64).tolist()}


def _pixel(camera: object, point: np.ndarray, width: int, height: int) -> tuple[float, float]:
    """Where a world point (3,) is in a page of ``width`` × ``height`` pixels seen by a viser
    client camera (a pinhole with vertical field of view ``fov``)."""
    pos = np.asarray(camera.position)  # type: ignore[attr-defined]
    f = np.asarray(camera.look_at) - pos  # type: ignore[attr-defined]
    f /= np.linalg.norm(f)
    r = np.cross(f, np.asarray(camera.up_direction))  # type: ignore[attr-defined]
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    d = point - pos
    t = np.tan(float(camera.fov) / 2.0)  # type: ignore[attr-defined]
    x = float(d @ r) / (float(d @ f) * t * width / height)
    y = float(d @ u) / (float(d @ f) * t)
    return (x + 1.0) / 2.0 * width, (1.0 - y) / 2.0 * height


def _close_to_site(pose: np.ndarray, site: tuple[int, ...], tol: float = 3e-3) -> bool:
    """Whether a connector pose (4, 4) in the room frame is on the site's frame: same
    origin (to ``tol``), x facing into the solid box (the connector's outward normal)."""
    s2w = site2world(site if len(site) == 7 else (*site, 0))
    return bool(np.linalg.norm(pose[:3, 3] - s2w[:3, 3]) <= tol
                and float(pose[:3, 0] @ s2w[:3, 0]) >= np.cos(0.05))


# --- the room scene ---------------------------------------------------------------------


def test_the_room_is_batched_boxes_and_site_faces(viser_server: viser.ViserServer) -> None:
    rs = RoomScene(viser_server, origin=(1.0, 2.0, 0.0))
    room = builders.bridge_8x6x4()
    handle = rs.show(room.to_json(bits=True))
    assert handle.room == room
    # the floor with its gap: every solid box is on the surface, drawn once
    assert _boxes(handle.solid_node) == {tuple(b) for b in room.solid_boxes().tolist()}
    assert len(room.solid_boxes()) == 8 * 6 - 2 * 6
    # one face per site, on the side of the free box, standing out of the solid box
    faces = np.asarray(handle.sites_node.batched_positions, dtype=np.float64)
    sites = room.sites()
    assert len(faces) == len(sites) == room.n_sites
    want = (sites[:, :3] + 0.5 * sites[:, 3:6]) * BOX
    np.testing.assert_allclose(faces, want - sites[:, 3:6] * 0.0015, atol=1e-6)
    assert any(s[3] == 1 or s[3] == -1 for s in sites.tolist())  # the gap's side sites
    # a large room: still one node; the hidden inside of a block is not sent
    big = builders.add_block(builders.floor(Room.empty((64, 64, 32))), (10, 10, 1),
                             (40, 40, 20), sites=False)
    h2 = rs.show(big)
    assert handle.solid_node is not h2.solid_node
    drawn = exposed_solid(big)
    assert len(drawn) < len(big.solid_boxes())
    assert _boxes(h2.solid_node) == {tuple(b) for b in drawn.tolist()}
    inside = (25, 25, 10)
    assert big.is_solid(np.array([inside]))[0] and inside not in _boxes(h2.solid_node)
    # furniture (no sites) is brown, grid plates grey
    colours = np.asarray(h2.solid_node.batched_colors)
    top = next(n for n, b in enumerate(drawn.tolist()) if b == [25, 25, 20])
    floor = next(n for n, b in enumerate(drawn.tolist()) if b == [0, 0, 0])
    assert tuple(colours[top]) == rs.settings.furniture_colour
    assert tuple(colours[floor]) == rs.settings.plate_colour


def test_a_click_ray_picks_the_site_it_points_at(viser_server: viser.ViserServer) -> None:
    origin = np.array([1.0, 2.0, 0.0])
    rs = RoomScene(viser_server, origin=origin)
    rs.show(builders.furniture_8x8x4())
    above = origin + np.array([2 * BOX, 1 * BOX, 1.0])
    assert rs.pick_site(above, (0, 0, -1)) == (2, 1, 1, 0, 0, -1)
    # slanted, from the side: the first solid box the ray enters decides
    target = origin + np.array([6.2 * BOX, 1.1 * BOX, 0.5 * BOX])
    o = target + np.array([-0.5, -0.3, 0.6])
    assert rs.pick_site(o, target - o) == (6, 1, 1, 0, 0, -1)
    # the table top carries no site; a ray into the sky meets nothing
    assert rs.pick_site(origin + np.array([5 * BOX, 4.6 * BOX, 1.0]), (0, 0, -1)) is None
    assert rs.pick_site(above, (0, 0, 1)) is None
    with pytest.raises(ValueError, match="ray"):
        rs.pick_site(above, (0, 0, 0))


def test_robots_stand_on_their_footholds_with_either_end_held(
        viser_server: viser.ViserServer) -> None:
    rs = RoomScene(viser_server, origin=(0.5, 0.0, 0.0))
    room = builders.wall_5x5x4()
    rs.show(room)
    q = model.rad_from_move(np.array(U_MOVE))
    floor_site, wall_site = (2, 2, 1, 0, 0, -1, 1), (1, 2, 3, -1, 0, 0, 2)
    a = rs.set_robot("a", "C0X", floor_site, q)
    b = rs.set_robot("b", "C3X", wall_site, q)
    assert _close_to_site(a.connector_poses[C0X], floor_site, 1e-9)
    assert _close_to_site(b.connector_poses[C3X], wall_site, 1e-9)
    # the drawn submodules are the model's (docs/room.md) poses, moved to the room's origin
    for rb in (a, b):
        rot, centre = submodule_poses_world(rb.foothold, q, "SRS")
        np.testing.assert_allclose(rb.sub_centres, centre[0], atol=1e-12)
        np.testing.assert_allclose(rb.sub_rotations, rot[0], atol=1e-12)
        for k, h in enumerate(rb.subs):
            np.testing.assert_allclose(h.position, centre[0, k], atol=1e-6)
    assert tuple(rs._frame.position) == pytest.approx((0.5, 0.0, 0.0))
    # the held end is drawn locked (green), the free one red; both when asked
    assert tuple(a.ends[C0X].color) == rs.settings.locked_end_colour
    assert tuple(a.ends[C3X].color) == rs.settings.free_end_colour
    rs.set_robot("a", "C0X", floor_site, q, locked=("C0X", "C3X"))
    assert tuple(a.ends[C3X].color) == rs.settings.locked_end_colour
    # a box set (a step cloud, a reservation) is one batched node; replacing it replaces it
    cloud = [[2, 2, 1], [2, 2, 2], [3, 2, 2]]
    h = rs.show_boxes("cloud", cloud, (60, 190, 110), 0.3)
    assert _boxes(h) == {tuple(c) for c in cloud}
    h2 = rs.show_boxes("cloud", cloud[:1], (60, 190, 110), 0.3)
    assert _boxes(h2) == {tuple(cloud[0])} and rs.box_sets["cloud"][1] is h2
    with pytest.raises(ValueError, match="boxes"):
        rs.show_boxes("bad", [1, 2], (0, 0, 0))
    with pytest.raises(ValueError, match="q"):
        rs.set_robot("a", "C0X", floor_site, [0.0] * 5)
    rs.clear()
    assert rs.room is None and not rs.robots and not rs.box_sets


# --- the panel against a real supervisor -------------------------------------------------


@pytest.fixture
def walk_viewer(walk_supervisor: RunningSupervisor,
                viewer_factory: Callable[..., ViewerHandle]) -> ViewerHandle:
    return viewer_factory(walk_supervisor)


def test_the_bridge_walk_is_played_on_the_sites_the_api_names(walk_viewer: ViewerHandle
                                                              ) -> None:
    app = walk_viewer.app
    panel: WalkPanel = app.walk
    app._run(lambda: panel.load_preset("bridge-8x6x4"))
    assert app.state.last_error is None
    assert panel.start_site7() == BRIDGE_START and panel.goal_site == BRIDGE_GOAL
    assert app.click_dd.value == "does nothing"  # clicks pick sites now, not obstacles
    assert app.scene is not None and not any(rb.frame.visible for rb in app.scene.robots[:2])
    robot = panel.room_scene.robots["walker"]
    assert _close_to_site(robot.connector_poses[C0X], BRIDGE_START)
    app._run(panel.plan)
    reply = panel.last_walk
    assert reply is not None and reply.status == "found", app.state.last_error
    assert reply.verified and "Walk: found" in app.result_md.content
    kinds = [s.kind for s in reply.steps]
    assert kinds.count("unlock") >= 2  # over the gap: at least two root swaps
    anim = panel.animation
    assert anim is not None and anim.timeline.duration == pytest.approx(reply.duration_s,
                                                                        abs=0.05)
    # every move's cloud is drawn in the room, where the API says
    for s, st in enumerate(reply.steps):
        if st.kind == "move":
            assert _boxes(panel._cloud_handles[s]) == {tuple(b) for b in st.cloud.tolist()}
    swaps = 0
    for s, st in enumerate(reply.steps):
        t0 = float(anim.timeline.step_starts[s])
        if st.kind == "lock":
            # at the end of the docking move the free end is on the lock's site, drawn there
            state = panel.seek(t0 + 0.75 * LOCK_S)
            assert state is not None and st.connector in state.locked
            rb = panel.room_scene.robots["walker"]
            row = C0X if st.connector == "C0X" else C3X
            assert st.site is not None
            assert _close_to_site(rb.connector_poses[row], st.site)
            assert tuple(rb.ends[row].color) == panel.room_scene.settings.locked_end_colour
            # and the cloud of the move that docked is shown, the later ones not yet
            visible = [k for k, h in panel._cloud_handles.items() if h.visible]
            assert visible and max(visible) == s - 1
            assert panel._cloud_handles[s - 1].opacity == pytest.approx(0.1)  # faint now
            panel.seek(t0 - 0.1)  # while it moved: clear
            assert panel._cloud_handles[s - 1].opacity == pytest.approx(0.35)
        if st.kind == "unlock":
            before = panel.seek(t0 + 0.25 * LOCK_S)
            centres_before = panel.room_scene.robots["walker"].sub_centres.copy()
            after = panel.seek(t0 + 0.75 * LOCK_S)
            assert before is not None and after is not None
            # the root swap: the other end, locked on its site, is the foothold now
            assert after.fixed == Fixed.parse(st.connector).other
            assert after.fixed != before.fixed and after.site != before.site
            assert after.locked == frozenset((after.fixed.value,))
            nxt = reply.steps[s + 1]
            assert nxt.kind == "move" and nxt.fixed == after.fixed.value
            assert tuple(nxt.site or ()) == after.site
            rb = panel.room_scene.robots["walker"]
            assert rb.foothold == Foothold(after.fixed, after.site)
            # nothing jumps: the same metamodule, now drawn from its other end
            assert np.abs(rb.sub_centres - centres_before).max() <= 3e-3
            swaps += 1
    assert swaps == reply.unlocks >= 2
    # at the end the last lock holds the goal site
    panel.seek(anim.timeline.duration)
    end = anim.state_at(anim.timeline.duration)
    last = reply.steps[-1]
    assert last.kind == "lock" and last.site is not None
    assert tuple(last.site[:6]) == BRIDGE_GOAL and len(end.locked) == 2
    assert "root" in panel.step_md.content
    # closing the room shows the single-robot scene again
    app._run(panel.close_room)
    assert panel.room is None and not panel.room_scene.robots
    assert all(rb.frame.visible for rb in app.scene.robots[:2])
    assert app.click_dd.value == "adds a box"


def test_the_wall_climb_ends_locked_on_the_wall(walk_viewer: ViewerHandle) -> None:
    app = walk_viewer.app
    panel: WalkPanel = app.walk
    app._run(lambda: panel.load_preset("wall-5x5x4"))
    assert panel.goal_site == (1, 2, 3, -1, 0, 0)  # a site of the grid wall (i = 0)
    app._run(panel.plan)
    reply = panel.last_walk
    assert reply is not None and reply.status == "found", app.state.last_error
    anim = panel.animation
    assert anim is not None
    panel.seek(anim.timeline.duration)
    last = reply.steps[-1]
    assert last.kind == "lock" and last.site is not None and last.site[:6] == (1, 2, 3, -1, 0, 0)
    rb = panel.room_scene.robots["walker"]
    end = rb.connector_poses[C0X if last.connector == "C0X" else C3X]
    assert _close_to_site(end, last.site)
    np.testing.assert_allclose(end[:3, 0], (-1.0, 0.0, 0.0), atol=0.05)  # facing the wall


def test_walk_rooms_from_text_and_files_and_the_errors_shown(
        walk_viewer: ViewerHandle, tmp_path: Path) -> None:
    app = walk_viewer.app
    panel: WalkPanel = app.walk
    # planning without a room: shown, not raised
    app._run(panel.plan)
    assert app.state.last_error is not None and "room" in app.state.last_error
    assert "Error" in app.result_md.content
    # a room from JSON text and from a file: the same room
    room = builders.floor(Room.empty((5, 5, 5), "floor-5x5"))
    text = json.dumps(room.to_json())
    path = tmp_path / "floor.json"
    path.write_text(text)
    assert read_room(text) == room == read_room(str(path))
    panel.room_dd.value = FROM_TEXT  # type: ignore[misc]
    panel.room_txt.value = str(path)  # type: ignore[misc]
    app._run(panel.load_selected)
    assert panel.room == room and "5 × 5 × 5" in panel.room_md.content
    for bad, field in (("{not json", "room: expected JSON"), (str(tmp_path / "none.json"),
                                                              "no such file"),
                       ('{"shape": [300, 2, 2], "solid": []}', "shape")):
        panel.room_txt.value = bad  # type: ignore[misc]
        app._run(panel.load_selected)
        assert field in (app.state.last_error or ""), (bad, app.state.last_error)
    assert panel.room == room  # a bad room leaves the loaded one
    # clicks: from above onto the floor: start, then goal
    o = panel.room_scene.origin
    assert panel.pick(o + np.array([BOX, 2 * BOX, 1.0]), (0, 0, -1)) == (1, 2, 1, 0, 0, -1)
    assert panel.click_dd.value == CLICK_MODES[1]
    assert panel.pick(o + np.array([3 * BOX, 2 * BOX, 1.0]), (0, 0, -1)) == (3, 2, 1, 0, 0, -1)
    assert panel.pick(o + np.array([3 * BOX, BOX, 1.0]), (0, 0, 1)) is None  # nothing there
    assert "No site" in app.result_md.content
    with pytest.raises(ValueError, match=r"goal\.site"):
        panel.set_goal((1, 1, 3, 0, 0, -1))  # a free box above a free box: no site
    # bad start joints: a 422-like message, no request
    panel.q_txt.value = "0 0 1"  # type: ignore[misc]
    n = panel.walks_planned
    app._run(panel.plan)
    assert "start joints" in (app.state.last_error or "") and panel.walks_planned == n
    # a start pose that is not a milestone: the planner's invalid_start, shown with its reason
    panel.q_txt.value = "0 0 0.5 1 0 0"  # type: ignore[misc]
    app._run(panel.plan)
    reply = panel.last_walk
    assert reply is not None and reply.status == "invalid_start", app.state.last_error
    assert "Walk: invalid_start" in app.result_md.content and reply.reason
    # a walk held at C3X from the start, with a root swap
    panel.q_txt.value = "0 0 1 1 0 0"  # type: ignore[misc]
    panel.fixed_dd.value = "C3X"  # type: ignore[misc]
    panel.set_start((1, 2, 1, 0, 0, -1))
    app._run(panel.plan)
    reply = panel.last_walk
    assert reply is not None and reply.status == "found", (reply, app.state.last_error)
    assert reply.unlocks >= 1
    # (here the U shape's free C0X is already on the next site: the walk begins with a lock)
    anim = panel.animation
    assert anim is not None and anim.before[0].fixed is Fixed.C3X
    k = next(n for n, st in enumerate(reply.steps) if st.kind == "unlock")
    assert reply.steps[k].connector == "C3X" and anim.after[k].fixed is Fixed.C0X
    assert all(st.fixed == "C3X" for st in reply.steps[:k] if st.kind == "move")
    panel.seek(0.0)
    rb = panel.room_scene.robots["walker"]
    assert _close_to_site(rb.connector_poses[C3X], (1, 2, 1, 0, 0, -1, 0))


@pytest.mark.browser
@pytest.mark.slow
@needs_chromium
def test_the_walk_in_the_browser(walk_viewer: ViewerHandle, browser: Browser,
                                 tmp_path: Path) -> None:
    app = walk_viewer.app
    panel: WalkPanel = app.walk
    page = browser.open(walk_viewer)
    page.get_by_text("Walk", exact=True).first.click(timeout=60_000, no_wait_after=True)
    page.get_by_role("button", name="Load room").click(timeout=60_000, no_wait_after=True)
    wait_for(lambda: panel.room is not None, 30.0, "the room")
    # clicks in the page on two site faces: the start, then the goal, through a camera set
    # here (sent again, moved by 0.1 mm, until the page has drawn it: a busy page can drop
    # a camera message)
    camera = next(iter(walk_viewer.server.get_clients().values())).camera
    look = panel.room_scene.origin + np.array([3.5 * BOX, 2.5 * BOX, 0.0])
    for site, chosen in (((2, 3, 1, 0, 0, -1), lambda: panel.start_site),
                         ((6, 3, 1, 0, 0, -1), lambda: panel.goal_site)):
        for attempt in range(20):
            camera.up_direction = (0.0, 0.0, 1.0)
            camera.position = tuple(look + np.array([0.3, -0.9, 0.8 + 1e-4 * (attempt % 2)]))
            camera.look_at = tuple(look)
            x, y = _pixel(camera, panel.room_scene.origin + (np.array(site[:3]) + 0.5 * np.array(
                site[3:])) * BOX, 1280, 800)
            page.wait_for_timeout(500)
            page.mouse.click(x, y)
            try:
                wait_for(lambda s=site, c=chosen: c() == s, 1.5, f"site {site} picked")
                break
            except AssertionError:
                continue
        assert chosen() == site, (site, chosen(), app.result_md.content)
    assert panel.room_scene.marks["start"][0] == (2, 3, 1, 0, 0, -1)
    # back to the preset's example for the picture
    panel.set_start(BRIDGE_START)
    panel.set_goal(BRIDGE_GOAL)
    button = page.get_by_role("button", name="Plan walk")
    button.wait_for(state="visible", timeout=60_000)
    button.click(timeout=90_000, no_wait_after=True)
    wait_for(lambda: panel.last_walk is not None, 120.0, "the walk")
    reply = panel.last_walk
    assert reply is not None and reply.status == "found", app.state.last_error
    page.get_by_text("Walk: found").wait_for(timeout=30_000)
    # pause while the robot bridges the gap with both ends locked (the second lock: C0X on
    # the far side, C3X still on the gap's side site), the docking move's cloud faint
    anim = panel.animation
    assert anim is not None
    s = [n for n, st in enumerate(reply.steps) if st.kind == "lock"][1]
    state = panel.seek(float(anim.timeline.step_starts[s]) + 0.75 * LOCK_S)
    assert state is not None and state.locked == frozenset(("C0X", "C3X"))
    # the camera on the gap, from the front (the room on the left of the GUI panel)
    centre = panel.room_scene.origin + np.array([3.5 * BOX + 0.2, 2.5 * BOX, 0.05])
    for client in walk_viewer.server.get_clients().values():
        client.camera.up_direction = (0.0, 0.0, 1.0)
        client.camera.position = tuple(centre + np.array([0.15, -0.8, 0.55]))
        client.camera.look_at = tuple(centre)  # after the position (which moves it along)
    out = tmp_path / "walk_viewer.png"
    png = browser.screenshot(page, out, settle_ms=2500)
    keep = os.environ.get("ROOMBOTS_WALK_SCREENSHOT")
    if keep:
        Path(keep).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(out, keep)
    rgb = rgb_of(png)
    scene = rgb[int(0.1 * rgb.shape[0]):, : int(0.66 * rgb.shape[1])]
    assert scene.astype(float).std() > 10.0, "the scene looks blank"
    assert colour_fraction(scene, "blue") > 0.0005, "module 0 (blue) is not in the picture"
    assert colour_fraction(scene, "orange") > 0.0005, "module 1 (orange) is not in the picture"
    r, g, b = (scene[..., i].astype(np.int32) for i in range(3))
    plates = (np.abs(r - 168) < 30) & (np.abs(g - 172) < 30) & (np.abs(b - 178) < 30) & (
        b >= r)
    assert plates.mean() > 0.01, "the room's floor plates are not in the picture"
