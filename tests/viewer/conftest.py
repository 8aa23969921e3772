"""Fixtures of the viewer tests: free ports, a viser server, a running supervisor.

The supervisor runs in this process (uvicorn in a thread on a free 127.0.0.1 port) on the
default database when it opens, else on a small database built once per session into a
temporary directory (one connection type, the first milestone's edges within 8 cm of end
displacement: a few seconds).
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest
import viser


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def viser_server() -> Iterator[viser.ViserServer]:
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        yield server
    finally:
        server.stop()


@dataclass(frozen=True)
class RunningSupervisor:
    """A supervisor serving ``db`` at ``url``; ``start``/``goal`` (move units) are joined
    by a path in its roadmap."""

    url: str
    db: Path
    connection: str
    start: tuple[float, ...]
    goal: tuple[float, ...]


def _database(tmp: Path) -> Path:
    from db import DEFAULT_DB_PATH

    if DEFAULT_DB_PATH.exists():
        try:
            from db.store import open_store

            open_store(DEFAULT_DB_PATH).close()
            return DEFAULT_DB_PATH
        except Exception:  # stale or partial default database: build a small one
            pass
    from db.build import build_database
    from roombots.planning.milestones import NeighbourSettings

    out = tmp / "viewer-test.sqlite"
    build_database(out, connections=["SRS"], workers=1, limit=1, chunk_size=8,
                   neighbours=NeighbourSettings(max_end_displacement=0.08))
    return out


@pytest.fixture(scope="session")
def supervisor(tmp_path_factory: pytest.TempPathFactory) -> Iterator[RunningSupervisor]:
    pytest.importorskip("server.app", reason="the supervisor (server/app.py) is not there")
    import uvicorn

    from server.app import create_app
    from server.settings import ServerSettings

    db = _database(tmp_path_factory.mktemp("viewer-db"))
    port = free_port()
    app = create_app(ServerSettings(db=db, host="127.0.0.1", port=port))
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port,
                                           log_level="warning", lifespan="on"))
    thread = threading.Thread(target=server.run, name="test-supervisor", daemon=True)
    thread.start()
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60.0
    while not server.started:
        if time.monotonic() > deadline or not thread.is_alive():
            server.should_exit = True
            pytest.fail(f"the supervisor did not start on {url}")
        time.sleep(0.05)
    try:
        yield _with_a_path(url, db)
    finally:
        server.should_exit = True
        thread.join(timeout=10.0)


def _with_a_path(url: str, db: Path) -> RunningSupervisor:
    """The first milestone and the first other milestone a path reaches above the floor."""
    from viewer.client import GridInfo
    from viewer.obstacles import floor_boxes

    with httpx.Client(base_url=url, timeout=60.0) as c:
        info = c.get("/v1/info").json()
        grid = GridInfo(tuple(info["grid"]["lo"]), tuple(info["grid"]["shape"]))
        floor = floor_boxes(grid).tolist()
        connection = "SRS" if "SRS" in info["connections"] else info["connections"][0]
        ms = c.get("/v1/milestones", params={"connection": connection}).json()["milestones"]
        ids = {tuple(m["q_move"]): m["id"] for m in ms}
        pairs = []
        i_shape, u_shape = (0.0,) * 6, (0.0, 0.0, 1.0, 1.0, 0.0, 0.0)
        if i_shape in ids and u_shape in ids:  # the I shape to the U shape when the db has it
            pairs.append((i_shape, u_shape))
        pairs += [(tuple(ms[0]["q_move"]), tuple(m["q_move"])) for m in ms[1:40]]
        for start, goal in pairs:
            # a pair the roadmap itself joins (the viewer's own request, resolution auto,
            # then answers from the roadmap too, not from the time-bounded fine fallback)
            r = c.post("/v1/path", json={"connection": connection, "start": list(start),
                                         "goal": list(goal), "occupancy": {"boxes": floor},
                                         "resolution": "roadmap"})
            if r.status_code == 200 and r.json()["status"] == "found":
                return RunningSupervisor(url, db, connection, start, goal)
    raise AssertionError(f"no path above the floor from milestone {ms[0]['id']} to the first "
                         "40 milestones")
