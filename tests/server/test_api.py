"""The HTTP API over real HTTP (uvicorn on 127.0.0.1) on a tiny real database."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import httpx
import numpy as np
import pytest

from db.store import open_store
from roombots import model
from roombots.clouds.api import compute_clouds
from roombots.model.grid import Grid


@pytest.fixture(scope="module")
def roadmap(db_path: Path):  # type: ignore[no-untyped-def]
    with open_store(db_path) as store:
        return store.roadmap("SRS")


def q_move(rm, row: int) -> list[float]:  # type: ignore[no-untyped-def]
    return [float(v) for v in np.rint(model.move_from_rad(rm.q_rad[row]))]


def test_healthz_info_milestones(client: httpx.Client, roadmap) -> None:  # type: ignore[no-untyped-def]
    assert client.get("/healthz").json() == {"status": "ok"}
    info = client.get("/v1/info").json()
    assert info["connections"] == ["SRS"]
    assert info["counts"]["SRS"] == {"milestones": roadmap.n_milestones,
                                     "edges": roadmap.n_edges}
    assert info["grid"]["lo"] == list(roadmap.grid.lo)
    assert info["grid"]["n_hex"] == roadmap.grid.n_hex
    assert info["box_size"] == model.BOX
    ms = client.get("/v1/milestones", params={"connection": "SRS"}).json()
    assert ms["count"] == roadmap.n_milestones == len(ms["milestones"])
    m = ms["milestones"][7]
    assert np.allclose(model.rad_from_move(m["q_move"]), roadmap.q_rad[7])
    assert np.allclose(m["q_rad"], roadmap.q_rad[7])
    assert m["element_boxes"] == roadmap.element_boxes[7].tolist()
    r = client.get("/v1/milestones", params={"connection": "PAR"})
    assert r.status_code == 422 and "PAR" in r.json()["detail"]


def test_cloud_from_database_matches_cloud_code(client: httpx.Client, roadmap) -> None:  # type: ignore[no-untyped-def]
    grid = roadmap.grid
    for e in (0, roadmap.n_edges // 2, roadmap.n_edges - 1):
        i, j = int(roadmap.src[e]), int(roadmap.dst[e])
        by_id = client.get("/v1/cloud", params={"from_id": i, "to_id": j}).json()
        assert by_id["source"] == "database"
        assert by_id["bits"] == grid.hex_from_words(roadmap.words[e])
        q_from = q_move(roadmap, i)
        q_to = list(np.asarray(q_from) + model.move_from_rad(
            model.wrap_angle(roadmap.q_rad[j] - roadmap.q_rad[i])))
        by_q = client.get("/v1/cloud", params={"from": ",".join(map(str, q_from)),
                                               "to": ",".join(map(str, q_to))}).json()
        assert by_q["source"] == "database" and by_q["boxes"] == by_id["boxes"]
        assert (by_q["from_id"], by_q["to_id"]) == (i, j)
        exact = compute_clouds(model.rad_from_move(np.array([q_from])),
                               model.rad_from_move(np.array([q_to])), "SRS")[0]
        assert by_q["boxes"] == exact.boxes.tolist()
        assert by_q["size"] == exact.size
        assert by_q["duration_s"] == pytest.approx(exact.duration_s)


def test_cloud_computed_and_cached(client: httpx.Client, roadmap) -> None:  # type: ignore[no-untyped-def]
    params = {"from": "0,0,0,0,0,0", "to": "0,0.5,0,0,0,0.25"}
    r1 = client.get("/v1/cloud", params=params).json()
    assert r1["source"] == "computed"
    exact = compute_clouds(model.rad_from_move(np.zeros((1, 6))),
                           model.rad_from_move(np.array([[0, 0.5, 0, 0, 0, 0.25]])), "SRS")[0]
    assert r1["boxes"] == exact.boxes.tolist()
    if r1["bits"] is not None:
        words = roadmap.grid.words_from_hex(r1["bits"])
        assert roadmap.grid.boxes_from_words(words).tolist() == sorted(r1["boxes"])
    r2 = client.get("/v1/cloud", params=params).json()
    assert r2 == r1
    metrics = client.get("/metrics").text
    assert 'route="/v1/cloud"' in metrics


@pytest.mark.parametrize("params, field", [
    ({"from": "0,0,0,0,0", "to": "0,0,1,1,0,0"}, "from"),
    ({"from": "0,0,0,0,0,x", "to": "0,0,1,1,0,0"}, "from"),
    ({"from": "0,0,0,0,0,0"}, "to"),
    ({"from": "0,0,0,0,0,0", "to": "0,0,100,0,0,0"}, "to"),
    ({"from_id": 99999, "to_id": 0}, "from_id"),
    ({"from": "0,0,0,0,0,0", "to": "0,0,1,1,0,0", "units": "deg"}, "units"),
    ({"from": "0,0,0,0,0,0", "to": "0,0,1,1,0,0", "connection": "XYZ"}, "connection"),
])
def test_cloud_bad_input_is_422_naming_the_field(client: httpx.Client, params: dict[str, str],
                                                 field: str) -> None:
    r = client.get("/v1/cloud", params=params)
    assert r.status_code == 422
    assert field in r.json()["detail"]


def test_check_move_and_path(client: httpx.Client, roadmap) -> None:  # type: ignore[no-untyped-def]
    grid: Grid = roadmap.grid
    e = 0
    i, j = int(roadmap.src[e]), int(roadmap.dst[e])
    cloud = grid.boxes_from_words(roadmap.words[e])
    a, b = q_move(roadmap, i), q_move(roadmap, j)
    b = list(np.asarray(a) + model.move_from_rad(model.wrap_angle(roadmap.q_rad[j]
                                                                  - roadmap.q_rad[i])))
    free = client.post("/v1/check", json={"from": a, "to": b, "occupancy": {"boxes": []}})
    assert free.status_code == 200 and free.json()["free"] is True
    outside = [box for box in (grid.boxes_from_index(np.arange(grid.n_bits))).tolist()
               if box not in cloud.tolist()]
    hit = cloud[-1].tolist()
    body = {"from": a, "to": b, "occupancy": {"boxes": [hit, outside[0]]}}
    r = client.post("/v1/check", json=body).json()
    assert r["free"] is False
    assert r["segments"][0]["colliding_boxes"] == [hit]
    assert r["segments"][0]["source"] == "database"
    # The same occupancy as a hex bitset gives the same answer.
    bits = grid.hex_from_words(grid.words_from_boxes([hit, outside[0]]))
    r2 = client.post("/v1/check", json={**body, "occupancy": {"bits": bits}}).json()
    assert r2 == r
    # A path of two segments: there and back (the back move is computed or an edge).
    r3 = client.post("/v1/check", json={"path": [a, b, a],
                                        "occupancy": {"boxes": [outside[0]]}}).json()
    assert len(r3["segments"]) == 2 and r3["segments"][0]["free"] is True


@pytest.mark.parametrize("occupancy, fragment", [
    ({"bits": "00"}, "occupancy.bits: expected"),
    ({"bits": "zz"}, "occupancy.bits"),
    ({"boxes": [[100, 0, 0]]}, "outside the grid"),
    ({"boxes": [[0, 0]]}, "occupancy.boxes"),
    ({}, "occupancy"),
    ({"boxes": [], "bits": ""}, "occupancy"),
])
def test_bad_occupancy_is_422(client: httpx.Client, occupancy: dict[str, object],
                              fragment: str) -> None:
    r = client.post("/v1/check", json={"from": [0] * 6, "to": [0, 0, 1, 1, 0, 0],
                                       "occupancy": occupancy})
    assert r.status_code == 422, r.text
    assert fragment in r.json()["detail"]
    if "bits" in occupancy and occupancy["bits"] == "zz":
        n_hex = client.get("/v1/info").json()["grid"]["n_hex"]
        r = client.post("/v1/check", json={"from": [0] * 6, "to": [0, 0, 1, 1, 0, 0],
                                           "occupancy": {"bits": "z" * n_hex}})
        assert r.status_code == 422 and "hex" in r.json()["detail"]


def test_path_statuses(client: httpx.Client, roadmap) -> None:  # type: ignore[no-untyped-def]
    e = 0
    i, j = int(roadmap.src[e]), int(roadmap.dst[e])
    start, goal = q_move(roadmap, i), q_move(roadmap, j)
    r = client.post("/v1/path", json={"start": start, "goal": goal,
                                      "occupancy": {"boxes": []}}).json()
    assert r["status"] == "found" and r["verified"] is True
    assert r["milestone_ids"][0] == i and r["milestone_ids"][-1] == j
    assert np.allclose(r["path"][0], start)
    assert np.allclose(model.wrap_angle(model.rad_from_move(r["path"][-1])
                                        - model.rad_from_move(goal)), 0)
    blocked = roadmap.element_boxes[i][1].tolist()
    r = client.post("/v1/path", json={"start": start, "goal": goal,
                                      "occupancy": {"boxes": [blocked]}}).json()
    assert r["status"] == "start_blocked" and r["path"] == []
    r = client.post("/v1/path", json={"start": start, "goal": [0.5, 0, 0, 0, 0, 0],
                                      "occupancy": {"boxes": []}})
    assert r.status_code == 422 and "goal" in r.json()["detail"]
    assert "not a milestone" in r.json()["detail"]
    r = client.post("/v1/path", json={"start": start, "goal": goal, "cost": "fast",
                                      "occupancy": {"boxes": []}})
    assert r.status_code == 422 and "cost" in r.json()["detail"]


def test_every_path_returned_is_free_under_the_cloud_code(client: httpx.Client,
                                                          roadmap) -> None:  # type: ignore[no-untyped-def]
    """Random occupancies; every returned step's cloud, recomputed with roombots.clouds.api, is
    disjoint from the occupancy."""
    rng = np.random.default_rng(5)
    grid: Grid = roadmap.grid
    sources = np.unique(roadmap.src)
    found = 0
    steps_checked = 0
    multi = 0
    for _ in range(40):
        s = int(rng.choice(sources))
        g = int(rng.choice(roadmap.dst)) if rng.random() < 0.9 else s
        n = int(rng.integers(0, 25))
        occ = grid.boxes_from_index(rng.choice(grid.n_bits, size=n, replace=False)).tolist()
        for algorithm in ("astar", "report"):
            r = client.post("/v1/path", json={
                "start": q_move(roadmap, s), "goal": q_move(roadmap, g), "occupancy":
                {"boxes": occ}, "algorithm": algorithm, "cost": "volume",
                "resolution": "roadmap"})  # the fallback's paths: test_path_resolution.py
            assert r.status_code == 200, r.text
            body = r.json()
            assert body["status"] in {"found", "no_path", "start_blocked", "goal_blocked"}
            if body["status"] != "found":
                continue
            found += 1
            multi += len(body["steps"]) > 1
            occupied = {tuple(b) for b in occ}
            for step in body["steps"]:
                exact = compute_clouds(model.rad_from_move(np.array([step["from"]])),
                                       model.rad_from_move(np.array([step["to"]])), "SRS")[0]
                assert exact.self_collision is None
                assert not occupied & {tuple(b) for b in exact.boxes.tolist()}
                assert step["cloud"] == exact.boxes.tolist()
                steps_checked += 1
    assert found > 5 and steps_checked > 5 and multi > 0


def test_fk_matches_cli(client: httpx.Client) -> None:
    q = [0, 0, 1, 1, 0, 0]
    r = client.post("/v1/fk", json={"connection": "SRS", "q": q}).json()
    cli = subprocess.run([sys.executable, "-m", "cli", "fk", "--connection", "SRS",
                          "--json", "--", *map(str, q)], capture_output=True, text=True,
                         check=True, timeout=60)
    assert r == json.loads(cli.stdout)
    assert r["element_boxes"] == [[0, 0, 0], [0, 0, 1], [1, 0, 1], [1, 0, 0]]
    rad = client.post("/v1/fk", json={"units": "rad", "q": list(model.rad_from_move(q))}).json()
    assert rad["element_boxes"] == r["element_boxes"]


def test_ik_reach(client: httpx.Client) -> None:
    r = client.post("/v1/ik", json={"target": {"reach": [1, 0, 0, 0, 0, -1, 0]}}).json()
    assert r["status"] == "reached"
    fk = client.post("/v1/fk", json={"q": r["q"]}).json()
    assert np.allclose(fk["end_connector"]["normal"], [0, 0, -1], atol=1e-6)
    r = client.post("/v1/ik", json={"target": {"position": [0, 0, 0.3],
                                               "rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 2]]}})
    assert r.status_code == 422 and "rotation" in r.json()["detail"]


def test_programs(client: httpx.Client) -> None:
    text = "lock 0 C0X\nmove 0 0 1 1 0 0\nstep 10\nmove 0 0 0 0 0 0\n"
    r = client.post("/v1/programs", json={"text": text, "occupancy": {"boxes": [[1, 0, 1]]}})
    assert r.status_code == 200, r.text
    body = r.json()
    assert len(body["moves"]) == 2 and body["moves"][0]["line"] == 2
    assert body["moves"][0]["free"] is False and [1, 0, 1] in body["moves"][0]["colliding_boxes"]
    assert body["duration_s"] == pytest.approx(body["trajectory"]["times"][-1])
    assert body["locks"][0]["connector"] == "C0X"
    bad = client.post("/v1/programs", json={"text": "move 0 0 1 1 0 0\nmove 1 2\n"})
    assert bad.status_code == 422 and "line 2" in bad.json()["detail"]


def test_body_size_limit(client: httpx.Client) -> None:
    big = {"from": [0] * 6, "to": [0] * 6, "occupancy": {"boxes": [[0, 0, 0]] * 30000}}
    r = client.post("/v1/check", json=big)
    assert r.status_code == 413

    def chunks():  # type: ignore[no-untyped-def]
        for _ in range(300):
            yield b" " * 1000
    r = client.post("/v1/check", content=chunks(), headers={"content-type": "application/json"})
    assert r.status_code == 413, r.text


def test_segment_bound(client: httpx.Client) -> None:
    path = [[0, 0, 0, 0, 0, 0], [0, 0, 1, 0, 0, 0]] * 40
    r = client.post("/v1/check", json={"path": path, "occupancy": {"boxes": []}})
    assert r.status_code == 422 and "path" in r.json()["detail"]


def test_reverification_rejects_an_unsafe_path(db_path: Path, roadmap) -> None:  # type: ignore[no-untyped-def]
    """The server's own re-check (run on every path before it is sent) refuses a path whose
    edge cloud meets the occupancy or whose edges do not chain."""
    from server.routes.path import UnsafePath, verify
    from server.settings import ServerSettings
    from server.state import Supervisor

    sup = Supervisor(open_store(db_path), ServerSettings(db=db_path))
    rm = sup.connection(model.Connection.SRS).roadmap
    e = 0
    path = np.array([rm.src[e], rm.dst[e]])
    edges = np.array([e])
    free = np.zeros(rm.grid.n_words, dtype=np.uint64)
    verify(rm, path, edges, free)
    cloud = rm.grid.boxes_from_words(rm.words[e])
    hit = rm.grid.words_from_boxes(cloud[-1:])
    with pytest.raises(UnsafePath):
        verify(rm, path, edges, hit)
    with pytest.raises(UnsafePath):
        verify(rm, path[::-1].copy(), edges, free)
    # A milestone of the path that is occupied fails too (its element boxes).
    boxes = rm.element_boxes[int(path[1])]
    inside = rm.grid.contains(boxes)
    with pytest.raises(UnsafePath):
        verify(rm, path, edges, rm.grid.words_from_boxes(boxes[inside][-1:]))
    sup.close()


def test_metrics_count_requests_by_route(client: httpx.Client) -> None:
    def count() -> float:
        for line in client.get("/metrics").text.splitlines():
            if line.startswith("roombots_requests_total{") and 'route="/v1/fk"' in line \
                    and 'status="200"' in line:
                return float(line.rsplit(" ", 1)[1])
        return 0.0

    before = count()
    for _ in range(3):
        assert client.post("/v1/fk", json={"q": [0] * 6}).status_code == 200
    assert count() == before + 3
    text = client.get("/metrics").text
    assert 'roombots_request_seconds_bucket{le="0.001",method="POST",route="/v1/fk"}' in text


def test_check_equals_set_intersection_for_random_occupancies(client: httpx.Client,
                                                              roadmap) -> None:  # type: ignore[no-untyped-def]
    """For random edges and random occupancies (as boxes and as bits), the colliding boxes
    are exactly the edge cloud ∩ the occupancy, and both encodings agree."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    grid: Grid = roadmap.grid

    @settings(max_examples=25, deadline=None,
              suppress_health_check=[HealthCheck.function_scoped_fixture])
    @given(e=st.integers(0, roadmap.n_edges - 1),
           idx=st.lists(st.integers(0, grid.n_bits - 1), max_size=40, unique=True))
    def check(e: int, idx: list[int]) -> None:
        i, j = int(roadmap.src[e]), int(roadmap.dst[e])
        a = np.asarray(q_move(roadmap, i))
        b = a + model.move_from_rad(model.wrap_angle(roadmap.q_rad[j] - roadmap.q_rad[i]))
        occ = grid.boxes_from_index(np.array(idx, dtype=np.int64)).tolist()
        cloud = {tuple(x) for x in grid.boxes_from_words(roadmap.words[e]).tolist()}
        expected = sorted(cloud & {tuple(x) for x in occ})
        body = {"from": a.tolist(), "to": b.tolist(), "occupancy": {"boxes": occ}}
        r1 = client.post("/v1/check", json=body).json()
        bits = grid.hex_from_words(grid.words_from_boxes(np.array(occ).reshape(-1, 3)))
        r2 = client.post("/v1/check", json={**body, "occupancy": {"bits": bits}}).json()
        assert r1 == r2
        seg = r1["segments"][0]
        assert seg["source"] == "database"
        assert sorted(map(tuple, seg["colliding_boxes"])) == expected
        assert r1["free"] is (not expected)

    check()


def test_milestone_names_are_unique_and_path_takes_ids_and_names(
        client: httpx.Client, roadmap) -> None:  # type: ignore[no-untyped-def]
    ms = client.get("/v1/milestones").json()["milestones"]
    names = [m["name"] for m in ms]
    assert len(set(names)) == len(ms) == roadmap.n_milestones
    assert len({m["shape"] for m in ms}) < len(ms)  # the shape family is shared
    for m in ms[:20]:
        kind, pattern = m["name"].split("/")
        assert kind == m["kind"] and m["shape"].startswith(kind + " ")
        assert [float(v) for v in pattern.split(",")] == m["q_move"]
    e = roadmap.n_edges // 2
    i, j = int(roadmap.src[e]), int(roadmap.dst[e])
    occ = {"boxes": []}
    by_q = client.post("/v1/path", json={"start": ms[i]["q_move"], "goal": ms[j]["q_move"],
                                         "occupancy": occ}).json()
    by_id = client.post("/v1/path", json={"start": i, "goal": j, "occupancy": occ}).json()
    by_name = client.post("/v1/path", json={"start": ms[i]["name"], "goal": ms[j]["name"],
                                            "occupancy": occ}).json()
    mixed = client.post("/v1/path", json={"start": i, "goal": ms[j]["name"],
                                          "occupancy": occ}).json()
    for r in (by_q, by_id, by_name, mixed):
        assert r["status"] == "found" and r["optimal"] is True
        assert r["milestone_ids"][0] == i and r["milestone_ids"][-1] == j
        assert r["milestone_names"] == [names[k] for k in r["milestone_ids"]]
    assert by_id["steps"] == by_name["steps"] == mixed["steps"]
    report = client.post("/v1/path", json={"start": i, "goal": j, "occupancy": occ,
                                           "algorithm": "report"}).json()
    assert report["status"] == "found" and report["optimal"] is False
    # Unknown ids and names, shared shape names, wrong types: 422 naming the field.
    for start, word in ((10**6, "milestone id"), ("no such", "milestone name"),
                        (ms[i]["shape"], "unique milestone name"), (True, "start"),
                        (1.5, "start")):
        r = client.post("/v1/path", json={"start": start, "goal": j, "occupancy": occ})
        assert r.status_code == 422 and word in r.json()["detail"], (start, r.text)
