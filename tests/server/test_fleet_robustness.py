"""Fleet protocol robustness over real HTTP (issue 15 follow-up), on the full SRS database:
a goal another robot takes is ``goal_occupied`` / ``wait``, never ``invalid_goal``; waiting
robots get a ``wake`` event; progress reports are idempotent (also after a SIGKILL between
the commit and the answer); heartbeats keep a robot's lease."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from db.world import World
from roombots.room.reservations import replay_events
from server.settings import ServerSettings
from tests.roombots.room.test_walk import full_srs_db
from tests.server.conftest import LiveServer, free_port, post_walk, start_server

ADMIN = {"Authorization": "Bearer admin-secret"}


def site(i: int, j: int, r: int | None = None) -> list[int]:
    return [i, j, 1, 0, 0, -1] + ([] if r is None else [r])


def bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


@pytest.fixture(scope="module")
def srs_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return full_srs_db(tmp_path_factory)


@pytest.fixture(scope="module")
def server(srs_db: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    world = tmp_path_factory.mktemp("world") / "world.sqlite"
    srv = start_server(ServerSettings(db=srs_db, world_db=world, token="admin-secret",
                                      preload=False, lease_s=3.0))
    try:
        yield srv
    finally:
        srv.stop()


@pytest.fixture()
def http(server: LiveServer) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=server.url, timeout=120) as c:
        yield c


def room_with(http: httpx.Client, room: str, *robots: tuple[str, list[int]],
              headers: dict[str, str] = ADMIN) -> list[tuple[int, dict[str, str]]]:
    r = http.put(f"/v1/rooms/{room}", headers=headers, json={"preset": "furniture-8x8x4"})
    assert r.status_code == 200, r.text
    out = []
    for name, s in robots:
        r = http.post(f"/v1/rooms/{room}/robots", headers=headers,
                      json={"name": name, "site": [*s, 0]})
        assert r.status_code == 200, r.text
        out.append((r.json()["id"], bearer(r.json()["token"])))
    return out


def test_a_goal_another_robot_takes_is_never_invalid_goal(http: httpx.Client) -> None:
    (a, ta), (b, tb) = room_with(http, "occ", ("a", site(3, 3)), ("b", site(1, 1)))
    # a stands on b's goal site holding no reservation: goal_occupied, naming a
    r = post_walk(http, f"/v1/rooms/occ/robots/{b}/walk", headers=tb,
                  json={"goal": {"site": site(3, 3)}})
    assert r.status_code == 200, r.text
    ans = r.json()
    assert ans["status"] == "goal_occupied" and ans["waiting_for"] == [a], ans
    assert "solid" not in ans["reason"] and "standing" in ans["reason"], ans
    assert ans["reservation"] is None
    # the robot's own boxes never block it: its own site is no invalid goal
    r = post_walk(http, f"/v1/rooms/occ/robots/{b}/walk", headers=tb,
                  json={"goal": {"site": site(1, 1, 0)}})
    assert r.status_code == 200 and r.json()["status"] == "found", r.text
    # a moves off (reserved): b's goal is then a wait for a, and a's progress wakes b
    r = post_walk(http, f"/v1/rooms/occ/robots/{a}/walk", headers=ta,
                  json={"goal": {"site": site(5, 3)}})
    wa = r.json()
    assert wa["status"] == "found", r.text
    r = post_walk(http, f"/v1/rooms/occ/robots/{b}/walk", headers=tb,
                  json={"goal": {"site": site(3, 3)}})
    assert r.status_code == 200, r.text
    assert r.json()["status"] == "wait" and r.json()["waiting_for"] == [a], r.json()
    last = http.get("/v1/rooms/occ", headers=tb).json()["last_event"]
    r = http.post(f"/v1/rooms/occ/robots/{a}/progress", headers=ta,
                  json={"step": 0, "status": "done"})
    assert r.status_code == 200, r.text
    with http.stream("GET", "/v1/rooms/occ/events", headers=tb,
                     params={"once": "true", "after": last}) as s:
        text = "".join(s.iter_text())
    assert "event: wake" in text and f'"waiting":[{b}]' in text, text
    for i in range(1, len(wa["steps"])):
        r = http.post(f"/v1/rooms/occ/robots/{a}/progress", headers=ta,
                      json={"step": i, "status": "done"})
        assert r.status_code == 200, r.text
    # a now lies across (2..5, 3, 1), still over b's goal, parked: goal_occupied again
    r = post_walk(http, f"/v1/rooms/occ/robots/{b}/walk", headers=tb,
                  json={"goal": {"site": site(3, 3)}})
    assert r.json()["status"] == "goal_occupied" and r.json()["waiting_for"] == [a], r.text
    evs = http.get("/v1/rooms/occ/events", headers=ADMIN, params={"format": "json"}).json()
    assert replay_events(evs["events"]) == []


def test_progress_reports_are_idempotent(http: httpx.Client) -> None:
    ((a, ta),) = room_with(http, "idem", ("a", site(3, 3)))
    wa = post_walk(http, f"/v1/rooms/idem/robots/{a}/walk", headers=ta,
                   json={"goal": {"site": site(5, 3)}}).json()
    assert wa["status"] == "found"
    first = http.post(f"/v1/rooms/idem/robots/{a}/progress", headers=ta,
                      json={"step": 0, "status": "done"})
    assert first.status_code == 200 and first.json()["repeated"] is False
    before = http.get("/v1/rooms/idem", headers=ADMIN).json()
    again = http.post(f"/v1/rooms/idem/robots/{a}/progress", headers=ta,
                      json={"step": 0, "status": "done", "plan": wa["plan"]})
    assert again.status_code == 200
    assert again.json() == {**first.json(), "repeated": True}
    after = http.get("/v1/rooms/idem", headers=ADMIN).json()
    assert {k: v for k, v in after.items() if k != "time"} == {
        k: v for k, v in before.items() if k != "time"}  # no event, nothing changed
    r = http.post(f"/v1/rooms/idem/robots/{a}/progress", headers=ta,
                  json={"step": 0, "status": "failed"})
    assert r.status_code == 409 and "already reported done" in r.json()["detail"], r.text
    r = http.post(f"/v1/rooms/idem/robots/{a}/progress", headers=ta,
                  json={"step": 0, "status": "done", "plan": wa["plan"] + 100})
    assert r.status_code == 409 and "plan" in r.json()["detail"], r.text


def test_heartbeat_renews_the_lease_and_needs_the_robots_token(http: httpx.Client) -> None:
    (a, ta), (_, tb) = room_with(http, "beat", ("a", site(3, 3)), ("b", site(1, 1)))
    assert http.post(f"/v1/rooms/beat/robots/{a}/heartbeat").status_code == 401
    assert http.post(f"/v1/rooms/beat/robots/{a}/heartbeat", headers=tb).status_code == 403
    assert http.post("/v1/rooms/beat/robots/999999/heartbeat", headers=ta).status_code == 404
    r = http.post(f"/v1/rooms/beat/robots/{a}/heartbeat", headers=ta)
    assert r.status_code == 200 and r.json()["expires_at"] is None, r.text
    wa = post_walk(http, f"/v1/rooms/beat/robots/{a}/walk", headers=ta,
                   json={"goal": {"site": site(5, 3)}}).json()
    assert wa["status"] == "found"
    for _ in range(5):  # 5 s of a long step with the 3 s lease, a heartbeat each second
        time.sleep(1.0)
        r = http.post(f"/v1/rooms/beat/robots/{a}/heartbeat", headers=ta)
        assert r.status_code == 200 and r.json()["state"] == "moving", r.text
        assert r.json()["lease_s"] == 3.0 and r.json()["expires_at"] > time.time()
        state = http.get("/v1/rooms/beat", headers=tb).json()
        assert state["robots"][0]["state"] == "moving"
    r = http.post(f"/v1/rooms/beat/robots/{a}/progress", headers=ta,
                  json={"step": 0, "status": "done"})
    assert r.status_code == 200, r.text
    time.sleep(3.3)  # silent past its lease: b's read finds it stale, a's heartbeat is a 409
    assert http.get("/v1/rooms/beat", headers=tb).json()["robots"][0]["state"] == "stale"
    r = http.post(f"/v1/rooms/beat/robots/{a}/heartbeat", headers=ta)
    assert r.status_code == 409 and "stale" in r.json()["detail"], r.text


# --- SIGKILL between the commit and the answer ------------------------------------------------


def serve(db: Path, world: Path, port: int) -> subprocess.Popen[bytes]:
    env = {**os.environ, "ROOMBOTS_PRELOAD": "false", "ROOMBOTS_TOKEN": "admin-secret",
           "ROOMBOTS_LEASE_S": "600"}
    proc = subprocess.Popen([sys.executable, "-m", "cli", "serve", "--db", str(db),
                             "--world", str(world), "--port", str(port), "--no-viewer"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=2).status_code == 200:
                return proc
        except httpx.HTTPError:
            time.sleep(0.2)
    proc.kill()
    proc.wait(timeout=30)
    raise RuntimeError("roombots serve did not start")


def test_a_resend_after_a_sigkill_between_commit_and_answer(srs_db: Path,
                                                            tmp_path: Path) -> None:
    """The server committed a report and was killed before answering: the report's
    transaction is made here on the world file (what the killed server had committed), the
    server is SIGKILLed and restarted, and the robot resends: 200, ``repeated``, the same
    state, no second event."""
    world = tmp_path / "world.sqlite"
    port = free_port()
    proc = serve(srs_db, world, port)
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=120) as c:
            ((a, ta),) = room_with(c, "lab", ("a", site(3, 3)))
            wa = post_walk(c, f"/v1/rooms/lab/robots/{a}/walk", headers=ta,
                        json={"goal": {"site": site(5, 3)}}).json()
            assert wa["status"] == "found"
            w = World(world, lease_s=600)
            committed = w.progress("lab", a, 0, "done")  # committed; the answer is lost
            n_events = len(w.all_events())
            w.close()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
        proc = serve(srs_db, world, port)
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=120) as c:
            r = c.post(f"/v1/rooms/lab/robots/{a}/progress", headers=ta,
                       json={"step": 0, "status": "done"})
            assert r.status_code == 200, r.text
            ans = r.json()
            assert ans["repeated"] is True and ans["state"] == committed["state"]
            assert ans["reservation"]["id"] == committed["reservation"]["id"]
            assert ans["reservation"]["steps"] == committed["reservation"]["steps"]
            assert len(ans["reservation"]["boxes"]) == len(committed["reservation"]["boxes"])
            # and the plan goes on from step 1
            r = c.post(f"/v1/rooms/lab/robots/{a}/progress", headers=ta,
                       json={"step": 1, "status": "done"})
            assert r.status_code == 200 and r.json()["repeated"] is False, r.text
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    w = World(world)
    events = w.all_events()
    assert len(events) > n_events and replay_events(events) == []
    assert sum(e["kind"] == "robot" and e["data"].get("step") == 0 for e in events) == 1
    w.close()
