"""The hot path: the msgspec mirrors of the hot request models, the front door that serves
/v1/check, /v1/path and /v1/cloud without FastAPI's machinery, and the one-write HTTP
protocol with the lean lane for the hot routes.

The contract is that nothing a client sees changes: the mirrors accept only what pydantic
accepts (with the same values), and the front door answers byte for byte what FastAPI
answers for the same request.
"""

from __future__ import annotations

import asyncio
import copy
import json
import re
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import uvicorn
from fastapi.routing import iter_route_contexts
from fastapi.testclient import TestClient
from pydantic import BaseModel, ValidationError

from db.store import open_store
from roombots import model
from server.app import create_app
from server.fastbody import DECODERS, decode
from server.fasthttp import LeanHttpProtocol, OneWriteHttpToolsProtocol, OneWriteTransport
from server.hotpath import HotPathMiddleware, front_door
from server.schemas import CheckIn, PathIn
from server.settings import ServerSettings

CHECK = {"from": [0, 0, 0, 0, 0, 0], "to": [0, 0, 1, 1, 0, 0],
         "occupancy": {"boxes": [[1, 0, 2]]}}
PATH = {"start": [0, 0, 0, 0, 0, 0], "goal": [0, 0, 1, 1, 0, 0],
        "occupancy": {"boxes": [[1, 0, 2]]}}


def _variants(base: dict[str, Any]) -> Iterator[Any]:
    """``base`` and many near-misses: every field set to wrong types, bounds just inside and
    just outside, fields missing, unknown or doubled, both occupancy forms."""
    yield base
    odd: list[Any] = [None, True, 0, 1.5, "1", "SRS", [], [0] * 5, [0] * 6, [0] * 7, {},
                      [[0, 0, 0]], {"boxes": []}, {"bits": ""}, "move", "rad", "hops",
                      "report", float("nan")]
    for key in [*base, "path", "connection", "units", "cost", "algorithm", "from_", "extra"]:
        for v in odd:
            b = copy.deepcopy(base)
            b[key] = v
            yield b
        b = copy.deepcopy(base)
        b.pop(key, None)
        yield b
    vec = next(k for k in ("from", "start") if k in base)
    for v in (1e4, -1e4, 1e4 + 1e-9, 1.0000001e4, -2e4, 10001, True, "0", None, 1e308):
        b = copy.deepcopy(base)
        b[vec] = [v, 0, 0, 0, 0, 0]
        yield b
    for box in ([2**31, 0, 0], [2**31 + 1, 0, 0], [-(2**31), 0, 0], [-(2**31) - 1, 0, 0],
                [1.0, 0, 0], [1.5, 0, 0], [True, 0, 0], ["1", 0, 0], [0, 0], [0, 0, 0, 0]):
        b = copy.deepcopy(base)
        b["occupancy"] = {"boxes": [box]}
        yield b
    for occ in ({"boxes": [], "bits": "00"}, {"boxes": None, "bits": None}, {"bits": None},
                {"bits": "ff", "x": 1}, {"boxes": None, "bits": "0f"}, {"bits": 12}):
        b = copy.deepcopy(base)
        b["occupancy"] = occ
        yield b
    if "from" in base:
        yield {"path": [[0] * 6, [0, 0, 1, 0, 0, 0]], "occupancy": {"boxes": []}}
        yield {"path": [[0] * 6], "occupancy": {"boxes": []}}
        yield {"path": [[0] * 6] * 1025, "occupancy": {"boxes": []}}
        yield {"path": [[0] * 6] * 3, "from": [0] * 6, "occupancy": {"boxes": []}}
        yield {"from": [0] * 6, "to": None, "occupancy": {"boxes": []}}
        yield {"from": None, "to": None, "path": [[0] * 6] * 2, "occupancy": {"boxes": []}}
    yield [base]
    yield None


def _raw_bodies(base: dict[str, Any]) -> Iterator[bytes]:
    for v in _variants(base):
        yield json.dumps(v).encode()  # NaN becomes the (non-standard) token NaN
    text = json.dumps(base)
    yield text.encode()[:-1]  # truncated
    yield b""
    yield text.replace('"occupancy"', '"occupancy": 1, "occupancy"', 1).encode()  # doubled


@pytest.mark.parametrize("model_type, base", [(CheckIn, CHECK), (PathIn, PATH)])
def test_mirror_accepts_only_what_pydantic_accepts(model_type: type[BaseModel],
                                                   base: dict[str, Any]) -> None:
    assert model_type in DECODERS  # the mirror matches the model's fields
    accepted = 0
    for raw in _raw_bodies(base):
        fast = decode(model_type, raw)
        try:  # what FastAPI does: json.loads, then validation of the Python value
            slow: BaseModel | None = model_type.model_validate(json.loads(raw))
        except (ValueError, ValidationError):
            slow = None
        if fast is None:
            continue  # FastAPI decides (stricter is allowed)
        accepted += 1
        assert slow is not None, raw
        assert fast == slow and fast.model_fields_set == slow.model_fields_set, raw
        assert fast.model_dump() == slow.model_dump(), raw
    assert accepted >= 10  # the fast decoder is used for the common bodies


@pytest.fixture(scope="module")
def app_client(db_path: Path) -> Iterator[tuple[TestClient, HotPathMiddleware]]:
    app = create_app(ServerSettings(db=db_path, max_body_bytes=200_000))
    with TestClient(app) as client:
        layer: Any = app.middleware_stack
        while not isinstance(layer, HotPathMiddleware):
            layer = layer.app
        yield client, layer


def _roadmap_bodies(db_path: Path) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    with open_store(db_path) as store:
        rm = store.roadmap("SRS")
    rng = np.random.default_rng(3)
    checks, paths = [], []
    for _ in range(20):
        e = int(rng.integers(rm.n_edges))
        a = model.move_from_rad(rm.q_rad[rm.src[e]])
        b = a + model.move_from_rad(model.wrap_angle(rm.q_rad[rm.dst[e]] - rm.q_rad[rm.src[e]]))
        boxes = rm.grid.boxes_from_index(rng.choice(rm.grid.n_bits, 30, replace=False))
        occ = {"boxes": boxes.tolist()}
        checks.append({"from": np.round(a, 9).tolist(), "to": np.round(b, 9).tolist(),
                       "occupancy": occ})
        s, g = (int(v) for v in rng.choice(np.unique(rm.src), 2))
        paths.append({"start": np.round(model.move_from_rad(rm.q_rad[s]), 9).tolist(),
                      "goal": np.round(model.move_from_rad(rm.q_rad[g]), 9).tolist(),
                      "occupancy": occ, "cost": ["time", "hops", "volume"][s % 3],
                      # the roadmap's answer: the fallback's depends on its time budget
                      "resolution": "roadmap"})
    checks.append({"path": [checks[0]["from"], checks[0]["to"], checks[0]["from"]],
                   "occupancy": {"bits": rm.grid.hex_from_words(
                       np.zeros(rm.grid.n_words, dtype=np.uint64))}})
    checks.append(CHECK)  # a computed move
    return checks, paths


def test_front_door_answers_as_fastapi(app_client: tuple[TestClient, HotPathMiddleware],
                                       db_path: Path) -> None:
    """The same body through the front door (``application/json``) and through FastAPI
    (a content type the front door leaves to FastAPI): the same status, headers and bytes."""
    client, door = app_client
    checks, paths = _roadmap_bodies(db_path)
    for route, bodies in (("/v1/check", checks), ("/v1/path", paths)):
        for body in bodies:
            raw = json.dumps(body).encode()
            before = door.served
            fast = client.post(route, content=raw, headers={"content-type": "application/json"})
            assert door.served == before + 1
            slow = client.post(route, content=raw,
                               headers={"content-type": "application/json; charset=utf-8"})
            assert door.served == before + 1
            assert fast.status_code == slow.status_code == 200
            if route == "/v1/path":  # elapsed_ms is a measurement (and so the length)
                assert fast.headers["content-type"] == slow.headers["content-type"]
                f, s = fast.json(), slow.json()
                assert f.pop("elapsed_ms") >= 0 and s.pop("elapsed_ms") >= 0
                assert f == s
            else:
                assert fast.headers == slow.headers
                assert fast.content == slow.content


def test_front_door_leaves_errors_to_fastapi(
        app_client: tuple[TestClient, HotPathMiddleware]) -> None:
    client, door = app_client
    before = door.served
    # a bound the endpoint checks (ValueError -> 422 from server.errors)
    too_long = {"path": [[0] * 6, [0, 0, 1, 0, 0, 0]] * 40, "occupancy": {"boxes": []}}
    r = client.post("/v1/check", json=too_long)
    assert r.status_code == 422 and "path" in r.json()["detail"]
    # a body the mirror refuses: pydantic's error naming the field
    r = client.post("/v1/check", json={**CHECK, "units": "deg"})
    assert r.status_code == 422 and "units" in r.json()["detail"]
    # not JSON: 400
    r = client.post("/v1/check", content=b"{", headers={"content-type": "application/json"})
    assert r.status_code == 400
    # over the body limit: 413
    r = client.post("/v1/check", json={**CHECK, "occupancy": {"boxes": [[0, 0, 0]] * 30000}})
    assert r.status_code == 413
    assert door.served == before
    metrics = client.get("/metrics").text
    assert 'route="/v1/check",status="422"' in metrics.replace('method="POST",', "")


def test_front_door_needs_the_token(db_path: Path) -> None:
    app = create_app(ServerSettings(db=db_path, token="tok"))
    with TestClient(app) as client:
        assert client.post("/v1/check", json=CHECK).status_code == 401
        r = client.post("/v1/check", json=CHECK, headers={"authorization": "Bearer nope"})
        assert r.status_code == 401
        r = client.post("/v1/check", json=CHECK, headers={"authorization": "Bearer tok"})
        assert r.status_code == 200


def _cloud_queries(db_path: Path) -> tuple[list[str], list[str]]:
    """(queries the front door serves, near-misses it must leave to FastAPI)."""
    with open_store(db_path) as store:
        rm = store.roadmap("SRS")
        ids = store.milestones("SRS").ids
    served = []
    for e in range(0, rm.n_edges, max(1, rm.n_edges // 12)):
        a, b = int(ids[rm.src[e]]), int(ids[rm.dst[e]])
        served += [f"from_id={a}&to_id={b}", f"connection=SRS&units=rad&to_id={b}&from_id={a}"]
    a, b = int(ids[rm.src[0]]), int(ids[rm.dst[0]])
    served += [f"from_id={a}&to=0,0,1,0,0,0", "from=0,0,0,0,0,0&to=0,0,1,1,0,0",
               "from=0,0,0,0,0,0&to=0,0,1,1,0,0&units=rad",
               f"from_id={a}&to_id={a}", f"from_id={b}&to_id={a}"]
    leave = [f"from_id=0{a}&to_id={b}", f"from_id=%3{a}&to_id={b}", f"from_id=+{a}&to_id={b}",
             f"from_id={a}&to_id={b}&extra=1", f"from_id={a}&from_id={a}&to_id={b}",
             f"from_id={a}&to_id={b}&", f"&from_id={a}&to_id={b}", f"from_id={a}&&to_id={b}",
             f"from_id=&to_id={b}", f"from_id&to_id={b}", f"from_id={a}&to_id={b}&units=deg",
             f"connection=srs&from_id={a}&to_id={b}", f"from_id={a}.0&to_id={b}",
             f"from_id=-{a}&to_id={b}", f"from_id=2147483649&to_id={b}",
             f"from_id={a}&to_id={b}&connection=", "from=0,0,0,0,0,0&to=0+0,1,1,0,0",
             "from=0,0,0,0,0,0&to=0%2C0,1,1,0,0", "from=" + "0," * 120 + f"0&to_id={b}",
             f"from_id={a}%26to_id={b}", f"from_id={a};to_id={b}"]
    # refused by the front door, answered (an error or not) by FastAPI:
    leave += [f"from_id={a}", "", f"from=0,0,0,0,0,0&from_id={a}&to_id={b}",
              "from_id=2147483648&to_id=0", "from=0,0,x,0,0,0&to=0,0,0,0,0,0",
              f"from_id={a}&to=0,0,9,0,0,0"]
    return served, leave


def test_front_door_serves_cloud_queries_as_fastapi(
        app_client: tuple[TestClient, HotPathMiddleware], db_path: Path) -> None:
    """GET /v1/cloud through the front door and through FastAPI (the same query with an
    unknown parameter, which FastAPI ignores and the front door leaves to it): the same
    status, headers and bytes; near-miss queries are left to FastAPI."""
    client, door = app_client
    served, leave = _cloud_queries(db_path)
    for q in served:
        before = door.served
        fast = client.get(f"/v1/cloud?{q}")
        assert door.served == before + 1, q
        again = client.get(f"/v1/cloud?{q}")  # a stored cloud: its kept bytes
        slow = client.get(f"/v1/cloud?{q}&zz=1")
        assert door.served == before + 2, q
        assert fast.status_code == slow.status_code == 200, (q, fast.text)
        assert fast.headers == slow.headers == again.headers, q
        assert fast.content == slow.content == again.content, q
    for q in leave:
        before = door.served
        r = client.get(f"/v1/cloud?{q}")
        assert door.served == before, q
        assert r.status_code in (200, 422), (q, r.text)
    assert 'route="/v1/cloud",status="200"' in client.get("/metrics").text.replace(
        'method="GET",', "")


def test_cloud_bytes_are_fastapis_response_model(
        app_client: tuple[TestClient, HotPathMiddleware], db_path: Path) -> None:
    """The route's bytes (kept or not) are what FastAPI makes of its response model."""
    client, _ = app_client
    app: Any = client.app
    route: Any = next(c.original_route for c in iter_route_contexts(app.router.routes)
                 if c.path == "/v1/cloud")
    served, _ = _cloud_queries(db_path)
    for q in served:
        for _ in range(2):
            r = client.get(f"/v1/cloud?{q}")
            value, errors = route.response_field.validate(r.json(), {}, loc=("response",))
            assert not errors
            assert r.content == route.response_field.serialize_json(value, by_alias=True), q


def test_kept_cloud_bytes_follow_the_served_roadmap(
        app_client: tuple[TestClient, HotPathMiddleware], db_path: Path) -> None:
    """``Supervisor.use`` (another ConnectionData) makes the kept bytes of the old one
    unused: the next answer is built again, then kept for the new one."""
    from server.routes.cloud import STORED
    from server.state import ConnectionData

    client, _ = app_client
    app: Any = client.app
    sup = app.state.supervisor
    old = sup.connection(model.Connection.SRS)
    q = _cloud_queries(db_path)[0][0]
    a, b = (int(v.split("=")[1]) for v in q.split("&"))
    key = (model.Connection.SRS, "move", a, b)
    first = client.get(f"/v1/cloud?{q}").content
    assert STORED.get(sup, key, old) == first
    new = ConnectionData.of(old.roadmap, old.milestones)
    sup.use(model.Connection.SRS, new)
    try:
        assert STORED.get(sup, key, new) is None
        assert client.get(f"/v1/cloud?{q}").content == first
        assert STORED.get(sup, key, new) == first
    finally:
        sup.use(model.Connection.SRS, old)


def test_one_write_transport_joins_head_and_body() -> None:
    async def run() -> list[bytes]:
        loop = asyncio.get_running_loop()
        a, b = socket.socketpair()
        transport, _ = await loop.create_connection(asyncio.Protocol, sock=a)
        w = OneWriteTransport(transport, loop)  # type: ignore[arg-type]
        b.setblocking(False)
        got = []
        head = b"HTTP/1.1 200 OK\r\ncontent-length: 2\r\n\r\n"
        w.write(head)
        with pytest.raises(BlockingIOError):  # held, not sent
            b.recv(1000)
        w.write(b"{}")
        await asyncio.sleep(0.01)
        got.append(b.recv(1000))
        w.write(b"HTTP/1.1 100 Continue\r\n\r\n")  # nothing follows: sent after one turn
        await asyncio.sleep(0.01)
        got.append(b.recv(1000))
        w.close()
        b.close()
        return got

    got = asyncio.run(run())
    assert got == [b"HTTP/1.1 200 OK\r\ncontent-length: 2\r\n\r\n{}",
                   b"HTTP/1.1 100 Continue\r\n\r\n"]


def test_one_write_protocol_serves_the_app(db_path: Path) -> None:
    """uvicorn with the protocol: keep-alive requests, and ``Expect: 100-continue``."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    config = uvicorn.Config(create_app(ServerSettings(db=db_path)), host="127.0.0.1",
                            port=port, log_level="warning", http=OneWriteHttpToolsProtocol)
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    try:
        deadline = time.monotonic() + 60
        while not server.started:
            assert thread.is_alive() and time.monotonic() < deadline
            time.sleep(0.02)
        raw = json.dumps(CHECK).encode()
        with socket.create_connection(("127.0.0.1", port), timeout=30) as c:
            for _ in range(3):
                c.sendall(b"POST /v1/check HTTP/1.1\r\nhost: x\r\ncontent-type: "
                          b"application/json\r\ncontent-length: %d\r\n\r\n" % len(raw) + raw)
                assert _response(c)[0] == 200
            c.sendall(b"POST /v1/check HTTP/1.1\r\nhost: x\r\ncontent-type: application/json"
                      b"\r\nexpect: 100-continue\r\ncontent-length: %d\r\n\r\n" % len(raw))
            assert c.recv(1000).startswith(b"HTTP/1.1 100 Continue\r\n\r\n")
            c.sendall(raw)
            status, body = _response(c)
            assert status == 200 and json.loads(body)["segments"][0]["source"] == "computed"
    finally:
        server.should_exit = True
        thread.join(10)
        assert not thread.is_alive()


def _response(c: socket.socket) -> tuple[int, bytes]:
    buf = b""
    while b"\r\n\r\n" not in buf:
        buf += c.recv(65536)
    head, rest = buf.split(b"\r\n\r\n", 1)
    length = next(int(line.split(b":")[1]) for line in head.split(b"\r\n")
                  if line.lower().startswith(b"content-length:"))
    while len(rest) < length:
        rest += c.recv(65536)
    return int(head[9:12]), rest


def test_box_list_bitset_equals_the_numpy_one() -> None:
    """``Grid.words_from_box_list`` (the occupancy of a request, in plain Python): the same
    bitset as ``words_from_boxes`` and the same error for anything off."""
    from roombots.model.grid import Grid

    rng = np.random.default_rng(7)
    for grid in (Grid.centred((4, 4, 4)), Grid((-1, 2, 0), (3, 5, 2)), Grid((0, 0, 0), (8, 8, 1))):
        for n in (0, 1, 10, 60, 300):
            boxes = rng.integers(np.array(grid.lo), np.array(grid.hi) + 1, size=(n, 3)).tolist()
            fast, slow = grid.words_from_box_list(boxes), grid.words_from_boxes(boxes)
            assert fast.dtype == slow.dtype and fast.tolist() == slow.tolist()
            assert fast.flags.writeable
            assert grid.words_from_hex(grid.hex_from_words(fast)).tolist() == slow.tolist()
        outside = [list(grid.lo), [grid.hi[0] + 1, grid.lo[1], grid.lo[2]]]
        for bad in (outside, [[1.5, 0, 0]], [[0, 0]], [[0, 0, 0, 0]], [1, 2, 3]):
            try:
                want: Any = grid.words_from_boxes(bad).tolist()
            except ValueError as e:
                want = str(e)
            try:
                got: Any = grid.words_from_box_list(bad).tolist()  # type: ignore[arg-type]
            except ValueError as e:
                got = str(e)
            assert got == want, bad


def test_row_of_q_memo_answers_as_the_index(db_path: Path) -> None:
    """``MilestoneIndex.row_of_q`` memoised by the vector's bytes: the same answers, asked
    once or again, for milestones, near-misses, turns of 2π and other dtypes."""
    from roombots.planning.lookup import default_index

    with open_store(db_path) as store:
        rm = store.roadmap("SRS")
    index = default_index(rm)
    rng = np.random.default_rng(11)
    qs = [rm.q_rad[r].copy() for r in range(rm.n_milestones)]
    qs += [q + rng.normal(0, 1e-7, 6) for q in qs[:20]] + [q + 2 * np.pi for q in qs[:20]]
    qs += [q + 1e-3 for q in qs[:20]]
    for q in qs:
        want = index._row_of_q(q)
        assert index.row_of_q(q) == want and index.row_of_q(q) == want
        assert index.row_of_q(q.astype(np.float32).astype(np.float64)) == index._row_of_q(
            q.astype(np.float32).astype(np.float64))
    assert any(index.row_of_q(q) is None for q in qs)


@contextmanager
def _uvicorn(app: Any, protocol: type) -> Iterator[int]:
    """``app`` served by uvicorn with ``protocol`` in a thread (no access log, as
    ``roombots serve``); yields the port, stops the server after."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    config = uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning",
                            access_log=False, http=protocol)
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    try:
        deadline = time.monotonic() + 60
        while not server.started:
            assert thread.is_alive() and time.monotonic() < deadline
            time.sleep(0.02)
        yield port
    finally:
        server.should_exit = True
        thread.join(10)
        assert not thread.is_alive()


class _Conn:
    """A raw keep-alive HTTP/1.1 connection that reads whole responses (by length)."""

    def __init__(self, port: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=30)
        self.buf = b""

    def response(self) -> bytes:
        while b"\r\n\r\n" not in self.buf:
            data = self.sock.recv(65536)
            assert data, "connection closed"
            self.buf += data
        head, rest = self.buf.split(b"\r\n\r\n", 1)
        length = next((int(line.split(b":")[1]) for line in head.split(b"\r\n")
                       if line.lower().startswith(b"content-length:")), 0)
        while len(rest) < length:
            data = self.sock.recv(65536)
            assert data, "connection closed"
            rest += data
        self.buf = rest[length:]
        return head + b"\r\n\r\n" + rest[:length]

    def closed(self) -> bool:
        return self.sock.recv(1) == b""


def _post(path: bytes, body: Any, extra: bytes = b"",
          content_type: bytes = b"application/json") -> bytes:
    raw = body if isinstance(body, bytes) else json.dumps(body).encode()
    return (b"POST %s HTTP/1.1\r\nhost: x\r\ncontent-type: %s\r\n%scontent-length: %d\r\n\r\n"
            % (path, content_type, extra, len(raw)) + raw)


def _comparable(response: bytes) -> bytes:
    """A response without what differs from one answer to the next: the date, and a
    path's ``elapsed_ms`` (a measurement, and so its length)."""
    response = re.sub(rb"\r\ndate: [^\r]*", b"\r\ndate: -", response)
    if b'"elapsed_ms":' in response:
        response = re.sub(rb'"elapsed_ms":[-+.e0-9]+', b'"elapsed_ms":-', response)
        response = re.sub(rb"\r\ncontent-length: \d+", b"\r\ncontent-length: -", response)
    return response


def test_lean_protocol_answers_as_uvicorn(db_path: Path) -> None:
    """The same raw requests on one keep-alive connection to uvicorn with the lean protocol
    and with the one-write protocol (uvicorn's own handling, one write): the same bytes.
    The hot well-formed requests are answered in the parser; everything else (errors, other
    routes, HTTP/1.0, pipelined requests behind one in flight, a move computed in a
    thread, ``Connection: close``) is answered by uvicorn and FastAPI as before."""
    checks, paths = _roadmap_bodies(db_path)
    clouds, _ = _cloud_queries(db_path)
    # checks[-2:]: moves not all in the tiny database (a cloud computed in a thread)
    hot = ([_post(b"/v1/check", b) for b in checks[:-2]]
           + [_post(b"/v1/path", b) for b in paths[:6]]
           + [b"GET /v1/cloud?%s HTTP/1.1\r\nhost: x\r\n\r\n" % q.encode() for q in clouds[:6]])
    others = [
        _post(b"/v1/check", checks[-2]),  # computed moves: FastAPI's, in a task
        _post(b"/v1/check", checks[-1]),
        _post(b"/v1/check", {**CHECK, "units": "deg"}),  # 422 naming the field
        _post(b"/v1/check", b"{"),  # 400
        _post(b"/v1/check", {"path": [[0] * 6, [0, 0, 1, 0, 0, 0]] * 40,
                             "occupancy": {"boxes": []}}),  # the endpoint's ValueError: 422
        _post(b"/v1/check", checks[0], content_type=b"application/json; charset=utf-8"),
        _post(b"/v1/check", checks[0]).replace(b"HTTP/1.1", b"HTTP/1.0", 1),
        b"GET /v1/cloud?from_id=0&to_id=0&to_id=1 HTTP/1.1\r\nhost: x\r\n\r\n",
        b"GET /healthz HTTP/1.1\r\nhost: x\r\n\r\n",
    ]
    pipelined = hot[0] + others[2] + hot[1] + hot[-1] + others[8] + hot[2]
    last = _post(b"/v1/path", paths[0], extra=b"connection: close\r\n")

    def exchange(protocol: type) -> tuple[list[bytes], int, int]:
        app = create_app(ServerSettings(db=db_path))
        with _uvicorn(app, protocol) as port:
            conn = _Conn(port)
            try:
                got = []
                for raw in [*hot, *others[:6]]:
                    conn.sock.sendall(raw)
                    got.append(conn.response())
                conn.sock.sendall(pipelined)
                got += [conn.response() for _ in range(6)]
                conn.sock.sendall(last)
                got.append(conn.response())
                assert conn.closed()
                one_oh = _Conn(port)  # HTTP/1.0: answered, then closed
                one_oh.sock.sendall(others[6])
                got.append(one_oh.response())
                assert one_oh.closed()
                one_oh.sock.close()
            finally:
                conn.sock.close()
            door = front_door(app)
            return got, door.served, door.served_in_parser

    lean, served, in_parser = exchange(LeanHttpProtocol)
    plain, served_plain, in_parser_plain = exchange(OneWriteHttpToolsProtocol)
    assert len(lean) == len(plain) == len(hot) + 6 + 6 + 2
    for a, b in zip(lean, plain, strict=True):
        assert _comparable(a) == _comparable(b)
    statuses = [r[9:12] for r in lean]
    assert set(statuses[:len(hot)]) == {b"200"}
    assert statuses[len(hot):len(hot) + 5] == [b"200", b"200", b"422", b"400", b"422"]
    assert statuses[len(hot) + 6:len(hot) + 12] == [b"200", b"422", b"200", b"200", b"200",
                                                    b"200"]
    assert b"connection: close" in lean[-2] and b"connection: close" in lean[-1]
    # in the parser: every hot request sent alone, and the first pipelined one (the others
    # wait behind the 422, which is FastAPI's, and take uvicorn's queue)
    assert in_parser == len(hot) + 1 and in_parser_plain == 0
    # the front door in the ASGI app: the same hot requests, the computed moves (in a
    # task), the request over HTTP/1.0 and the one with Connection: close
    assert served_plain == len(hot) + 4 + 2 + 2
    assert served == served_plain - 2  # the computed moves are FastAPI's with the lean one


def test_heuristic_memo_answers_as_the_kernel(db_path: Path) -> None:
    """``planner.heuristic`` (memoised per goal and cost, the A* of every /v1/path): the
    kernel's array for every goal and cost, asked twice, each call a copy of its own."""
    from roombots import model as rmodel
    from roombots.planning import planner

    with open_store(db_path) as store:
        rm = store.roadmap("SRS")
    prep = planner._prepared(rm)
    for cost, mode in (("hops", 0), ("volume", 1), ("time", 2)):
        for goal in range(rm.n_milestones):
            fresh = planner._heuristic_kernel(
                rm.q_rad, rm.end_position, goal, prep.max_joint_step, prep.max_end_step,
                rmodel.MAX_SPEED, prep.time_alpha, prep.min_cost[cost], mode)
            first = planner.heuristic(rm, goal, cost)
            first[:] = -1.0  # the caller's own copy: the memo is not changed
            again = planner.heuristic(rm, goal, cost)
            assert np.array_equal(again, fresh) and again.tobytes() == fresh.tobytes()
    # bounded: 3 x 1296 arrays of 10 kB are more than the bound, the memo started again
    assert 0 < len(prep.heuristics) <= planner.HEURISTIC_MEMO_BYTES // (8 * rm.n_milestones)
    with pytest.raises(KeyError):
        planner.heuristic(rm, 0, "speed")  # type: ignore[arg-type]
