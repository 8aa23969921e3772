"""The plate relay over real HTTP: a room with a floor of sites, 3 metamodules, a plate at
one end; POST .../tasks/relay, every step reported done with each robot's own token, the next
leg granted by the progress report that ends the leg before (no advance); the plate ends at
``to`` with its pose persisted, the reservations never overlap (the event-log replay) and
every step's clouds are free; cancel and a failed step end a task cleanly."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest

from db.relay import plate_pose
from db.world import World
from roombots.room.builders import floor
from roombots.room.relay import spot_boxes
from roombots.room.reservations import box_keys, replay_events
from roombots.room.room import Room
from server.settings import ServerSettings
from tests.roombots.room.test_walk import full_srs_db
from tests.server.conftest import LiveServer, free_port, start_server

ADMIN = {"Authorization": "Bearer admin-secret"}
ROOM = floor(Room.empty((14, 13, 6)))
STANDS = [(4, 3, 0), (4, 8, 1), (9, 8, 2)]
"""(i, j, roll) of the three robots' floor sites (C0X held, at home)."""
PLATE_AT: list[float] = [6, 3, 1]
TO: list[float] = [9, 5.5, 1]


@pytest.fixture(scope="module")
def relay_server(tmp_path_factory: pytest.TempPathFactory, db_path: Path
                 ) -> Iterator[tuple[LiveServer, Path]]:
    world = tmp_path_factory.mktemp("relay-world") / "world.sqlite"
    srv = start_server(ServerSettings(db=db_path, world_db=world, token="admin-secret",
                                      preload=False, lease_s=120.0))
    try:
        yield srv, world
    finally:
        srv.stop()


@pytest.fixture()
def http(relay_server: tuple[LiveServer, Path]) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=relay_server[0].url, timeout=300) as c:
        yield c


def setup_room(http: httpx.Client, name: str, room: Room = ROOM,
               stands: list[tuple[int, int, int]] = STANDS, plate_at: list[float] | None = None
               ) -> tuple[dict[int, str], int]:
    r = http.put(f"/v1/rooms/{name}", headers=ADMIN, json=room.to_json(bits=True))
    assert r.status_code == 200, r.text
    tokens = {}
    for n, (i, j, roll) in enumerate(stands):
        r = http.post(f"/v1/rooms/{name}/robots", headers=ADMIN, json={
            "name": f"m{n}", "connection": "SRS", "fixed": "C0X",
            "site": [i, j, 1, 0, 0, -1, roll], "q": [0] * 6})
        assert r.status_code == 200, r.text
        tokens[r.json()["id"]] = r.json()["token"]
    at = PLATE_AT if plate_at is None else plate_at
    boxes = spot_boxes(tuple(float(v) for v in at), room).tolist()  # type: ignore[arg-type]
    r = http.post(f"/v1/rooms/{name}/plates", headers=ADMIN, json={"name": "p", "boxes": boxes})
    assert r.status_code == 200, r.text
    return tokens, r.json()["id"]


def test_relay_three_metamodules(http: httpx.Client, relay_server: tuple[LiveServer, Path]
                                 ) -> None:
    tokens, plate = setup_room(http, "relay3")
    ids = sorted(tokens)
    chain = run_relay(http, relay_server[1], "relay3", ROOM, tokens, plate, PLATE_AT, TO)
    assert chain == ids


def run_relay(http: httpx.Client, world_path: Path, name: str, room: Room,
              tokens: dict[int, str], plate: int, plate_at: list[float], to: list[float]
              ) -> list[int]:
    """Plan (dry run), start, report every step (each leg's last step done grants the next
    leg: no advance), check it all; the chain's robots, one per leg."""
    TO = to
    ROOM = room
    dry = http.post(f"/v1/rooms/{name}/tasks/relay", headers=ADMIN,
                    json={"plate": plate, "to": {"at": TO}, "dry_run": True})
    assert dry.status_code == 200, dry.text
    d = dry.json()
    assert d["status"] == "planned" and d["task"] is None, d
    assert d["start"] == plate_at and d["to"] == TO
    assert http.get(f"/v1/rooms/{name}", headers=ADMIN).json()["reservations"] == []

    r = http.post(f"/v1/rooms/{name}/tasks/relay", headers=ADMIN,
                  json={"plate": plate, "to": {"at": TO}})
    assert r.status_code == 200, r.text
    ans = r.json()
    assert ans["status"] == "started" and ans["chain"] == d["chain"]
    assert ans["reservation"]["robot"] == ans["chain"][0]
    task = ans["task"]
    # A second relay of the same plate while it runs is refused.
    again = http.post(f"/v1/rooms/{name}/tasks/relay", headers=ADMIN,
                      json={"plate": plate, "to": {"at": TO}})
    assert again.status_code == 409, again.text
    solid = ROOM.solid
    for k, leg in enumerate(ans["legs"]):
        rid = leg["robot"]
        got = http.get(f"/v1/rooms/{name}/tasks/relay/{task}", headers=ADMIN).json()
        assert got["state"] == "running" and got["leg"] == k and got["plans"][k] is not None
        assert got["plans"][k + 1:] == [None] * (len(ans["legs"]) - k - 1)
        grabbed = released = False
        for i, st in enumerate(leg["steps"]):
            state = http.get(f"/v1/rooms/{name}", headers=ADMIN).json()
            # The step's clouds are free: in the room, out of its solid boxes, of the other
            # robots where they stand and of the other robots' reservations.
            cloud = np.asarray(st.get("cloud", []), dtype=np.int64).reshape(-1, 3)
            assert ROOM.contains(cloud).all() and not solid[tuple(cloud.T)].any()
            mine = {tuple(b) for b in cloud.tolist()}
            for rob in state["robots"]:
                if rob["id"] != rid:
                    assert not mine & {tuple(b) for b in rob["boxes"]}, (k, i, rob["id"])
            for res in state["reservations"]:
                if res["robot"] != rid:
                    assert not mine & {tuple(b) for b in res["boxes"]}
                else:
                    assert mine <= {tuple(b) for b in res["boxes"]}, (k, i)
            p = http.post(f"/v1/rooms/{name}/robots/{rid}/progress",
                          headers={"Authorization": f"Bearer {tokens[rid]}"},
                          json={"step": i, "status": "done"})
            assert p.status_code == 200, p.text
            plates = http.get(f"/v1/rooms/{name}", headers=ADMIN).json()["plates"]
            (pl,) = [x for x in plates if x["id"] == plate]
            if st["kind"] == "grab":
                grabbed = True
                assert pl["state"] == "carried" and pl["carrier"] == rid and pl["boxes"] == []
            if st["kind"] == "release":
                released = True
                assert pl["state"] == "lying"
                assert sorted(pl["boxes"]) == spot_boxes(tuple(leg["put"]), ROOM).tolist()
        assert grabbed and released
        assert p.json()["plan_done"] is True
    got = http.get(f"/v1/rooms/{name}/tasks/relay/{task}", headers=ADMIN).json()
    assert got["state"] == "done", got  # the last step done ended the task
    done = http.post(f"/v1/rooms/{name}/tasks/relay/{task}/advance", headers=ADMIN)
    assert done.status_code == 200 and done.json()["status"] == "done", done.text
    state = http.get(f"/v1/rooms/{name}", headers=ADMIN).json()
    (pl,) = [x for x in state["plates"] if x["id"] == plate]
    assert pl["state"] == "lying" and pl["carrier"] is None
    assert sorted(pl["boxes"]) == spot_boxes(tuple(TO), ROOM).tolist()  # type: ignore[arg-type]
    assert state["reservations"] == []
    assert all(rob["state"] == "idle" and rob["q"] == [0.0] * 6 for rob in state["robots"])
    got = http.get(f"/v1/rooms/{name}/tasks/relay/{task}", headers=ADMIN).json()
    assert got["state"] == "done" and got["chain"] == ans["chain"] and None not in got["plans"]
    world = World(world_path)
    try:
        pose, pstate, pboxes = plate_pose(world, name, plate)
        assert pose == {"at": TO, "roll": 0} and pstate == "lying"
        assert pboxes == frozenset(box_keys(spot_boxes(tuple(TO), ROOM),  # type: ignore[arg-type]
                                            ROOM.shape))
        events = world.all_events()
        assert replay_events(events) == []
        kinds = [e["kind"] for e in events if e["room"] == name]
        assert kinds.count("relay") >= 1 + len(ans["legs"]) + 1  # created, each leg, done
    finally:
        world.close()
    ev = http.get(f"/v1/rooms/{name}/events", headers=ADMIN,
                  params={"after": 0, "format": "json"})
    assert ev.status_code == 200
    streamed = {e["kind"] for e in ev.json()["events"]}
    assert {"relay", "plate", "reservation", "robot"} <= streamed
    relays = [e["data"] for e in ev.json()["events"] if e["kind"] == "relay"
              and e["data"]["task"] == task]
    assert [e["state"] for e in relays] == ["running"] + ["granted"] * len(ans["legs"]) + [
        "done"]
    assert all(e["auto"] for e in relays[2:-1])
    return list(ans["chain"])


LONG_ROOM = floor(Room.empty((10, 20, 6)))
LONG_STANDS = [(4, 4, 1), (4, 9, 1), (4, 14, 1)]
"""Three metamodules 5 boxes apart along y, each turned to roll 1 (its root x axis along -y)."""


@pytest.fixture(scope="module")
def full_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[LiveServer, Path]]:
    """A server on the full SRS database (the turns between legs are walks)."""
    world = tmp_path_factory.mktemp("relay-long") / "world.sqlite"
    srv = start_server(ServerSettings(db=full_srs_db(tmp_path_factory), world_db=world,
                                      token="admin-secret", preload=False, lease_s=600.0))
    try:
        yield srv, world
    finally:
        srv.stop()


def test_relay_three_metamodules_across_1_5_m(full_server: tuple[LiveServer, Path]) -> None:
    """The plate from (4, 1.5) to (4, 16.5): 15 boxes, 1.65 m. Each metamodule does two
    hand-overs, turning on its site (a walk) between them; every step reported over HTTP."""
    with httpx.Client(base_url=full_server[0].url, timeout=600) as http:
        tokens, plate = setup_room(http, "long", LONG_ROOM, LONG_STANDS, [4, 1.5, 1])
        chain = run_relay(http, full_server[1], "long", LONG_ROOM, tokens, plate,
                          [4, 1.5, 1], [4, 16.5, 1])
        ids = sorted(tokens)
        assert chain == [ids[0], ids[0], ids[1], ids[1], ids[2], ids[2]]
        assert (16.5 - 1.5) * 0.11 >= 1.5
        rooms = http.get("/v1/rooms/long", headers=ADMIN).json()
        assert [r["site"][6] for r in rooms["robots"]] == [0, 0, 0]  # each one turned


def test_relay_statuses_and_errors(http: httpx.Client) -> None:
    tokens, plate = setup_room(http, "relayerr")
    ids = sorted(tokens)
    url = "/v1/rooms/relayerr/tasks/relay"
    # No admin token: 401.
    assert http.post(url, json={"plate": plate, "to": {"at": TO}}).status_code == 401
    # A robot's token is not the admin's.
    r = http.post(url, json={"plate": plate, "to": {"at": TO}},
                  headers={"Authorization": f"Bearer {tokens[ids[0]]}"})
    assert r.status_code == 401
    # Unknown plate and room: 404.
    assert http.post(url, headers=ADMIN, json={"plate": 999, "to": {"at": TO}}
                     ).status_code == 404
    assert http.post("/v1/rooms/nosuch/tasks/relay", headers=ADMIN,
                     json={"plate": plate, "to": {"at": TO}}).status_code == 404
    # Bad target: 422 naming the field.
    r = http.post(url, headers=ADMIN, json={"plate": plate, "to": {"at": [1, 2]}})
    assert r.status_code == 422 and "to.at" in r.text
    r = http.post(url, headers=ADMIN, json={"plate": plate, "to": {"at": [1.25, 2, 1]}})
    assert r.status_code == 422 and "to.at" in r.text
    r = http.post(url, headers=ADMIN, json={"plate": plate, "to": {"place": [1, 2, 1]}})
    assert r.status_code == 422
    # Too few robots: only two forced for a three-leg way.
    r = http.post(url, headers=ADMIN, json={"plate": plate, "to": {"at": TO},
                                            "robots": ids[:2], "dry_run": True})
    assert r.status_code == 200 and r.json()["status"] == "no_chain", r.text
    # A target no chain reaches: a gap, said with the nearest spot.
    r = http.post(url, headers=ADMIN, json={"plate": plate, "to": {"at": [2, 11, 1]},
                                            "dry_run": True})
    body = r.json()
    assert body["status"] == "no_chain" and body["why"] in ("gap", "too_few_robots"), body
    assert "boxes" in body["reason"]
    # Outside the room: invalid.
    r = http.post(url, headers=ADMIN, json={"plate": plate, "to": {"at": [20, 1, 1]},
                                            "dry_run": True})
    assert r.json()["status"] == "no_chain" and r.json()["why"] == "invalid"
    # Unknown task: 404.
    assert http.post("/v1/rooms/relayerr/tasks/relay/12345/advance", headers=ADMIN
                     ).status_code == 404
    assert http.get("/v1/rooms/relayerr/tasks/relay/12345", headers=ADMIN).status_code == 404


def _serve(db: Path, world: Path, port: int) -> subprocess.Popen[bytes]:
    env = {**os.environ, "ROOMBOTS_PRELOAD": "false", "ROOMBOTS_TOKEN": "admin-secret",
           "ROOMBOTS_LEASE_S": "600"}
    proc = subprocess.Popen([sys.executable, "-m", "cli", "serve", "--db", str(db), "--world",
                             str(world), "--port", str(port), "--no-viewer"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=2).status_code == 200:
                return proc
        except httpx.HTTPError:
            time.sleep(0.2)
    proc.kill()
    raise RuntimeError("roombots serve did not start")


def _state(c: httpx.Client, room: str) -> dict[str, object]:
    s = c.get(f"/v1/rooms/{room}", headers=ADMIN).json()
    return {"robots": s["robots"], "plates": s["plates"], "last_event": s["last_event"],
            "reservations": [{k: v for k, v in r.items() if k != "expires_at"}
                             for r in s["reservations"]]}


def test_relay_survives_sigkill(tmp_path: Path, db_path: Path) -> None:
    """SIGKILL a real `roombots serve` twice in the middle of a relay (after the grab of the
    first leg, and after the second leg was granted): the restarted state is what the last
    answers said, and the relay completes with the same tokens and task."""
    world = tmp_path / "world.sqlite"
    port = free_port()
    proc = _serve(db_path, world, port)
    try:
        c = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=300)
        tokens, plate = setup_room(c, "kill")
        ans = c.post("/v1/rooms/kill/tasks/relay", headers=ADMIN,
                     json={"plate": plate, "to": {"at": TO}, "steps": True}).json()
        assert ans["status"] == "started", ans
        task, legs = ans["task"], ans["legs"]
        kills = {(0, [s["kind"] for s in legs[0]["steps"]].index("grab")), (1, -1)}
        for k, leg in enumerate(legs):
            rid = leg["robot"]
            if k > 0:  # granted by the last progress report: advance (a retry) says so
                adv = c.post(f"/v1/rooms/kill/tasks/relay/{task}/advance", headers=ADMIN).json()
                assert adv["status"] == "running" and adv["robot"] == rid, adv
            for i in range(-1, len(leg["steps"])):
                if i >= 0:
                    r = c.post(f"/v1/rooms/kill/robots/{rid}/progress",
                               headers={"Authorization": f"Bearer {tokens[rid]}"},
                               json={"step": i, "status": "done"})
                    assert r.status_code == 200, r.text
                if (k, i) in kills:
                    acked = _state(c, "kill")
                    c.close()
                    proc.send_signal(signal.SIGKILL)
                    proc.wait(timeout=30)
                    proc = _serve(db_path, world, port)
                    c = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=300)
                    assert _state(c, "kill") == acked
                    if i == -1:  # a granted leg not yet started: advance says it runs
                        adv = c.post(f"/v1/rooms/kill/tasks/relay/{task}/advance",
                                     headers=ADMIN).json()
                        assert adv["status"] == "running" and adv["robot"] == rid, adv
        done = c.post(f"/v1/rooms/kill/tasks/relay/{task}/advance", headers=ADMIN).json()
        assert done["status"] == "done", done
        (pl,) = c.get("/v1/rooms/kill", headers=ADMIN).json()["plates"]
        assert pl["state"] == "lying" and sorted(pl["boxes"]) == spot_boxes(
            (9.0, 5.5, 1.0), ROOM).tolist()
        c.close()
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    w = World(world)
    try:
        assert replay_events(w.all_events()) == []
    finally:
        w.close()


def test_relay_cancel_and_failed_over_http(http: httpx.Client) -> None:
    """DELETE (and POST .../cancel) need the admin token; a cancelled task before its first
    step releases the reservation and the plate's claim; a failed step ends a new task
    ``failed`` with the plate carried by its robot, and its reservation kept."""
    tokens, plate = setup_room(http, "relaycancel")
    ids = sorted(tokens)
    ans = http.post("/v1/rooms/relaycancel/tasks/relay", headers=ADMIN,
                    json={"plate": plate, "to": {"at": TO}}).json()
    assert ans["status"] == "started", ans
    task = ans["task"]
    url = f"/v1/rooms/relaycancel/tasks/relay/{task}"
    assert http.delete(url).status_code == 401
    assert http.delete(url, headers={"Authorization": f"Bearer {tokens[ids[0]]}"}
                       ).status_code == 401
    assert http.delete("/v1/rooms/relaycancel/tasks/relay/999", headers=ADMIN
                       ).status_code == 404
    r = http.delete(url, headers=ADMIN)
    assert r.status_code == 200, r.text
    assert r.json()["state"] == "cancelled" and r.json()["carrier"] is None
    assert http.post(url + "/cancel", headers=ADMIN).status_code == 409  # no longer running
    assert http.post(url + "/advance", headers=ADMIN).json()["status"] == "cancelled"
    state = http.get("/v1/rooms/relaycancel", headers=ADMIN).json()
    assert state["reservations"] == []
    (pl,) = state["plates"]
    assert pl["state"] == "lying" and pl["carrier"] is None
    assert http.get(url, headers=ADMIN).json()["state"] == "cancelled"

    ans = http.post("/v1/rooms/relaycancel/tasks/relay", headers=ADMIN,
                    json={"plate": plate, "to": {"at": TO}}).json()
    assert ans["status"] == "started", ans
    task, leg = ans["task"], ans["legs"][0]
    rid, auth = leg["robot"], {"Authorization": f"Bearer {tokens[leg['robot']]}"}
    grab = [st["kind"] for st in leg["steps"]].index("grab")
    for i in range(grab + 1):
        r = http.post(f"/v1/rooms/relaycancel/robots/{rid}/progress", headers=auth,
                      json={"step": i, "status": "done"})
        assert r.status_code == 200, r.text
    r = http.post(f"/v1/rooms/relaycancel/robots/{rid}/progress", headers=auth,
                  json={"step": grab + 1, "status": "failed"})
    assert r.status_code == 200 and r.json()["state"] == "failed", r.text
    got = http.get(f"/v1/rooms/relaycancel/tasks/relay/{task}", headers=ADMIN).json()
    assert got["state"] == "failed"
    state = http.get("/v1/rooms/relaycancel", headers=ADMIN).json()
    (pl,) = state["plates"]
    assert pl["state"] == "carried" and pl["carrier"] == rid
    (res,) = state["reservations"]
    assert res["robot"] == rid
    ev = http.get("/v1/rooms/relaycancel/events", headers=ADMIN,
                  params={"after": 0, "format": "json"}).json()["events"]
    ends = [e["data"] for e in ev if e["kind"] == "relay" and e["data"]["state"] in (
        "failed", "cancelled")]
    assert [e["state"] for e in ends] == ["cancelled", "failed"]
    assert ends[1]["carrier"] == rid and "stays with that robot" in ends[1]["reason"]
