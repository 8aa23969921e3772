"""Kill and restart: a real ``roombots serve`` process is SIGKILLed in the middle of a run
(twice, once with requests in flight); after each restart the world state is what the last
acknowledged answers said, tokens still work, and the event log shows no safety violation."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest

from db.world import World
from roombots.room.reservations import replay_events
from tests.roombots.room.test_walk import full_srs_db
from tests.server.conftest import free_port, post_walk

DB: list[Path] = []
"""The full SRS database the servers of this module serve (set by the fixture below)."""


@pytest.fixture(autouse=True, scope="module")
def _database(tmp_path_factory: pytest.TempPathFactory) -> None:
    DB[:] = [full_srs_db(tmp_path_factory)]


def serve(world: Path, port: int) -> subprocess.Popen[bytes]:
    env = {**os.environ, "ROOMBOTS_PRELOAD": "false", "ROOMBOTS_TOKEN": "adm"}
    proc = subprocess.Popen([sys.executable, "-m", "cli", "serve", "--db", str(DB[0]),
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
    raise RuntimeError("roombots serve did not start")


def kill(proc: subprocess.Popen[bytes]) -> None:
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)


def test_sigkill_loses_no_acknowledged_change(tmp_path: Path) -> None:
    world = tmp_path / "world.sqlite"
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    adm = {"Authorization": "Bearer adm"}
    proc = serve(world, port)
    try:
        c = httpx.Client(base_url=url, timeout=120)
        assert c.put("/v1/rooms/lab", headers=adm, json={"preset": "furniture-8x8x4"}
                     ).status_code == 200
        robots = {}
        for name, s in (("a", [3, 3, 1, 0, 0, -1, 0]), ("b", [1, 1, 1, 0, 0, -1, 0])):
            r = c.post("/v1/rooms/lab/robots", headers=adm, json={"name": name, "site": s})
            assert r.status_code == 200, r.text
            robots[name] = r.json()
        ta = {"Authorization": f"Bearer {robots['a']['token']}"}
        wa = post_walk(c, f"/v1/rooms/lab/robots/{robots['a']['id']}/walk", headers=ta,
                    json={"goal": {"site": [5, 3, 1, 0, 0, -1]}}).json()
        assert wa["status"] == "found"
        r = c.post(f"/v1/rooms/lab/robots/{robots['a']['id']}/progress", headers=ta,
                   json={"step": 0, "status": "done"})
        assert r.status_code == 200
        acked = c.get("/v1/rooms/lab", headers=adm).json()
        c.close()
        kill(proc)
        proc = serve(world, port)
        c = httpx.Client(base_url=url, timeout=120)
        after = c.get("/v1/rooms/lab", headers=adm).json()
        for key in ("robots", "reservations", "plates", "waits", "last_event", "version"):
            assert after[key] == acked[key], key
        # the robot's token still works, and its plan goes on from step 1
        r = c.post(f"/v1/rooms/lab/robots/{robots['a']['id']}/progress", headers=ta,
                   json={"step": 1, "status": "done"})
        assert r.status_code == 200, r.text
        # now kill with progress reports in flight: each acknowledged one must survive
        acked_steps: list[int] = []
        stop = threading.Event()

        def report() -> None:
            with httpx.Client(base_url=url, timeout=30) as cc:
                for i in range(2, len(wa["steps"])):
                    if stop.is_set():
                        return
                    try:
                        rr = cc.post(f"/v1/rooms/lab/robots/{robots['a']['id']}/progress",
                                     headers=ta, json={"step": i, "status": "done"})
                    except httpx.HTTPError:
                        return
                    if rr.status_code == 200:
                        acked_steps.append(i)
        t = threading.Thread(target=report)
        t.start()
        time.sleep(0.05)
        kill(proc)
        stop.set()
        t.join(timeout=30)
        c.close()
        w = World(world)
        snap = w.snapshot("lab")
        ra = snap.robot(robots["a"]["id"])
        done_upto = max(acked_steps, default=1)
        res = [v for v in snap.reservations if v.robot == ra.id]
        if res:  # the reservation's next step is past every acknowledged one
            assert res[0].next_step >= done_upto + 1
        else:
            assert ra.state == "idle"
        assert replay_events(w.all_events()) == []
        w.close()
        proc = serve(world, port)
        with httpx.Client(base_url=url, timeout=120) as c:
            st = c.get("/v1/rooms/lab", headers=adm).json()
            assert [r["name"] for r in st["robots"]] == ["a", "b"]
    finally:
        if proc.poll() is None:
            kill(proc)
