"""/v1/rooms over real HTTP on a full SRS database: the room, robots with their own tokens,
walks with reservations, wait, progress, lease expiry, admin clear, the event stream."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from db.world import World
from roombots.room.reservations import replay_events
from server.settings import ServerSettings
from tests.roombots.room.test_walk import full_srs_db
from tests.server.conftest import LiveServer, post_walk, start_server

ADMIN = {"Authorization": "Bearer admin-secret"}
FLOOR = [0, 0, -1]


def site(i: int, j: int) -> list[int]:
    return [i, j, 1, *FLOOR]


@pytest.fixture(scope="module")
def rooms_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[LiveServer, Path]]:
    world = tmp_path_factory.mktemp("world") / "world.sqlite"
    srv = start_server(ServerSettings(db=full_srs_db(tmp_path_factory), world_db=world,
                                      token="admin-secret", preload=False, lease_s=3.0))
    try:
        yield srv, world
    finally:
        srv.stop()


@pytest.fixture()
def http(rooms_server: tuple[LiveServer, Path]) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=rooms_server[0].url, timeout=120) as c:
        yield c


def bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def add(http: httpx.Client, room: str, name: str, s: list[int]) -> tuple[int, str]:
    r = http.post(f"/v1/rooms/{room}/robots", headers=ADMIN,
                  json={"name": name, "connection": "SRS", "fixed": "C0X", "site": [*s, 0],
                        "q": [0] * 6})
    assert r.status_code == 200, r.text
    return r.json()["id"], r.json()["token"]


def wa_boxes_after(walk: dict[str, object]) -> list[list[int]]:
    """The robot's boxes after the walk, from the plan's last move's end pose (its joints) by
    the model: the same as the room state."""
    from roombots.room.fleet import robot_boxes

    steps = walk["steps"]
    assert isinstance(steps, list)
    moves = [s for s in steps if s["kind"] == "move"]
    last = moves[-1]
    b = robot_boxes(last["fixed"], last["site"], last["path"][-1], "SRS")
    return sorted(b.tolist())


def test_room_robots_tokens_walk_wait_progress(http: httpx.Client,
                                               rooms_server: tuple[LiveServer, Path]) -> None:
    assert http.put("/v1/rooms/lab", json={"preset": "furniture-8x8x4"}).status_code == 401
    r = http.put("/v1/rooms/lab", headers=ADMIN, json={"preset": "furniture-8x8x4"})
    assert r.status_code == 200 and r.json()["version"] == 1, r.text
    assert http.post("/v1/rooms/lab/robots", json={"name": "x", "site": [*site(1, 1), 0]}
                     ).status_code == 401
    a, ta = add(http, "lab", "a", site(3, 3))
    b, tb = add(http, "lab", "b", site(1, 1))
    # two robots cannot stand in one box
    r = http.post("/v1/rooms/lab/robots", headers=ADMIN,
                  json={"name": "c", "site": [*site(3, 3), 0]})
    assert r.status_code == 409 and "meet robots [1]" in r.json()["detail"].replace(
        f"[{a}]", "[1]")
    # reading: the admin token or a robot's token
    assert http.get("/v1/rooms/lab").status_code == 401
    state = http.get("/v1/rooms/lab", headers=bearer(tb)).json()
    assert [x["name"] for x in state["robots"]] == ["a", "b"]
    assert state["robots"][0]["boxes"] == [[3, 3, k] for k in range(1, 5)]
    assert state["reservations"] == []
    # walking needs the robot's own token
    walk = {"goal": {"site": site(5, 3)}}
    assert post_walk(http, f"/v1/rooms/lab/robots/{a}/walk", json=walk).status_code == 401
    assert post_walk(http, f"/v1/rooms/lab/robots/{a}/walk", json=walk,
                     headers=bearer("nope")).status_code == 401
    assert post_walk(http, f"/v1/rooms/lab/robots/{a}/walk", json=walk,
                     headers=bearer(tb)).status_code == 403
    r = post_walk(http, f"/v1/rooms/lab/robots/{a}/walk", json=walk, headers=bearer(ta))
    assert r.status_code == 200, r.text
    wa = r.json()
    assert wa["status"] == "found" and wa["reservation"] is not None
    kinds = [s["kind"] for s in wa["steps"]]
    assert kinds[-1] == "lock" and "move" in kinds
    reserved = {tuple(x) for x in wa["reservation"]["boxes"]}
    for s in wa["steps"]:
        if s["kind"] == "move":
            assert {tuple(x) for x in s["cloud"]} <= reserved
    assert wa["reservation"]["steps"] == [0, len(wa["steps"])]
    # b's way to a's start site is through a's reservation: wait for a
    r = post_walk(http, f"/v1/rooms/lab/robots/{b}/walk", json={"goal": {"site": site(3, 3)}},
                  headers=bearer(tb))
    assert r.status_code == 200, r.text
    assert r.json()["status"] == "wait" and r.json()["waiting_for"] == [a]
    assert r.json()["reservation"] is None
    # progress: only a's token, in order
    assert http.post(f"/v1/rooms/lab/robots/{a}/progress", json={"step": 0, "status": "done"},
                     headers=bearer(tb)).status_code == 403
    assert http.post(f"/v1/rooms/lab/robots/{a}/progress", json={"step": 1, "status": "done"},
                     headers=bearer(ta)).status_code == 409
    for i in range(len(wa["steps"])):
        r = http.post(f"/v1/rooms/lab/robots/{a}/progress",
                      json={"step": i, "status": "done"}, headers=bearer(ta))
        assert r.status_code == 200, r.text
    assert r.json()["state"] == "idle" and r.json()["reservation"] is None
    state = http.get("/v1/rooms/lab", headers=ADMIN).json()
    assert state["reservations"] == []
    ra = state["robots"][0]
    assert wa["steps"][-1]["site"][:6] == site(5, 3)  # the walk ends locked on the goal
    assert ra["boxes"] == wa_boxes_after(wa) and ra["boxes"] != [[3, 3, k] for k in range(1, 5)]
    # a now lies across (2..5, 3, 1), over b's first goal: b goes elsewhere
    r = post_walk(http, f"/v1/rooms/lab/robots/{b}/walk", json={"goal": {"site": site(3, 1)},
                                                          "horizon": 2}, headers=bearer(tb))
    assert r.status_code == 200, r.text
    wb = r.json()
    assert wb["status"] == "found" and wb["reservation"]["steps"] == [0, 2]
    # events: JSON and SSE
    evs = http.get("/v1/rooms/lab/events", params={"format": "json"}, headers=ADMIN).json()[
        "events"]
    names = [e["kind"] for e in evs]
    assert names[0] == "room" and "wait" in names and names.count("reservation") >= 3
    assert replay_events(evs) == []
    with http.stream("GET", "/v1/rooms/lab/events", params={"once": "true", "after": evs[-3][
            "seq"]}, headers=bearer(ta)) as s:
        assert s.headers["content-type"].startswith("text/event-stream")
        text = "".join(s.iter_text())
    assert text.count("event: ") == 2 and f"id: {evs[-1]['seq']}" in text
    # lease: b stops reporting -> stale, boxes kept; an admin clears it
    time.sleep(3.3)
    state = http.get("/v1/rooms/lab", headers=ADMIN).json()
    assert state["robots"][1]["state"] == "stale"
    assert state["reservations"][0]["state"] == "stale"
    r = post_walk(http, f"/v1/rooms/lab/robots/{b}/walk", json={"goal": {"site": site(3, 3)}},
                  headers=bearer(tb))
    assert r.status_code == 409 and "stale" in r.json()["detail"]
    assert http.post(f"/v1/rooms/lab/robots/{b}/clear", headers=bearer(tb)).status_code == 401
    r = http.post(f"/v1/rooms/lab/robots/{b}/clear", headers=ADMIN)
    assert r.status_code == 200, r.text
    state = http.get("/v1/rooms/lab", headers=ADMIN).json()
    assert state["reservations"] == [] and state["robots"][1]["state"] == "idle"
    # the database file is the state: another reader sees the same
    w = World(rooms_server[1])
    assert [r.state for r in w.snapshot("lab").robots] == ["idle", "idle"]
    w.close()


def test_bad_input_is_422_and_unknown_is_404(http: httpx.Client) -> None:
    r = http.put("/v1/rooms/bad", headers=ADMIN, json={"shape": [300, 2, 2], "solid": []})
    assert r.status_code == 422 and "shape" in r.json()["detail"]
    assert http.get("/v1/rooms/none", headers=ADMIN).status_code == 404
    http.put("/v1/rooms/small", headers=ADMIN, json={"preset": "furniture-8x8x4"})
    r = http.post("/v1/rooms/small/robots", headers=ADMIN,
                  json={"name": "x", "site": [3, 3, 3, 0, 0, -1, 0]})
    assert r.status_code == 422 and "not a site" in r.json()["detail"]
    rid, tok = add(http, "small", "y", site(2, 2))
    r = post_walk(http, f"/v1/rooms/small/robots/{rid}/walk", headers=bearer(tok),
                  json={"goal": {"site": [1, 2, 3]}})
    assert r.status_code == 422 and "goal.site" in r.json()["detail"]
    r = http.post(f"/v1/rooms/small/robots/{rid}/progress", headers=bearer(tok),
                  json={"step": 0, "status": "maybe"})
    assert r.status_code == 422
    r = http.post(f"/v1/rooms/small/robots/{rid}/progress", headers=bearer(tok),
                  json={"step": 0, "status": "done"})
    assert r.status_code == 409 and "no active reservation" in r.json()["detail"]




def test_walk_requests_bounded_or_not(tmp_path_factory: pytest.TempPathFactory) -> None:
    """``ROOMBOTS_FLEET_REQUEST_MS``: with 0 every walk request plans to the end (never
    ``planning``); bounded, a ``planning`` answer reserves nothing and says when to ask
    again, and asking again reaches the same walk as the unbounded server."""
    db = full_srs_db(tmp_path_factory)
    answers = {}
    for ms in (0.0, 0.001):
        world = tmp_path_factory.mktemp("world") / "world.sqlite"
        srv = start_server(ServerSettings(db=db, world_db=world, token="admin-secret",
                                          preload=False, fleet_request_ms=ms))
        try:
            with httpx.Client(base_url=srv.url, timeout=120) as c:
                c.put("/v1/rooms/far", headers=ADMIN, json={"preset": "furniture-8x8x4"})
                rid, tok = add(c, "far", "a", site(1, 1))
                body = {"goal": {"site": site(6, 6)}}
                url = f"/v1/rooms/far/robots/{rid}/walk"
                first = c.post(url, headers=bearer(tok), json=body).json()
                if ms == 0.0:
                    assert first["status"] == "found" and first["retry_after_ms"] is None
                elif first["status"] == "planning":
                    assert first["steps"] == [] and first["reservation"] is None
                    assert first["retry_after_ms"] > 0 and "ask again" in first["reason"]
                r = post_walk(c, url, headers=bearer(tok), json=body)
                assert r.status_code == 200 and r.json()["status"] == "found", r.text
                answers[ms] = [(s["kind"], s.get("q")) for s in r.json()["steps"]]
        finally:
            srv.stop()
    assert answers[0.0] == answers[0.001]
