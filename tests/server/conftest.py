"""Fixtures of the server tests: a tiny real database (built by the real builder) and real
uvicorn servers on 127.0.0.1 (free ports), stopped by the fixtures."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest
import uvicorn

from server.app import create_app
from server.settings import ServerSettings


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class LiveServer:
    url: str
    server: uvicorn.Server
    thread: threading.Thread

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=10)
        assert not self.thread.is_alive(), "uvicorn did not stop"


def start_server(settings: ServerSettings) -> LiveServer:
    """uvicorn serving ``create_app(settings)`` in a thread, on 127.0.0.1."""
    port = free_port()
    config = uvicorn.Config(create_app(settings), host="127.0.0.1", port=port,
                            log_level="warning", lifespan="on")
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 60
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            server.should_exit = True
            raise RuntimeError("uvicorn did not start")
        time.sleep(0.02)
    return LiveServer(f"http://127.0.0.1:{port}", server, thread)


@pytest.fixture(scope="session")
def db_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real database built by ``db.build.build_database``: SRS, the first 3 milestones
    as edge sources (a few hundred clouds, seconds)."""
    from db.build import build_database

    out = tmp_path_factory.mktemp("db") / "tiny.sqlite"
    build_database(out, ["SRS"], workers=1, limit=3)
    return out


@pytest.fixture(scope="session")
def live(db_path: Path) -> Iterator[LiveServer]:
    """A server on the tiny database, no token."""
    srv = start_server(ServerSettings(db=db_path, max_body_bytes=200_000))
    try:
        yield srv
    finally:
        srv.stop()


@pytest.fixture()
def client(live: LiveServer) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=live.url, timeout=60) as c:
        yield c


def post_walk(http: httpx.Client, url: str, **kw: object) -> httpx.Response:
    """``POST`` a walk request as a robot does: while the answer is ``planning`` (the
    supervisor plans a walk over several requests, ``ROOMBOTS_FLEET_REQUEST_MS``), ask again
    after its ``retry_after_ms``; the first other answer (or error) is returned."""
    for _ in range(2_000):
        r = http.post(url, **kw)  # type: ignore[arg-type]
        if r.status_code != 200 or r.json().get("status") != "planning":
            return r
        time.sleep(float(r.json()["retry_after_ms"]) / 1e3)
    raise AssertionError(f"{url}: still planning after 2000 requests: {r.text}")
