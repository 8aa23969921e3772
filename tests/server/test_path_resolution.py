"""``POST /v1/path`` with ``resolution`` (issue 13), through real HTTP on the tiny database
(SRS, edges out of the first 3 milestones): the roadmap answers what it can, unchanged; the
fine fallback answers a query the roadmap cannot solve, with every step's cloud equal to the
kernel's and free; ``limit_reached`` under a tiny ``ROOMBOTS_FALLBACK_MS``; ``no_path`` says
which search space was exhausted."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest

from roombots import model
from roombots.clouds.api import compute_clouds
from server.settings import ServerSettings
from tests.server.conftest import start_server

START = [-1, -1, -1, -1, -1, -1]  # milestone 0
GOAL = [-1, -1, -1, -1, -1, 1]  # milestone 2: the tiny roadmap's edge 0 -> 2 sweeps OBSTACLE
OBSTACLE = [-1, 2, 1]


def body(resolution: str | None, boxes: list[list[int]], **extra: object) -> dict[str, object]:
    out: dict[str, object] = {"start": START, "goal": GOAL, "occupancy": {"boxes": boxes},
                              **extra}
    if resolution is not None:
        out["resolution"] = resolution
    return out


def test_roadmap_answers_are_unchanged_by_auto(client: httpx.Client) -> None:
    a = client.post("/v1/path", json=body(None, [])).json()
    r = client.post("/v1/path", json=body("roadmap", [])).json()
    assert a["status"] == r["status"] == "found"
    assert a["level"] == r["level"] == "roadmap"
    assert a["resolution"] == "auto" and r["resolution"] == "roadmap"
    for k in ("elapsed_ms", "resolution"):
        a.pop(k), r.pop(k)
    assert a == r


def test_fallback_solves_what_the_roadmap_cannot(client: httpx.Client) -> None:
    occ = [OBSTACLE]
    r = client.post("/v1/path", json=body("roadmap", occ)).json()
    assert r["status"] == "no_path" and r["level"] == "roadmap"
    assert "roadmap" in r["searched"]
    for resolution in (None, "auto", "fine"):
        res = client.post("/v1/path", json=body(resolution, occ, units="move"))
        assert res.status_code == 200, res.text
        out = res.json()
        assert out["status"] == "found" and out["level"] == "fine" and out["verified"]
        assert out["resolution"] == (resolution or "auto")
        assert "π/3" in out["searched"]
        assert out["path"][0] == START
        assert np.allclose(model.wrap_angle(model.rad_from_move(
            np.array(out["path"][-1])) - model.rad_from_move(np.array(GOAL))), 0, atol=1e-9)
        assert out["milestone_ids"][0] == 0 and out["milestone_ids"][-1] == 2
        assert None in out["milestone_ids"] or len(out["steps"]) == 1
        for step in out["steps"]:
            exact = compute_clouds(model.rad_from_move(np.array([step["from"]])),
                                   model.rad_from_move(np.array([step["to"]])), "SRS")[0]
            assert exact.self_collision is None
            assert OBSTACLE not in exact.boxes.tolist()
            assert step["cloud"] == exact.boxes.tolist()
        assert out["cost"] == pytest.approx(out["duration_s"])


def test_boxed_in_start_is_no_path_of_the_fine_lattice(client: httpx.Client) -> None:
    grid = client.get("/v1/info").json()["grid"]
    lo, shape = grid["lo"], grid["shape"]
    fk = client.post("/v1/fk", json={"q": START}).json()
    keep = {tuple(b) for b in fk["element_boxes"]}
    boxes = [[i, j, k] for i in range(lo[0], lo[0] + shape[0])
             for j in range(lo[1], lo[1] + shape[1]) for k in range(lo[2], lo[2] + shape[2])
             if (i, j, k) not in keep]
    out = client.post("/v1/path", json=body("auto", boxes)).json()
    assert out["status"] == "no_path" and out["level"] == "fine"
    assert "fine" in out["searched"] and "π/4" in out["searched"]


def test_info_says_what_the_fallback_holds(client: httpx.Client) -> None:
    fb = client.get("/v1/info").json()["fallback"]
    assert fb["fallback_ms"] == 200.0 and fb["stored_levels"] == []


def test_bad_resolution_is_a_422(client: httpx.Client) -> None:
    r = client.post("/v1/path", json=body("finest", []))
    assert r.status_code == 422 and "resolution" in r.text


@pytest.fixture()
def tiny_budget(db_path: Path) -> Iterator[httpx.Client]:
    srv = start_server(ServerSettings(db=db_path, fallback_ms=0.001))
    try:
        with httpx.Client(base_url=srv.url, timeout=60) as c:
            yield c
    finally:
        srv.stop()


def test_tiny_budget_is_limit_reached(tiny_budget: httpx.Client) -> None:
    out = tiny_budget.post("/v1/path", json=body("auto", [OBSTACLE])).json()
    assert out["status"] == "limit_reached" and out["level"] == "fine"
    assert out["path"] == [] and not out["optimal"]


@pytest.fixture(scope="module")
def fine_client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[httpx.Client]:
    """A server on the tiny database with a fine level of its first 3 start classes (216
    keys): the indexed search runs on it, and the lazy search completes what it lacks."""
    from db.build import build_database

    out = tmp_path_factory.mktemp("fine") / "tiny_fine.sqlite"
    build_database(out, ["SRS"], workers=1, limit=3, fine=True)
    srv = start_server(ServerSettings(db=out))
    try:
        with httpx.Client(base_url=srv.url, timeout=60) as c:
            yield c
    finally:
        srv.stop()


def test_stored_level_is_loaded_indexed_and_answers(fine_client: httpx.Client) -> None:
    fb = fine_client.get("/v1/info").json()["fallback"]
    assert fb["stored_levels"] == ["SRS"]
    assert fb["clouds"]["SRS"]["stored"] == 216 and fb["clouds"]["SRS"]["indexed"]
    out = fine_client.post("/v1/path", json=body("auto", [OBSTACLE], units="move")).json()
    assert out["status"] == "found" and out["level"] == "fine" and out["verified"]
    for step in out["steps"]:
        exact = compute_clouds(model.rad_from_move(np.array([step["from"]])),
                               model.rad_from_move(np.array([step["to"]])), "SRS")[0]
        assert exact.self_collision is None and OBSTACLE not in exact.boxes.tolist()
        assert step["cloud"] == exact.boxes.tolist()
    r = fine_client.post("/v1/path", json=body("roadmap", [OBSTACLE])).json()
    assert r["status"] == "no_path" and r["level"] == "roadmap"
