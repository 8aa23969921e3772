"""Start-up: a database built with other valid cloud settings is served with them (stored and
computed clouds alike); a connection type still being built answers 503 saying so; a body
that is not JSON is a 400, JSON that does not validate a 422."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest

from db.build import build_database
from db.store import open_store
from roombots import model
from roombots.clouds.api import DEFAULT_CLOUD, CloudSettings, compute_clouds
from roombots.model.constants import Connection
from server.app import create_app
from server.settings import ServerSettings
from server.state import Supervisor
from tests.db.conftest import SMALL
from tests.server.conftest import LiveServer, start_server

OTHER = CloudSettings(accuracy=0.004, contact_margin=0.001, tolerance=0.01)
"""Valid cloud settings other than the defaults."""


@pytest.fixture(scope="module")
def other_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("db") / "other.sqlite"
    build_database(out, workers=1, cloud=OTHER, **SMALL)
    return out


@pytest.fixture(scope="module")
def other_live(other_db: Path) -> Iterator[LiveServer]:
    srv = start_server(ServerSettings(db=other_db))
    try:
        yield srv
    finally:
        srv.stop()


def test_database_of_other_cloud_settings_is_served_with_them(
    other_db: Path, other_live: LiveServer
) -> None:
    with httpx.Client(base_url=other_live.url, timeout=60) as c:
        info = c.get("/v1/info").json()
        assert info["cloud_settings"] == OTHER.key() != DEFAULT_CLOUD.key()
        assert info["cloud_settings"]["accuracy"] == 0.004
        assert info["cloud_settings"]["contact_margin"] == 0.001
        assert info["building"] == []
        # A stored cloud is the database's.
        with open_store(other_db) as store:
            assert store.cloud_settings == OTHER
            rm = store.roadmap("SRS")
        e = 0
        stored = c.get("/v1/cloud", params={"from_id": int(rm.src[e]),
                                            "to_id": int(rm.dst[e])}).json()
        assert stored["source"] == "database"
        assert stored["bits"] == rm.grid.hex_from_words(rm.words[e])
        # A computed cloud uses the database's settings, not the defaults.
        q_to = [0, 0.5, 0, 0, 0, 0.25]
        r = c.get("/v1/cloud", params={"from": "0,0,0,0,0,0",
                                       "to": ",".join(map(str, q_to))}).json()
        assert r["source"] == "computed"
        a = model.rad_from_move(np.zeros((1, 6)))
        b = model.rad_from_move(np.array([q_to], dtype=np.float64))
        mine = compute_clouds(a, b, "SRS", OTHER)[0]
        default = compute_clouds(a, b, "SRS")[0]
        assert r["boxes"] == mine.boxes.tolist()
        assert r["boxes"] != default.boxes.tolist()  # the test tells the two apart


def test_connection_being_built_is_503_naming_it(db_path: Path) -> None:
    settings = ServerSettings(db=db_path)
    sup = Supervisor.open(settings, building=(Connection.PAR, Connection.SRS))
    assert sup.building == (Connection.PAR,)  # SRS is in the database: not building
    srv = start_server_with(settings, sup)
    try:
        with httpx.Client(base_url=srv.url, timeout=60) as c:
            info = c.get("/v1/info").json()
            assert info["connections"] == ["SRS"] and info["building"] == ["PAR"]
            r = c.get("/v1/milestones", params={"connection": "PAR"})
            assert r.status_code == 503
            assert "PAR" in r.json()["detail"] and "being built" in r.json()["detail"]
            r = c.get("/v1/cloud", params={"connection": "PAR", "from": "0,0,0,0,0,0",
                                           "to": "0,0,1,1,0,0"})
            assert r.status_code == 503 and "PAR" in r.json()["detail"]
            assert c.get("/v1/milestones", params={"connection": "SRS"}).status_code == 200
            # A connection type neither built nor being built stays a 422.
            r = c.get("/v1/milestones", params={"connection": "PER"})
            assert r.status_code == 422
    finally:
        srv.stop()
        sup.close()


def start_server_with(settings: ServerSettings, sup: Supervisor) -> LiveServer:
    """A live server on an already open supervisor (as ``roombots serve`` starts one)."""
    import threading
    import time

    import uvicorn

    from tests.server.conftest import free_port

    port = free_port()
    server = uvicorn.Server(uvicorn.Config(create_app(settings, supervisor=sup),
                                           host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 60
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            server.should_exit = True
            raise RuntimeError("uvicorn did not start")
        time.sleep(0.02)
    return LiveServer(f"http://127.0.0.1:{port}", server, thread)


@pytest.mark.parametrize("body", [b"{not json", b"\xff\xfe", b'{"connection": "SRS",'])
def test_body_that_is_not_json_is_400(client: httpx.Client, body: bytes) -> None:
    r = client.post("/v1/path", content=body, headers={"content-type": "application/json"})
    assert r.status_code == 400, r.text
    assert r.json()["detail"].startswith("body: not JSON")


def test_json_that_does_not_validate_is_422(client: httpx.Client) -> None:
    r = client.post("/v1/path", json={"connection": "SRS", "start": [0, 0, 0, 0, 0, 0]})
    assert r.status_code == 422
    assert "goal" in r.json()["detail"]
    r = client.post("/v1/path", json=[1, 2, 3])
    assert r.status_code == 422
    # No body at all: a missing field (the body), not a parse error.
    r = client.post("/v1/path", content=b"", headers={"content-type": "application/json"})
    assert r.status_code == 422 and r.json()["detail"].startswith("body")
