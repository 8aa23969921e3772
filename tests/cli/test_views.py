"""One JSON view per result: ``roombots fk|ik|cloud --json`` print what ``POST /v1/fk``,
``POST /v1/ik`` and ``GET /v1/cloud`` answer (a real subprocess against a real server)."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from roombots.clouds.views import cloud_view
from roombots.model.views import fk_view, ik_view
from server.settings import ServerSettings
from tests.server.conftest import start_server

ROOT = Path(__file__).resolve().parents[2]


def cli_json(*args: str) -> dict[str, Any]:
    proc = subprocess.run([sys.executable, "-m", "cli", *args, "--json"], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode in (0, 1), proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


@pytest.fixture(scope="module")
def http(db_path: Path) -> Iterator[httpx.Client]:
    srv = start_server(ServerSettings(db=db_path))
    try:
        with httpx.Client(base_url=srv.url, timeout=60) as c:
            yield c
    finally:
        srv.stop()


def q_args(q: list[float]) -> list[str]:
    return [repr(float(v)) for v in q]


@pytest.mark.parametrize(("connection", "units", "q"), [
    ("SRS", "move", [0, 0, 1, 1, 0, 0]),
    ("SRZ", "rad", [0.3, -0.7, 1.1, -0.4, 0.9, -1.3]),
    ("PER", "move", [1, -1, 2, 0.5, 0, -1]),
])
def test_fk_cli_equals_http(http: httpx.Client, connection: str, units: str,
                            q: list[float]) -> None:
    cli = cli_json("fk", "--connection", connection, "--units", units, *q_args(q))
    r = http.post("/v1/fk", json={"connection": connection, "units": units, "q": q})
    assert r.status_code == 200, r.text
    assert cli == r.json()
    assert set(cli) >= {"element_boxes", "end_connector", "connectors", "submodules"}


@pytest.mark.parametrize(("units", "reach"), [
    ("move", [1, 0, 0, 0, 0, -1, 0]),
    ("rad", [1, 0, 0, 0, 0, -1, 0]),
    ("move", [0, 0, 7, 0, 0, 1, 0]),  # unreachable
])
def test_ik_cli_equals_http(http: httpx.Client, units: str, reach: list[float]) -> None:
    cli = cli_json("ik", "--connection", "SRS", "--units", units, "--reach", *q_args(reach))
    r = http.post("/v1/ik", json={"connection": "SRS", "units": units,
                                  "target": {"reach": reach}})
    assert r.status_code == 200, r.text
    body = r.json()
    assert cli.pop("elapsed_ms") >= 0 and body.pop("elapsed_ms") >= 0  # wall time differs
    assert cli == body


@pytest.mark.parametrize(("units", "q_from", "q_to"), [
    ("move", [0, 0, 0, 0, 0, 0], [0, 0.5, 0, 0, 0, 0.25]),
    ("rad", [0, 0.2, 0, 0, 0.3, 0], [0.4, 0, 0, -0.3, 0, 0]),
])
def test_cloud_cli_equals_http(http: httpx.Client, units: str, q_from: list[float],
                               q_to: list[float]) -> None:
    cli = cli_json("cloud", "--units", units, "--from", *q_args(q_from), "--to", *q_args(q_to))
    r = http.get("/v1/cloud", params={"units": units, "from": ",".join(map(str, q_from)),
                                      "to": ",".join(map(str, q_to))})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["source"] == "computed"
    shared = set(cli) & set(body)
    view_keys = {"connection", "units", "from", "to", "boxes", "size", "duration_s",
                 "self_collision"}
    assert shared == view_keys  # the rest is the CLI's settings or the database's ids/bits
    assert {k: cli[k] for k in shared} == {k: body[k] for k in shared}
    assert len(cli["boxes"]) > 4


def test_views_are_plain_json() -> None:
    """The views are pure functions of a result (JSON round trip is the identity)."""
    import numpy as np

    from roombots.clouds.api import compute_cloud
    from roombots.model import Connection
    from roombots.model.ik import solve_ik, target_from_reach
    from roombots.model.kinematics import forward_kinematics

    q = np.zeros(6)
    fk = fk_view(forward_kinematics(q, "SRS"))
    assert json.loads(json.dumps(fk)) == fk
    t = target_from_reach([1, 0, 0, 0, 0, -1, 0])
    ik = ik_view(solve_ik(t, "SRS"), "rad", t)
    assert json.loads(json.dumps(ik)) == ik and ik["q"] == ik["q_rad"]
    c = compute_cloud(np.stack([q, np.full(6, 0.3)]), "SRS")
    cv = cloud_view(Connection.SRS, "move", q, np.full(6, 0.3), c.boxes, c.duration_s,
                    c.self_collision)
    assert json.loads(json.dumps(cv)) == cv and cv["size"] == c.size
