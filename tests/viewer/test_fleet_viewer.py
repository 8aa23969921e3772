"""The viewer's live room (issue 15) against a real supervisor on the full SRS database with a
world database: the "Room (live)" panel follows the event stream (a robot added, a
reservation granted, a step reported done change the scene), drives only the robots whose
tokens it holds, and the fleet demo runs 4 simulated robots across the room to completion
(the event log replayed clean); in a headless Chromium the picture shows the robots and their
translucent reservations.

Set ``ROOMBOTS_FLEET_SCREENSHOT=docs/images/fleet_demo.png`` to keep the screenshot.
"""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import numpy as np
import pytest
import viser

from db.world import World
from roombots import model
from roombots.room.footholds import Foothold, submodule_poses_world
from roombots.room.reservations import replay_events
from server.settings import ServerSettings
from tests.roombots.room.test_walk import full_srs_db
from tests.server.conftest import LiveServer, post_walk, start_server
from tests.viewer.conftest import Browser, colour_fraction, free_port, rgb_of, wait_for
from viewer.app import ViewerSettings, start_viewer
from viewer.client import RoomState, SupervisorClient
from viewer.fleet_panel import FleetPanel, LiveRoomView, fleet_demo, parse_site
from viewer.live import SimSettings, pose_along, robot_colour

ADMIN_TOKEN = "fleet-admin"
ADMIN = {"Authorization": f"Bearer {ADMIN_TOKEN}"}


@dataclass(frozen=True)
class FleetSupervisor:
    url: str
    world: Path


@pytest.fixture(scope="module")
def fleet_supervisor(tmp_path_factory: pytest.TempPathFactory) -> Iterator[FleetSupervisor]:
    world = tmp_path_factory.mktemp("fleet-world") / "world.sqlite"
    srv: LiveServer = start_server(ServerSettings(
        db=full_srs_db(tmp_path_factory), world_db=world, token=ADMIN_TOKEN, preload=False))
    try:
        yield FleetSupervisor(srv.url, world)
    finally:
        srv.stop()


@pytest.fixture
def panel(fleet_supervisor: FleetSupervisor,
          viser_server: viser.ViserServer) -> Iterator[FleetPanel]:
    client = SupervisorClient(fleet_supervisor.url, token=ADMIN_TOKEN)
    p = FleetPanel(viser_server, client, settings=SimSettings(speed=16.0))
    try:
        yield p
    finally:
        p.close()
        client.close()
        assert p.follower is None and all(not s.running for s in p.simulators)


def events_of(sup: FleetSupervisor, room: str) -> list[dict[str, object]]:
    return World(sup.world).events(room, 0, 100_000)


def site(i: int, j: int) -> list[int]:
    return [i, j, 1, 0, 0, -1, 0]


def drawn_like_state(panel: FleetPanel, state: RoomState) -> bool:
    """Whether every robot is drawn where ``state`` says (its submodule centres by the
    model) and every reservation is drawn with its boxes."""
    assert panel.scene is not None
    for rb in state.robots:
        drawn = panel.scene.robots.get(f"robot-{rb.id}")
        if drawn is None or drawn.foothold.fixed.value != rb.fixed or \
                drawn.foothold.site != rb.site:
            return False
        _, centres = submodule_poses_world(Foothold(rb.fixed, rb.site),  # type: ignore[arg-type]
                                           model.rad_from_move(np.asarray(rb.q_move)),
                                           rb.connection)
        if not np.allclose(drawn.sub_centres, centres[0], atol=1e-9):
            return False
    for res in state.reservations:
        got = panel.scene.box_sets.get(f"reservation-{res.robot}")
        if got is None or {tuple(b) for b in got[0].tolist()} != \
                {tuple(b) for b in res.boxes.tolist()}:
            return False
    want = {f"reservation-{r.robot}" for r in state.reservations}
    return {n for n in panel.scene.box_sets if n.startswith("reservation-")} == want


def test_the_panel_follows_the_event_stream(panel: FleetPanel,
                                            fleet_supervisor: FleetSupervisor) -> None:
    with httpx.Client(base_url=fleet_supervisor.url, timeout=120) as http:
        r = http.put("/v1/rooms/follow", headers=ADMIN, json={"preset": "furniture-8x8x4"})
        assert r.status_code == 200, r.text
        state = panel.follow("follow")
        scene = panel.scene
        assert scene is not None and scene.handle is not None
        assert scene.handle.room.shape == (8, 8, 5)
        assert state.robots == () and scene.robots == {}
        assert panel.follower is not None and panel.follower.alive
        # a robot added by someone else: drawn at its foothold, its mark in its colour
        r = http.post("/v1/rooms/follow/robots", headers=ADMIN,
                      json={"name": "a", "site": site(3, 3), "q": [0] * 6})
        assert r.status_code == 200, r.text
        a, token = r.json()["id"], r.json()["token"]
        wait_for(lambda: f"robot-{a}" in scene.robots and f"robot-{a}" in scene.marks, 30.0,
                 "the new robot drawn")
        drawn = scene.robots[f"robot-{a}"]
        assert drawn.foothold.site == tuple(site(3, 3))
        # the I shape stands in boxes (3, 3, 1..4): the submodule centres say so
        boxes = np.rint(drawn.sub_centres[::2] / model.BOX).astype(int)
        assert boxes.tolist() == [[3, 3, k] for k in range(1, 5)]
        assert scene.marks[f"robot-{a}"][0] == tuple(site(3, 3))
        assert panel.follower.events_seen >= 1
        # the viewer does not hold a's token: it only shows a's walk
        with pytest.raises(ValueError, match="not driven by this viewer"):
            panel.walk(a, tuple(site(5, 3)))
        r = post_walk(http, f"/v1/rooms/follow/robots/{a}/walk",
                      json={"goal": {"site": site(5, 3)}},
                      headers={"Authorization": f"Bearer {token}"})
        assert r.status_code == 200, r.text
        walk = r.json()
        assert walk["status"] == "found", walk["reason"]
        granted = {tuple(b) for b in walk["reservation"]["boxes"]}
        name = f"reservation-{a}"
        wait_for(lambda: name in scene.box_sets, 30.0, "the reservation drawn")
        assert {tuple(b) for b in scene.box_sets[name][0].tolist()} == granted
        node = scene.box_sets[name][1]
        assert node.opacity is not None and node.opacity < 1.0  # translucent
        # the steps reported done in order: after the first move the drawn robot stands at
        # that move's end pose (its joints, and the state's foothold)
        auth = {"Authorization": f"Bearer {token}"}
        first_move = next(i for i, st in enumerate(walk["steps"]) if st["kind"] == "move")
        for i in range(first_move + 1):
            r = http.post(f"/v1/rooms/follow/robots/{a}/progress",
                          json={"step": i, "status": "done"}, headers=auth)
            assert r.status_code == 200, r.text
        end = model.rad_from_move(np.asarray(walk["steps"][first_move]["path"][-1], float))
        wait_for(lambda: np.allclose(scene.robots[f"robot-{a}"].q, end), 30.0,
                 "the moved robot")
        now = panel.rooms.state("follow")
        assert now.reservations and now.robots[0].q_move != (0.0,) * 6
        wait_for(lambda: drawn_like_state(panel, now), 30.0, "the scene as the state")
        for i in range(first_move + 1, len(walk["steps"])):
            r = http.post(f"/v1/rooms/follow/robots/{a}/progress",
                          json={"step": i, "status": "done"}, headers=auth)
            assert r.status_code == 200, r.text
        # after the last step the reservation is released and its boxes removed
        wait_for(lambda: name not in scene.box_sets, 30.0, "the released reservation")
        final = panel.rooms.state("follow")
        assert final.reservations == ()
        wait_for(lambda: drawn_like_state(panel, final), 30.0, "the final scene")
        assert "| " in panel.robots_md.content and "a |" in panel.robots_md.content
    assert replay_events(events_of(fleet_supervisor, "follow")) == []


def test_the_fleet_demo_runs_to_completion(panel: FleetPanel,
                                           fleet_supervisor: FleetSupervisor) -> None:
    demo = fleet_demo()
    sim = panel.run_demo(speed=16.0)
    room = panel.room
    assert room is not None and room.startswith("fleet-demo")
    assert len(sim.robots) == len(demo.robots) == 4
    # watch the scene while they walk: several reservations drawn at once, in their colours
    most = 0
    between = False  # a robot drawn between two milestones (a move in progress)
    while sim.running:
        assert panel.scene is not None
        drawn = [n for n in list(panel.scene.box_sets) if n.startswith("reservation-")]
        most = max(most, len(drawn))
        for shown in list(panel.scene.robots.values()):
            q = model.move_from_rad(shown.q)
            between |= bool(np.abs(q - np.rint(q)).max() > 0.05)
        if not sim.wait(0.05) and panel.last_error is not None:
            pytest.fail(panel.last_error)
        if len([r for r in sim.robots if r.status == "gave_up"]):
            break
    assert sim.wait(300.0), "the demo's robots are still walking"
    statuses = {r.name: (r.status, r.walks, r.waits, r.message) for r in sim.robots}
    assert all(s[0] == "done" for s in statuses.values()), "\n".join(
        f"{k}: {v}" for k, v in statuses.items())
    assert most >= 2, "the robots never held reservations at the same time"
    assert between, "no robot was drawn moving between two reports"
    final = panel.rooms.state(room)
    assert final.reservations == ()
    for rb, (_, start, goal) in zip(sim.robots, demo.robots, strict=True):
        me = final.robot(rb.id)
        assert me is not None and me.state == "idle"
        last = rb.last
        assert last is not None and last.steps[-1]["kind"] == "lock"
        assert tuple(last.steps[-1]["site"])[:6] == goal[:6]  # locked on its goal site
        assert me.site != start
        assert rb.done_steps >= 3
    wait_for(lambda: drawn_like_state(panel, final), 30.0, "the final scene")
    assert replay_events(events_of(fleet_supervisor, room)) == []
    for rb in sim.robots:
        assert panel.scene is not None
        assert panel.scene.marks[f"robot-{rb.id}"][1] is not None
        assert robot_colour(rb.id) != robot_colour(rb.id + 1)


def test_pose_along_a_move_and_typed_sites() -> None:
    step = {"kind": "move", "path": [[0] * 6, [0, 0, 1, 1, 0, 0], [0, 0, 1, 1, 0, 2]]}
    np.testing.assert_allclose(pose_along(step, 0.0), [0] * 6)
    np.testing.assert_allclose(pose_along(step, 1.0), [0, 0, 1, 1, 0, 2])
    # the second segment turns 2 units, the first 1: a third of the time is the first
    np.testing.assert_allclose(pose_along(step, 1 / 3), [0, 0, 1, 1, 0, 0])
    np.testing.assert_allclose(pose_along(step, 1 / 6), [0, 0, 0.5, 0.5, 0, 0])
    np.testing.assert_allclose(pose_along(step, 2 / 3), [0, 0, 1, 1, 0, 1])
    assert parse_site("1, 2 1 0 0 -1 3") == (1, 2, 1, 0, 0, -1, 3)
    with pytest.raises(ValueError, match="7 integers"):
        parse_site("1 2 3")
    with pytest.raises(ValueError, match="7 integers"):
        parse_site("a b c d e f g")
    with pytest.raises(ValueError, match="speed"):
        SimSettings(speed=0.0)


def test_a_view_needs_the_room_json_first(viser_server: viser.ViserServer) -> None:
    from viewer.room_scene import RoomScene

    view = LiveRoomView(RoomScene(viser_server, prefix="/t"))
    state = RoomState("x", 1, (4, 4, 3), 0.0, (), (), (), {}, 0, None)
    with pytest.raises(ValueError, match="room JSON"):
        view.apply(state)


@pytest.mark.browser
@pytest.mark.slow
def test_the_fleet_demo_in_the_browser(fleet_supervisor: FleetSupervisor, browser: Browser,
                                       tmp_path: Path) -> None:
    handle = start_viewer(fleet_supervisor.url, port=free_port(), token=ADMIN_TOKEN,
                          settings=ViewerSettings())
    try:
        app = handle.app
        wait_for(lambda: app.state.connected, 60.0, "the viewer to reach the supervisor")
        page = browser.open(handle)
        page.get_by_text("Room (live)").first.click(timeout=180_000)
        button = page.get_by_role("button", name="Fleet demo")
        button.wait_for(state="visible", timeout=60_000)
        app.fleet.speed_dd.value = "1x"  # type: ignore[misc]
        button.click(timeout=90_000, no_wait_after=True)
        wait_for(lambda: app.fleet.simulators != [], 60.0, "the demo to start")
        sim = app.fleet.simulators[-1]
        scene = app.fleet.scene
        assert scene is not None
        # when 2 robots hold reservations at once and are in a move, stop driving them: the
        # reservations stay (until their leases run out); the picture is taken once the
        # software renderer has drawn the boxes (new nodes can take seconds under load)
        def reserved() -> list[str]:
            return sorted(n for n in scene.box_sets if n.startswith("reservation-"))

        for _ in range(20):
            wait_for(lambda: len(reserved()) >= 2 and len(sim.poses()) >= 2, 180.0,
                     "two robots moving in their reservations")
            time.sleep(1.5)  # a quarter of a 5.6 s move at 1x
            if len(reserved()) >= 2 and len(sim.poses()) >= 2:
                break
        sim.stop()
        assert not sim.running
        page.get_by_text("Fleet demo: 4 robots").wait_for(timeout=30_000)
        state = app.fleet.rooms.state(sim.room)
        view = app.fleet.view
        assert view is not None
        wait_for(lambda: view.state is not None and view.state.last_event >= state.last_event,
                 30.0, "the state drawn")
        assert view.state is not None
        drawn = reserved()
        assert drawn == sorted(f"reservation-{r.robot}" for r in view.state.reservations)
        assert len(drawn) >= 2
        app.fleet.frame_camera()
        png = browser.screenshot(page, tmp_path / "fleet_demo.png", settle_ms=6000)
    finally:
        handle.stop()
    keep = os.environ.get("ROOMBOTS_FLEET_SCREENSHOT")
    if keep:
        Path(keep).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(tmp_path / "fleet_demo.png", keep)
    rgb = rgb_of(png)
    picture = rgb[int(0.05 * rgb.shape[0]):, : int(0.7 * rgb.shape[1])]
    assert picture.astype(np.float64).std() > 10.0, "the scene looks blank"
    # the metamodules (seen through their tinted reservations: their blue and orange shift)
    modules = colour_fraction(picture, "blue") + colour_fraction(picture, "orange")
    assert modules > 0.001, f"no metamodule in the picture ({modules})"
    # the reservations: translucent boxes tinted with their robots' colours (the direction
    # of a pixel's tint, its colour less its grey part, is the robot colour's)
    px = picture.reshape(-1, 3).astype(np.float64)
    tint = px - px.min(axis=1, keepdims=True)
    strong = tint.max(axis=1) > 25
    tint_dir = tint[strong] / np.linalg.norm(tint[strong], axis=1, keepdims=True)
    seen = []
    for name in drawn:
        c = np.asarray(robot_colour(int(name.split("-")[1])), dtype=np.float64)
        d = (c - c.min()) / np.linalg.norm(c - c.min())
        seen.append(float((tint_dir @ d > 0.985).sum()) / len(px))
    assert sum(f > 0.0005 for f in seen) >= 2, f"the reservations are not in the picture: {seen}"
