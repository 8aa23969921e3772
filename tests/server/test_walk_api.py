"""POST /v1/walk through real HTTP on a full SRS database (built once per test process, shared
with tests/roombots/room/test_walk.py): a walk with root swaps, its program run by
POST /v1/programs in the room with no issue, the statuses, and the 422s naming the field."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest

from roombots.room.builders import bridge_8x6x4
from roombots.room.walk import shell_boxes
from server.settings import ServerSettings
from tests.roombots.room.test_walk import full_srs_db
from tests.server.conftest import start_server


@pytest.fixture(scope="module")
def walk_client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[httpx.Client]:
    db: Path = full_srs_db(tmp_path_factory)
    srv = start_server(ServerSettings(db=db, max_body_bytes=2_000_000))
    try:
        with httpx.Client(base_url=srv.url, timeout=120) as c:
            yield c
    finally:
        srv.stop()


ROOM = bridge_8x6x4().to_json()
BODY = {"connection": "SRS", "units": "move", "room": ROOM,
        "start": {"fixed": "C0X", "site": [1, 2, 1, 0, 0, -1, 0], "q": [0, 0, 1, 1, 0, 0]},
        "goal": {"site": [6, 2, 1, 0, 0, -1]}}


def _with(**changes: object) -> dict[str, object]:
    body: dict[str, object] = {k: (dict(v) if isinstance(v, dict) else v)
                               for k, v in BODY.items()}
    for path, value in changes.items():
        parts = path.split("__")
        d = body
        for p in parts[:-1]:
            d = d[p]  # type: ignore[assignment]
        d[parts[-1]] = value  # type: ignore[index]
    return body


def test_walk_found_and_its_program_runs_clean(walk_client: httpx.Client) -> None:
    r = walk_client.post("/v1/walk", json=BODY)
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["status"] == "found" and out["verified"] and out["optimal"]
    assert out["unlocks"] >= 2 and out["locks"] == out["unlocks"] + 1
    kinds = [s["kind"] for s in out["steps"]]
    assert kinds[0] == "move" and kinds[-1] == "lock"
    room = bridge_8x6x4()
    for s in out["steps"]:
        if s["kind"] == "move":
            assert s["path"][0] == (BODY["start"]["q"] if s is out["steps"][0]  # type: ignore[index]
                                    else s["path"][0])
            c = np.asarray(s["cloud"])
            assert not room.is_solid(c).any()  # room boxes, none solid, all inside
            assert s["fixed"] in ("C0X", "C3X") and len(s["site"]) == 7
        elif s["kind"] == "lock":
            assert room.is_site(s["site"])
    # the program, run by the supervisor with the room (and its shell) in the program frame
    frame = out["program_frame"]
    rot, shift = np.asarray(frame["rotation"]), np.asarray(frame["shift"])
    world = np.concatenate([room.solid_boxes(), shell_boxes(room)])
    occ = (world - shift) @ rot  # room box -> program frame box
    p = walk_client.post("/v1/programs", json={
        "connection": "SRS", "units": "move", "text": out["program"],
        "occupancy": {"boxes": occ.tolist()}, "q_start": BODY["start"]["q"]})  # type: ignore[index]
    assert p.status_code == 200, p.text
    run = p.json()
    assert run["ok"] and run["free"] and run["issues"] == []
    assert sum(e["locked"] for e in run["locks"]) == out["locks"]
    # rad units: the same walk
    rr = walk_client.post("/v1/walk", json=_with(units="rad", start__q=[
        0, 0, 2.0943951023931953, 2.0943951023931953, 0, 0]))
    assert rr.json()["duration_s"] == pytest.approx(out["duration_s"])


def test_room_as_bitsets(walk_client: httpx.Client) -> None:
    room = bridge_8x6x4().to_json(bits=True)
    r = walk_client.post("/v1/walk", json=_with(room={"shape": room["shape"],
                                                       "solid": room["solid"],
                                                       "sites": room["sites"]}))
    assert r.status_code == 200 and r.json()["status"] == "found"


def test_statuses(walk_client: httpx.Client) -> None:
    no = walk_client.post("/v1/walk", json=_with(
        start={"fixed": "C0X", "site": [1, 5, 1, 0, 0, -1, 0], "q": [0] * 6},
        goal={"site": [2, 2, 1, 0, 0, -1]}))
    assert no.status_code == 200 and no.json()["status"] == "no_path"
    bad_q = walk_client.post("/v1/walk", json=_with(
        start={"fixed": "C0X", "site": [1, 2, 1, 0, 0, -1, 0], "q": [0.5, 0, 0, 0, 0, 0]}))
    assert bad_q.json()["status"] == "invalid_start"
    assert "not a milestone" in bad_q.json()["reason"]
    goal_q = walk_client.post("/v1/walk", json=_with(
        goal={"site": [6, 2, 1, 0, 0, -1], "q": [0.5, 0, 0, 0, 0, 0]}))
    assert goal_q.json()["status"] == "invalid_goal"
    lim = walk_client.post("/v1/walk", json=_with(max_expansions=1))
    assert lim.json()["status"] == "limit_reached"
    best = walk_client.post("/v1/walk", json=BODY).json()
    capped = walk_client.post("/v1/walk", json=_with(max_cost_s=best["cost_s"])).json()
    assert capped["status"] == "cost_limit" and "max_cost_s" in capped["reason"]
    assert capped["steps"] == []
    above = walk_client.post("/v1/walk", json=_with(max_cost_s=best["cost_s"] + 1e-6)).json()
    assert above["status"] == "found" and above["cost_s"] == pytest.approx(best["cost_s"])
    c3x = walk_client.post("/v1/walk", json=_with(
        start={"fixed": "C3X", "site": [1, 2, 1, 0, 0, -1, 0], "q": [0, 0, 1, 1, 0, 0][::-1]},
        goal={"site": [6, 3, 1, 0, 0, -1]}))
    out = c3x.json()
    assert out["status"] == "found" and out["steps"][0]["fixed"] == "C3X"


@pytest.mark.parametrize(("change", "field"), [
    ({"start__site": [1, 2, 2, 0, 0, -1, 0]}, "start.site"),
    ({"start__site": [1, 2, 1, 0, 0, 0, 0]}, "start.site"),
    ({"goal__site": [1, 2, 3, 0, 0, -1]}, "goal.site"),
    ({"goal__site": [9, 2, 1, 0, 0, -1]}, "goal.site"),
    ({"room__shape": [300, 2, 2]}, "room.shape"),
    ({"room__shape": [128, 128, 64]}, "room.shape"),
    ({"room__solid": [[0, 0, 9]]}, "room.solid[0]"),
    ({"room__solid": "00ff"}, "room.solid"),
    ({"room__sites": [[0, 0, 3]]}, "room.sites"),
    ({"start__q": [0, 0, 1, 1, 0]}, "q"),
    ({"start__q": [0, 0, 1, 1, 0, 1e9]}, "q"),
    ({"max_cost_s": 0}, "max_cost_s"),
    ({"max_cost_s": -3.5}, "max_cost_s"),
    ({"max_cost_s": True}, "max_cost_s"),
    ({"max_ms": "500"}, "max_ms"),
    ({"max_expansions": 2.5}, "max_expansions"),
])
def test_422_names_the_field(walk_client: httpx.Client, change: dict[str, object],
                             field: str) -> None:
    r = walk_client.post("/v1/walk", json=_with(**change))
    assert r.status_code == 422, r.text
    assert field in r.text


def test_malformed_room_object(walk_client: httpx.Client) -> None:
    r = walk_client.post("/v1/walk", json=_with(room={"shape": [8, 6, 5]}))
    assert r.status_code == 422 and "solid" in r.text
    r = walk_client.post("/v1/walk", json=_with(room={**ROOM, "extra": 1}))
    assert r.status_code == 422 and "extra" in r.text
