"""The optional bearer token, over real HTTP: every route but /healthz needs it."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from server.settings import ServerSettings
from tests.server.conftest import LiveServer, start_server

TOKEN = "s3cret-token"


@pytest.fixture(scope="module")
def guarded(db_path: Path) -> Iterator[LiveServer]:
    srv = start_server(ServerSettings(db=db_path, token=TOKEN))
    try:
        yield srv
    finally:
        srv.stop()


@pytest.mark.parametrize("method, path, body", [
    ("GET", "/v1/info", None),
    ("GET", "/v1/milestones", None),
    ("GET", "/v1/cloud?from=0,0,0,0,0,0&to=0,0,1,1,0,0", None),
    ("POST", "/v1/check", {"from": [0] * 6, "to": [0, 0, 1, 1, 0, 0],
                           "occupancy": {"boxes": []}}),
    ("POST", "/v1/fk", {"q": [0] * 6}),
    ("GET", "/metrics", None),
    ("GET", "/openapi.json", None),
])
def test_token_required(guarded: LiveServer, method: str, path: str,
                        body: dict[str, object] | None) -> None:
    with httpx.Client(base_url=guarded.url, timeout=60) as c:
        assert c.get("/healthz").status_code == 200
        r = c.request(method, path, json=body)
        assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"
        assert "authorization" in r.json()["detail"]
        r = c.request(method, path, json=body, headers={"Authorization": "Bearer wrong"})
        assert r.status_code == 401
        r = c.request(method, path, json=body, headers={"Authorization": f"Bearer {TOKEN}"})
        assert r.status_code == 200, r.text
