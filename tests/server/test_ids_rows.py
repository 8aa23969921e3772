"""Milestone ids are not roadmap rows: a Supervisor serving a reordered roadmap (row r is the
store's row M-1-r, ids kept) answers every route that shows milestone ids exactly as the
store's own order does, through real HTTP."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest

from db.store import open_store
from roombots import model
from roombots.planning.roadmap import Roadmap
from server.settings import ServerSettings
from server.state import ConnectionData, Supervisor
from tests.server.conftest import LiveServer, free_port


def reversed_data(data: ConnectionData) -> ConnectionData:
    """The same milestones and edges with the rows reversed (ids unchanged)."""
    rm, ms = data.roadmap, data.milestones
    m = rm.n_milestones
    perm = np.arange(m)[::-1].copy()  # new row r holds old row perm[r]
    inv = np.empty(m, dtype=np.int64)
    inv[perm] = np.arange(m)
    new_rm = dataclasses.replace(
        rm, q_rad=rm.q_rad[perm], end_position=rm.end_position[perm],
        element_boxes=rm.element_boxes[perm], src=inv[rm.src], dst=inv[rm.dst])
    changes = {}
    for f in dataclasses.fields(ms):
        v = getattr(ms, f.name)
        if isinstance(v, np.ndarray) and len(v) == m:
            changes[f.name] = v[perm]
        elif isinstance(v, tuple) and len(v) == m:
            changes[f.name] = tuple(v[i] for i in perm.tolist())
    return ConnectionData.of(new_rm, dataclasses.replace(ms, **changes))


def serve(sup: Supervisor) -> LiveServer:
    import threading
    import time

    import uvicorn

    from server.app import create_app

    port = free_port()
    server = uvicorn.Server(uvicorn.Config(create_app(sup.settings, supervisor=sup),
                                           host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 60
    while not server.started:
        assert thread.is_alive() and time.monotonic() < deadline, "uvicorn did not start"
        time.sleep(0.02)
    return LiveServer(f"http://127.0.0.1:{port}", server, thread)


@pytest.fixture(scope="module")
def two_clients(db_path: Path) -> Iterator[tuple[httpx.Client, httpx.Client, Roadmap]]:
    settings = ServerSettings(db=db_path)
    plain = Supervisor(open_store(db_path), settings)
    flipped = Supervisor(open_store(db_path), settings)
    data = reversed_data(flipped.connection(model.Connection.SRS))
    flipped.use(model.Connection.SRS, data)
    assert not np.array_equal(data.index.ids, np.arange(len(data.index)))
    servers = [serve(plain), serve(flipped)]
    try:
        with httpx.Client(base_url=servers[0].url, timeout=60) as a, \
                httpx.Client(base_url=servers[1].url, timeout=60) as b:
            yield a, b, plain.connection(model.Connection.SRS).roadmap
    finally:
        for s in servers:
            s.stop()
        plain.close()
        flipped.close()


def test_milestones_show_ids_not_rows(two_clients) -> None:  # type: ignore[no-untyped-def]
    a, b, _ = two_clients
    ma = a.get("/v1/milestones").json()["milestones"]
    mb = b.get("/v1/milestones").json()["milestones"]
    assert [m["id"] for m in mb] == [m["id"] for m in ma][::-1]
    assert sorted(mb, key=lambda m: m["id"]) == ma


def test_path_and_cloud_ids_agree_whatever_the_rows(two_clients) -> None:  # type: ignore[no-untyped-def]
    a, b, rm = two_clients
    e = rm.n_edges // 3
    i, j = int(rm.src[e]), int(rm.dst[e])  # the store's rows are its ids
    for params in ({"from_id": i, "to_id": j},):
        ca, cb = a.get("/v1/cloud", params=params).json(), b.get("/v1/cloud", params=params).json()
        assert ca == cb and (ca["from_id"], ca["to_id"]) == (i, j)
    q_i = [float(v) for v in np.rint(model.move_from_rad(rm.q_rad[i]))]
    q_j = [float(v) for v in np.rint(model.move_from_rad(rm.q_rad[j]))]
    free = {"boxes": []}
    for start, goal in ((q_i, q_j), (i, j)):
        body = {"start": start, "goal": goal, "occupancy": free, "cost": "hops"}
        pa, pb = a.post("/v1/path", json=body).json(), b.post("/v1/path", json=body).json()
        assert pa["status"] == pb["status"] == "found"
        assert pa["milestone_ids"] == pb["milestone_ids"] == [i, j]
        assert pa["steps"][0]["from_id"] == pb["steps"][0]["from_id"] == i
        assert pa["steps"] == pb["steps"] and pa["path"] == pb["path"]
    # The check route names the ends of a database edge by id too (via the cloud it serves).
    body = {"from": q_i, "to": list(np.asarray(q_i) + model.move_from_rad(
        model.wrap_angle(rm.q_rad[j] - rm.q_rad[i]))), "occupancy": free}
    assert a.post("/v1/check", json=body).json() == b.post("/v1/check", json=body).json()
    # An id that is not in the (reordered) roadmap's range of rows but is a milestone works.
    top = int(rm.n_milestones - 1)
    r = b.post("/v1/path", json={"start": top, "goal": top, "occupancy": free}).json()
    assert r["status"] == "found" and r["milestone_ids"] == [top]
