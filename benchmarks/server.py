"""Speed of the supervisor: path queries in process, and /v1/check and /v1/path over HTTP.

(a) In process, on the default database: random start/goal milestones and random obstacle
    sets (10-60 occupied boxes around the metamodule); p50/p99 of A* (masked edges, the
    server's default, and lazy edge tests) and of the report's greedy search on the same
    queries. Targets: A* p50 <= 1 ms, p99 <= 5 ms.
(b) Over HTTP: a real ``roombots serve`` (uvicorn) process on 127.0.0.1, 32 concurrent
    keep-alive clients (raw HTTP/1.1 asyncio protocols), a bounded number of requests:
    /v1/check (a database edge in an occupancy) and /v1/path.
    Targets: check >= 1500 req/s, path >= 300 req/s, p99 <= 50 ms, 0 errors.

Writes ``benchmarks/out/server.json`` and ``docs/results/server.md``. Run (quiet machine):
``python benchmarks/server.py`` (``--quick`` for a short check that it works).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import platform
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from pydantic_core import from_json

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from db import DEFAULT_DB_PATH  # noqa: E402
from db.store import open_store  # noqa: E402
from roombots import model  # noqa: E402
from roombots.planning import planner  # noqa: E402
from roombots.planning.roadmap import Roadmap  # noqa: E402

OUT_JSON = ROOT / "benchmarks" / "out" / "server.json"
OUT_MD = ROOT / "docs" / "results" / "server.md"
HAND_WRITTEN = "<!-- Written by hand below this line: benchmarks/server.py keeps it. -->"


def percentiles(ms: list[float]) -> dict[str, float]:
    a = np.asarray(ms, dtype=np.float64)
    if not len(a):
        return {"p50_ms": float("nan"), "p99_ms": float("nan"), "mean_ms": float("nan")}
    return {"p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)),
            "mean_ms": float(a.mean()), "max_ms": float(a.max())}


def random_queries(rm: Roadmap, n: int, seed: int) -> list[tuple[int, int, np.ndarray]]:
    """(start, goal, occupancy words) with 10-60 occupied boxes within 3 boxes of the root
    box (the metamodule's neighbourhood), never on the root box itself."""
    rng = np.random.default_rng(seed)
    grid = rm.grid
    sources = np.unique(rm.src)
    all_boxes = grid.boxes_from_index(np.arange(grid.n_bits))
    near = all_boxes[(np.abs(all_boxes).max(axis=1) <= 3) & (np.abs(all_boxes).sum(axis=1) > 0)]
    out = []
    for _ in range(n):
        s, g = (int(v) for v in rng.choice(sources, size=2))
        k = int(rng.integers(10, 61))
        occ = near[rng.choice(len(near), size=min(k, len(near)), replace=False)]
        out.append((s, g, grid.words_from_boxes(occ)))
    return out


def bench_in_process(rm: Roadmap, n: int, seed: int, db: Path) -> dict[str, Any]:
    from pydantic_core import to_json

    from server.routes.path import plan_json
    from server.schemas import PathIn
    from server.settings import ServerSettings
    from server.state import Supervisor

    queries = random_queries(rm, n, seed)
    planner.prepare(rm)
    sup = Supervisor(open_store(db), ServerSettings(db=db))
    srm = sup.connection(rm.connection).roadmap
    planner.prepare(srm)
    grid = rm.grid

    def served(s: int, g: int, o: np.ndarray) -> tuple[str, int]:
        body = PathIn.model_validate({
            "connection": rm.connection.value,
            "start": model.move_from_rad(rm.q_rad[s]).tolist(),
            "goal": model.move_from_rad(rm.q_rad[g]).tolist(),
            "occupancy": {"bits": grid.hex_from_words(o)}, "resolution": "roadmap"})
        out = plan_json(sup, body)
        to_json(out)
        return str(out["status"]), int(out["edges_checked"])

    def planned(res: planner.PathResult) -> tuple[str, int]:
        return res.status.value, res.edges_checked

    runs = {
        "astar_mask": lambda s, g, o: planned(planner.astar(
            rm, s, g, o, "time", planner.PlannerSettings(edge_check="mask"))),
        "astar_lazy": lambda s, g, o: planned(planner.astar(
            rm, s, g, o, "time", planner.PlannerSettings(edge_check="lazy"))),
        "greedy_report": lambda s, g, o: planned(planner.greedy_report(rm, s, g, o, "time")),
        "server_astar": served,
    }
    out: dict[str, Any] = {"queries": n, "milestones": rm.n_milestones, "edges": rm.n_edges}
    for name, fn in runs.items():
        fn(*queries[0])  # warm up (numba, per-roadmap tables)
        times, statuses, checked = [], {}, []
        for s, g, o in queries:
            t0 = time.perf_counter()
            status, n_checked = fn(s, g, o)
            times.append((time.perf_counter() - t0) * 1e3)
            statuses[status] = statuses.get(status, 0) + 1
            checked.append(n_checked)
        out[name] = {**percentiles(times), "statuses": statuses,
                     "edges_checked_mean": float(np.mean(checked))}
    return out


def bench_asgi(db: Path, rm: Roadmap, n: int, seed: int) -> dict[str, Any]:
    """CPU time (µs) per request of the ASGI app in process, without HTTP: the app called
    with an HTTP scope, a ``receive`` giving the body and a ``send`` keeping the messages,
    on the bodies of the HTTP runs (the best of 3 passes of ``n`` requests per route; CPU
    time, not wall: other work on the machine costs wall time, not this process's CPU)."""
    from server.app import create_app
    from server.settings import ServerSettings

    checks, paths = http_bodies(rm, 200, seed)
    targets = cloud_targets(db, rm, 200, seed)
    reqs: dict[str, list[tuple[str, bytes, bytes | None]]] = {
            "check": [("/v1/check", b"", json.dumps(b).encode()) for b in checks],
            "path": [("/v1/path", b"", json.dumps(b).encode()) for b in paths],
            "cloud": [(t.split("?")[0], t.split("?")[1].encode(), None) for t in targets]}
    app = create_app(ServerSettings(db=db))

    async def call(path: str, query: bytes, body: bytes | None) -> int:
        headers = [(b"host", b"127.0.0.1")]
        if body is not None:
            headers += [(b"content-type", b"application/json"),
                        (b"content-length", str(len(body)).encode())]
        scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1",
                 "method": "GET" if body is None else "POST", "scheme": "http",
                 "path": path, "raw_path": path.encode(), "query_string": query,
                 "root_path": "", "headers": headers, "client": ("127.0.0.1", 1),
                 "server": ("127.0.0.1", 80), "state": {}}
        status = 0

        async def receive() -> Any:
            return {"type": "http.request", "body": body or b"", "more_body": False}

        async def send(message: Any) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = int(message["status"])

        await app(scope, receive, send)
        return status

    async def run() -> dict[str, Any]:
        out: dict[str, Any] = {"requests_per_pass": n}
        async with app.router.lifespan_context(app):
            for name, rs in reqs.items():
                for r in rs:  # warm up: every body once (numba, per-edge caches)
                    if await call(*r) != 200:
                        raise RuntimeError(f"{name}: not a 200 in process")
                best = float("inf")
                for _ in range(3):
                    t0 = time.process_time()
                    for i in range(n):
                        await call(*rs[i % len(rs)])
                    best = min(best, (time.process_time() - t0) / n * 1e6)
                out[name] = best
        return out

    return asyncio.run(run())


class _FakeTransport:
    """Enough of an asyncio transport for a uvicorn protocol in process: keeps what is
    written (``responses`` counts the writes that start a response)."""

    def __init__(self) -> None:
        self.responses = 0
        self.last = b""

    def write(self, data: bytes) -> None:
        if data.startswith(b"HTTP/1.1 "):
            self.responses += 1
        self.last = bytes(data)

    def get_extra_info(self, name: str, default: Any = None) -> Any:
        return {"sockname": ("127.0.0.1", 8000), "peername": ("127.0.0.1", 50000)}.get(
            name, default)

    def is_closing(self) -> bool:
        return False

    def close(self) -> None:
        pass

    def pause_reading(self) -> None:
        pass

    def resume_reading(self) -> None:
        pass


def bench_protocol(db: Path, rm: Roadmap, n: int, seed: int) -> dict[str, Any]:
    """CPU time (µs) per request of the worker's Python side in process: the raw HTTP bytes
    of the HTTP runs fed to uvicorn's protocol as ``roombots serve`` configures it
    (``server.fasthttp.LeanHttpProtocol``) and to the one-write protocol without the lean
    lane (uvicorn's own request cycle, task and the ASGI app), on a fake transport, on
    uvloop; every answer must be a 200. Without the kernel's loopback TCP and the event
    loop's waiting, so the figure changes little with the load on the machine (best of 3
    passes of ``n`` requests per route)."""
    import uvicorn
    from uvicorn.server import ServerState

    from server.app import create_app
    from server.fasthttp import LeanHttpProtocol, OneWriteHttpToolsProtocol
    from server.settings import ServerSettings

    checks, paths = http_bodies(rm, 200, seed)
    raws = {"check": post_requests("127.0.0.1", 8000, "/v1/check", checks),
            "path": post_requests("127.0.0.1", 8000, "/v1/path", paths),
            "cloud": get_requests("127.0.0.1", 8000, cloud_targets(db, rm, 200, seed))}
    app = create_app(ServerSettings(db=db))

    async def one(proto: Any, transport: _FakeTransport, raw: bytes) -> None:
        want = transport.responses + 1
        proto.data_received(raw)
        while transport.responses < want:  # the ASGI task's turns of the loop
            await asyncio.sleep(0)
        if transport.last[9:12] != b"200":
            raise RuntimeError(f"{type(proto).__name__}: not a 200 in process")

    async def run() -> dict[str, Any]:
        loop = asyncio.get_running_loop()
        out: dict[str, Any] = {"requests_per_pass": n}
        config = uvicorn.Config(app, access_log=False, log_level="warning")
        config.load()
        async with app.router.lifespan_context(app):
            for label, cls in (("lean", LeanHttpProtocol),
                               ("one_write", OneWriteHttpToolsProtocol)):
                state = ServerState()
                state.default_headers = [(b"date", b"Tue, 15 Dec 2026 12:00:00 GMT"),
                                         (b"server", b"uvicorn")]
                transport = _FakeTransport()
                proto = cls(config, state, {}, _loop=loop)  # type: ignore[arg-type]
                proto.connection_made(transport)  # type: ignore[arg-type]

                for name, rs in raws.items():
                    for r in rs:  # warm up: every request once
                        await one(proto, transport, r)
                    best = float("inf")
                    for _ in range(3):
                        t0 = time.process_time()
                        for i in range(n):
                            await one(proto, transport, rs[i % len(rs)])
                        best = min(best, (time.process_time() - t0) / n * 1e6)
                    out[f"{name}_{label}"] = best
                proto._unset_keepalive_if_required()
        return out

    try:
        import uvloop
        factory: Any = uvloop.new_event_loop
    except ImportError:  # pragma: no cover
        factory = None
    with asyncio.Runner(loop_factory=factory) as runner:
        return runner.run(run())  # type: ignore[no-any-return]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_uvicorn(db: Path, port: int, workers: int) -> subprocess.Popen[bytes]:
    """The server as shipped: ``roombots serve`` (uvicorn, uvloop and httptools when
    installed, no access log), without the viewer."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "cli", "serve", "--db", str(db), "--host", "127.0.0.1",
           "--port", str(port), "--workers", str(workers), "--no-viewer", "--no-build"]
    proc = subprocess.Popen(cmd, env=env, cwd=ROOT, stderr=subprocess.DEVNULL)
    import httpx

    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"uvicorn exited with {proc.returncode}")
        try:
            if httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=1).status_code == 200:
                return proc
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    proc.kill()
    raise RuntimeError("uvicorn did not become healthy in 120 s")


class _Client(asyncio.Protocol):
    """One keep-alive HTTP/1.1 connection of :func:`load`: sends a request, parses the
    response (status line, ``Content-Length``, body) as it arrives, and hands it back."""

    def __init__(self, run: _Load, k: int) -> None:
        self.run = run
        self.i = k
        self.buf = bytearray()
        self.body_at = -1
        self.end = -1
        self.status = 0
        self.t0 = 0.0
        self.pending = False
        self.transport: Any = None  # uvloop's transports do not subclass asyncio's
        self.closed = run.loop.create_future()

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport

    def send_next(self) -> None:
        run = self.run
        if run.sent >= run.total or time.perf_counter() >= run.t_end:
            self.transport.close()
            return
        raw = run.raws[self.i % len(run.raws)]
        self.i += run.clients
        self.pending = True
        if run.rate is None:  # closed loop: the next request as soon as the answer is in
            run.sent += 1
            self.t0 = time.perf_counter()
            self.transport.write(raw)
            return
        # Paced: request n is due at start + n / rate (over all clients); its latency
        # counts from that due time, so a late send (every client busy) is not hidden.
        due = run.t_start + run.sent / run.rate
        run.sent += 1
        self.t0 = due
        delay = due - time.perf_counter()
        if delay > 0:
            run.loop.call_later(delay, self.transport.write, raw)
        else:
            self.transport.write(raw)

    def data_received(self, data: bytes) -> None:
        self.buf += data
        if self.end < 0:
            head_end = self.buf.find(b"\r\n\r\n")
            if head_end < 0:
                return
            head = bytes(self.buf[:head_end])
            length = -1
            try:
                self.status = int(head[9:12])
                for line in head.split(b"\r\n")[1:]:
                    if line[:15].lower() == b"content-length:":
                        length = int(line[15:])
            except ValueError:
                length = -1
            if length < 0:  # no length: not a response this benchmark accepts
                self.pending = False
                self.run.finish(self.t0, False)
                self.transport.close()
                return
            self.body_at = head_end + 4
            self.end = self.body_at + length
        if len(self.buf) < self.end:
            return
        body = bytes(self.buf[self.body_at:self.end])
        del self.buf[:self.end]
        self.end = -1
        self.pending = False
        ok = self.status == 200
        if ok:
            try:
                from_json(body)  # every response must be valid JSON
            except ValueError:
                ok = False
        self.run.finish(self.t0, ok)
        self.send_next()

    def connection_lost(self, exc: Exception | None) -> None:
        if self.pending:  # closed before the whole response arrived
            self.pending = False
            self.run.finish(self.t0, False)
        if not self.closed.done():
            self.closed.set_result(None)


class _Load:
    """Shared state of one :func:`load` run."""

    def __init__(self, loop: asyncio.AbstractEventLoop, raws: list[bytes], clients: int,
                 total: int, max_s: float, rate: float | None = None) -> None:
        self.loop = loop
        self.rate = rate
        self.t_start = time.perf_counter()
        self.raws = raws
        self.clients = clients
        self.total = total
        self.sent = 0
        self.t_end = time.perf_counter() + max_s
        self.latencies: list[float] = []
        self.spans: list[tuple[float, float]] = []
        self.errors = 0

    def finish(self, t0: float, ok: bool) -> None:
        now = time.perf_counter()
        self.latencies.append((now - t0) * 1e3)
        self.spans.append((t0, now))
        self.errors += 0 if ok else 1


IDLE_S = 10.0
"""Seconds the freeze meter runs alone before the server starts (the idle baseline)."""
FREEZE_MS = 10.0
"""A gap of at least this much in the freeze meter's 1 ms sleeps is a machine freeze."""


def _freeze_meter(conn: Any, threshold_ms: float) -> None:  # pragma: no cover (subprocess)
    """Sleeps 1 ms at a time until told to stop and sends back every gap longer than
    ``threshold_ms`` as (start, end) on the ``perf_counter`` clock (CLOCK_MONOTONIC: the
    same in every process). It asks for real-time priority, so that on a machine with a
    free core a gap means the whole machine stopped (the hypervisor), not our scheduling."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        policy = "SCHED_FIFO"
    except (AttributeError, OSError):
        policy = "normal"
    gaps: list[tuple[float, float]] = []
    prev = time.perf_counter()
    while not conn.poll():
        time.sleep(0.001)
        now = time.perf_counter()
        if (now - prev) * 1e3 >= threshold_ms:
            gaps.append((prev, now))
        prev = now
    conn.send({"policy": policy, "gaps": gaps})


class FreezeMeter:
    """Context manager running :func:`_freeze_meter` in a separate process: the machine's
    own stalls (a virtual machine's vCPUs descheduled by the host), the baseline a latency
    tail has to be read against. ``result`` after exit: policy and gaps."""

    def __enter__(self) -> FreezeMeter:
        import multiprocessing as mp

        ctx = mp.get_context("fork" if sys.platform.startswith("linux") else "spawn")
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_freeze_meter, args=(child, FREEZE_MS), daemon=True)
        self.proc.start()
        time.sleep(0.05)
        self.result: dict[str, Any] = {"policy": "none", "gaps": []}
        return self

    def __exit__(self, *exc: object) -> None:
        self.conn.send("stop")
        if self.conn.poll(5):
            self.result = self.conn.recv()
        self.proc.join(5)


def freeze_summary(gaps: list[tuple[float, float]], spans: list[tuple[float, float]],
                   latencies: list[float], wall_s: float) -> dict[str, Any]:
    """Machine freezes during a run, and the latency percentiles of the requests whose
    span (due or sent -> answered) overlaps no freeze."""
    g = np.asarray(gaps, dtype=np.float64).reshape(-1, 2)
    sp = np.asarray(spans, dtype=np.float64).reshape(-1, 2)
    hit = np.zeros(len(sp), dtype=np.bool_)
    for a, b in g:
        hit |= (sp[:, 0] < b) & (sp[:, 1] > a)
    lat = np.asarray(latencies, dtype=np.float64)
    clear = percentiles(lat[~hit].tolist()) if len(lat) else {}
    dur = (g[:, 1] - g[:, 0]) * 1e3
    return {"freezes": len(g), "freeze_max_ms": float(dur.max()) if len(dur) else 0.0,
            "freeze_total_ms": float(dur.sum()),
            "freezes_per_s": len(g) / wall_s if wall_s else 0.0,
            "requests_overlapping_a_freeze": int(hit.sum()),
            "p99_ms_outside_freezes": clear.get("p99_ms", float("nan")),
            "p50_ms_outside_freezes": clear.get("p50_ms", float("nan"))}


def server_cpu_s(pid: int) -> float | None:
    """CPU seconds (user + system) used so far by process ``pid`` and its children that are
    alive (the uvicorn workers), from /proc; ``None`` where there is no /proc."""
    tick = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
    total = 0.0
    try:
        entries = [e for e in os.listdir("/proc") if e.isdigit()]
    except OSError:
        return None
    for e in entries:
        try:
            fields = Path(f"/proc/{e}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        # fields[0] is the state (field 3 of stat): ppid is field 4, utime 14, stime 15
        if int(e) == pid or int(fields[1]) == pid:
            total += (int(fields[11]) + int(fields[12])) / tick
    return total


def post_requests(host: str, port: int, path: str, bodies: list[dict[str, Any]]) -> list[bytes]:
    """Raw HTTP/1.1 POSTs of ``bodies`` (JSON) to ``path``."""
    raws = []
    for body in bodies:
        data = json.dumps(body).encode()
        raws.append(f"POST {path} HTTP/1.1\r\nHost: {host}:{port}\r\n"
                    f"Content-Type: application/json\r\nContent-Length: {len(data)}\r\n"
                    f"\r\n".encode() + data)
    return raws


def get_requests(host: str, port: int, targets: list[str]) -> list[bytes]:
    """Raw HTTP/1.1 GETs of ``targets`` (path and query)."""
    return [f"GET {t} HTTP/1.1\r\nHost: {host}:{port}\r\n\r\n".encode() for t in targets]


async def load(host: str, port: int, raws: list[bytes], clients: int,
               total: int, max_s: float, rate: float | None = None) -> dict[str, Any]:
    """``clients`` concurrent keep-alive connections sending ``raws`` in turn until
    ``total`` requests or ``max_s`` seconds; every response must be a 200 with a JSON body
    (else it counts as an error). ``rate=None``: closed loop, each client sends its next
    request when its answer arrives (the server saturated); ``rate``: the requests are due
    at ``rate`` per second over all clients and each latency counts from its due time.
    A minimal raw HTTP/1.1 client (an asyncio protocol per
    connection, no coroutine per request) so that the load generator costs little CPU next
    to the server on the same machine."""
    loop = asyncio.get_running_loop()
    run = _Load(loop, raws, clients, total, max_s, rate)
    with FreezeMeter() as meter:
        conns: list[_Client] = []
        for k in range(clients):
            _, proto = await loop.create_connection(lambda k=k: _Client(run, k), host, port)
            conns.append(proto)
        t0 = time.perf_counter()
        run.t_start = t0
        run.t_end = t0 + max_s
        for c in conns:
            c.send_next()
        await asyncio.gather(*(c.closed for c in conns))
        wall = time.perf_counter() - t0
    lat = run.latencies
    return {"requests": len(lat), "errors": run.errors, "wall_s": wall,
            "req_per_s": len(lat) / wall if wall > 0 else 0.0, **percentiles(lat),
            "freeze_meter": meter.result["policy"],
            **freeze_summary(meter.result["gaps"], run.spans, lat, wall)}


def run_load(*args: Any) -> dict[str, Any]:
    """:func:`load` on uvloop's event loop when it is installed (cheaper per request)."""
    try:
        import uvloop
        factory: Any = uvloop.new_event_loop
    except ImportError:  # pragma: no cover
        factory = None
    with asyncio.Runner(loop_factory=factory) as runner:
        return runner.run(load(*args))  # type: ignore[no-any-return]


def http_bodies(rm: Roadmap, n: int, seed: int) -> tuple[list[dict[str, Any]],
                                                           list[dict[str, Any]]]:
    rng = np.random.default_rng(seed)
    grid = rm.grid
    checks, paths = [], []
    for s, g, occ in random_queries(rm, n, seed):
        boxes = grid.boxes_from_words(occ).tolist()
        e = int(rng.integers(rm.n_edges))
        a = model.move_from_rad(rm.q_rad[rm.src[e]])
        b = a + model.move_from_rad(model.wrap_angle(rm.q_rad[rm.dst[e]] - rm.q_rad[rm.src[e]]))
        checks.append({"from": np.round(a, 9).tolist(), "to": np.round(b, 9).tolist(),
                       "occupancy": {"boxes": boxes}})
        # The roadmap's answer (the hot path of issue 12); ``auto`` would add the fine
        # fallback (up to ROOMBOTS_FALLBACK_MS) to every query the roadmap cannot solve.
        paths.append({"start": np.round(model.move_from_rad(rm.q_rad[s]), 9).tolist(),
                      "goal": np.round(model.move_from_rad(rm.q_rad[g]), 9).tolist(),
                      "occupancy": {"boxes": boxes}, "resolution": "roadmap"})
    return checks, paths


def cloud_targets(db: Path, rm: Roadmap, n: int, seed: int) -> list[str]:
    """``/v1/cloud`` of random stored edges, by milestone ids."""
    rng = np.random.default_rng(seed)
    with open_store(db) as store:
        ids = np.asarray(store.milestones(rm.connection).ids, dtype=np.int64)
    out = []
    for e in rng.integers(rm.n_edges, size=n).tolist():
        out.append(f"/v1/cloud?connection={rm.connection.value}&from_id={int(ids[rm.src[e]])}"
                   f"&to_id={int(ids[rm.dst[e]])}")
    return out


ROUTES = ("check", "path", "cloud")
"""The routes loaded in closed loop; check and path are also paced at their target rates."""
PACED = (("check", 1500.0), ("path", 300.0))
CPU_TARGETS_MS = {"check": 0.25, "path": 0.5, "cloud": 0.2, "check_paced": 0.35,
                  "path_paced": 1.0}
"""Server CPU per request targets (issue 12)."""


def bench_http_once(db: Path, rm: Roadmap, workers: int, clients: int, total: int,
                    max_s: float, seed: int) -> dict[str, Any]:
    """One run: a fresh server, warm-up, every route in closed loop, then paced."""
    checks, paths = http_bodies(rm, 200, seed)
    host = "127.0.0.1"
    load_before = load_average()
    port = free_port()
    raws = {"check": post_requests(host, port, "/v1/check", checks),
            "path": post_requests(host, port, "/v1/path", paths),
            "cloud": get_requests(host, port, cloud_targets(db, rm, 200, seed))}
    proc = start_uvicorn(db, port, workers)
    try:
        for name in ROUTES:  # warm up
            run_load(host, port, raws[name][:20], 4, 200, 10)
        out: dict[str, Any] = {"load_average_before": load_before}

        def measured(key: str, name: str, n: int, rate: float | None) -> None:
            cpu0 = server_cpu_s(proc.pid)
            r = run_load(host, port, raws[name], clients, n, max_s, rate)
            cpu1 = server_cpu_s(proc.pid)
            if cpu0 is not None and cpu1 is not None and r["requests"]:
                r["server_cpu_ms_per_request"] = (cpu1 - cpu0) * 1e3 / r["requests"]
            out[key] = r if rate is None else {"rate": rate, **r}

        for name in ROUTES:
            measured(name, name, total, None)
        # The same clients paced at the target rates (below saturation).
        for name, rate in PACED:
            measured(f"{name}_paced", name, min(total, int(rate * 10)), rate)
    finally:
        proc.terminate()
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
    out["load_average_after"] = load_average()
    return out


def bench_http(db: Path, rm: Roadmap, workers: int, clients: int, total: int,
               max_s: float, seed: int, runs: int = 1) -> dict[str, Any]:
    # the baseline: the machine's freezes with nothing of ours running
    with FreezeMeter() as meter:
        time.sleep(IDLE_S)
    idle = freeze_summary(meter.result["gaps"], [], [], IDLE_S)
    idle = {k: idle[k] for k in ("freezes", "freeze_max_ms", "freeze_total_ms", "freezes_per_s")}
    all_runs = [bench_http_once(db, rm, workers, clients, total, max_s, seed)
                for _ in range(runs)]
    return {"workers": workers, "clients": clients, "idle_freezes": {"seconds": IDLE_S, **idle},
            "runs": all_runs, **all_runs[-1]}


def load_average() -> list[float] | None:
    """The machine's 1, 5 and 15 min load averages (other jobs on the same cores)."""
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:  # pragma: no cover
        return None


def _freezes(r: dict[str, Any]) -> str:
    if "freezes" not in r:
        return "- | -"
    return (f"{r['freezes']}, {r['freeze_max_ms']:.0f} | "
            f"{r['p99_ms_outside_freezes']:.2f}")


def _policy(h: dict[str, Any] | None) -> str:
    return str((h or {}).get("check", {}).get("freeze_meter", "-"))


def kept_by_hand(path: Path) -> str:
    """The part of an existing results file from the :data:`HAND_WRITTEN` marker on (the
    analysis and status sections people write after a run), so a new run replaces only the
    measured tables; empty when there is no file or no marker."""
    if not path.exists():
        return ""
    text = path.read_text()
    at = text.find(HAND_WRITTEN)
    return "" if at < 0 else "\n\n" + text[at:]


PROFILE_NOTES = """## Where the server CPU goes (issue 12)

Before (this benchmark on the code before issue 12, one run, load average 1.4 -> 2.1 from
other work on the same cores): server CPU per request closed loop /v1/check 0.558 ms,
/v1/path 0.951 ms; paced /v1/check 0.625 ms, /v1/path 1.257 ms (the issue's own run:
0.62-1.09 and 1.0-2.4 ms); /v1/cloud was not measured.

Profiled before the changes (py-spy on a worker under the paced /v1/check load, cProfile of
the ASGI app in process, strace -c of the workers):

- uvicorn wrote every response in two ``write`` syscalls (head, then body: 1729 writes for
  868 reads), two loopback segments, two wake-ups of the client; the write alone was 23 % of
  the worker's samples under the paced load.
- Of the ASGI app's time for a /v1/check, ~60 % was FastAPI's request handling around the
  endpoint: routing through the included routers, three body-limit wrappers, dependency
  solving (the supervisor dependency, the body), ``json.loads`` + pydantic validation of
  the body (~80 µs), the exception and exit-stack middleware; the endpoint was ~40 %.
- The middleware (token, metrics) was already pure ASGI with the Prometheus children looked
  up once; the responses of check and path were already built once as bytes.

Changes (each measured before/after, see the commit messages):

- ``server/hotpath.py``: a front door, the outermost of the app's middleware, serves a
  well-formed POST /v1/check or /v1/path itself: body decoded and validated by msgspec mirrors
  of the pydantic models (``server/fastbody.py``, ~11 µs instead of ~80 µs), the route's own
  endpoint called with the model and the supervisor, its bytes sent, the request counted in
  the metrics. Anything else (another content type, no length, a bound broken, a validation
  error, an endpoint error, a wrong token) goes through FastAPI as before, so errors, OpenAPI
  and JSON are unchanged (the tests compare the two paths byte for byte). ASGI app CPU per
  /v1/check in process: 0.32 -> 0.24 ms on the loaded machine.
- ``server/fasthttp.py``: uvicorn's httptools protocol with the response head held until the
  body, one write per response (strace: 4491 writes for 4491 reads). Its CPU effect was
  within the noise of the A/B runs we could make (load average 8-9 from other work: 0.32 and
  0.35 ms per check with it, 0.37 and 0.36 without); it halves the syscalls and segments.
- Not changed: /v1/cloud (a GET with query parameters) still goes through FastAPI's query
  parameter solving (~40 % of its ASGI time in process), the router's matching and the
  response model; a front door for it needs a mirror of the query parameters.

After: the endpoint itself (occupancy bitset from boxes, two milestone lookups, the AND and
the response dict) is the largest part of the ASGI time of a check; the rest is uvicorn's
per-request Python (parsing callbacks, the request task) and the kernel's loopback TCP.

### Second pass

Profiled first (cProfile and per-piece timings of the /v1/check endpoint in process; py-spy
on a 1-worker server under the closed-loop check load): the endpoint was ~96 µs of a
~160 µs ASGI check, of which the occupancy bitset from 10-60 boxes ~19 µs (a dozen numpy
calls on tiny arrays), the cloud lookup ~18 µs (two joint-vector lookups, the edge and its
wrapped step), ``check_move`` ~19 µs (most benchmark moves collide: the colliding boxes are
searched, ``contains`` computed twice), the two joint vectors shown ~12 µs. /v1/cloud was
~300 µs (FastAPI's query parameters, routing, response model validation and dump). Under
load, the worker's samples: 28 % the ``write`` syscall of the response (the kernel's
loopback TCP), ~34 % the check endpoint, 7 % the msgspec decoding and model building, 4 %
uvicorn's parsing callbacks; FastAPI's outer middleware (error, telemetry, body limit)
~3 %.

Changes (same bytes, same errors; tests compare the front door with FastAPI byte for byte):

- ``Grid.words_from_box_list``: the occupancy boxes of a request summed into the bitset in
  plain Python ints (19 -> 7 µs for 35 boxes); ``words_from_hex`` without ``unpackbits``;
  the grid's constant arrays built once; ``bit_index`` / ``contains`` in one pass.
- ``occupied_boxes``: inside test and bit index in one pass, the occupancy's bits picked
  with one ``unpackbits`` (``check_move`` 19 -> 9 µs on the benchmark's mostly colliding
  moves).
- ``MilestoneIndex.row_of_q``: answers memoised by the exact bytes of the float64 vector
  (at most 65,536, then it starts again): 3.5 -> 0.6 µs, two per check and per path.
- The check's joint vectors shown in one call for the whole path.
- ``GET /v1/cloud`` through the front door: its query parameters read from the route's own
  FastAPI description (enum / Literal, bounded string, integer 0..max) and decoded only in
  plain form (anything encoded, repeated, unknown or empty goes to FastAPI, which decides as
  before); the route returns the bytes FastAPI makes of ``CloudOut`` and keeps those of a
  stored cloud asked by milestone ids (per supervisor and served roadmap, at most 4,096).
- The benchmark's /v1/path bodies pin ``resolution: "roadmap"``: since the new default
  ``auto``, a query the roadmap cannot solve runs the fine fallback (up to
  ``ROOMBOTS_FALLBACK_MS``), which is not the hot path measured here.

ASGI app in process, CPU µs per request (the (a2) measurement; before = the code of the
first pass with the benchmark bodies above, run alternately with after on the same loaded
machine, load average 4.5-5.4):

| route | before (run 1, run 2) | after (run 1, run 2) |
|---|---|---|
| /v1/check | 173.5, 165.7 | 134.8, 128.2 |
| /v1/path | 487.5, 452.2 | 463.0, 412.2 |
| /v1/cloud | 322.1, 296.6 | 21.3, 21.9 |

Left: /v1/path is now mostly the planner's own kernels (the edge mask over all 86,610
edges, ~300 µs of a ~410 µs request, and the milestone validity), outside the server;
per check the cloud lookup's edge search and wrapped step (``Supervisor.edge_move``,
~9 µs), the msgspec decoding + model building (~12 µs) and FastAPI's outer middleware
(~10 µs: the front door is inside the error, telemetry and body-limit layers) remain; per
response the kernel's loopback write (~28 % of a worker's samples) is the largest single
part and does not shrink with Python changes.

### Third pass: the worker's protocol

Profiled first (py-spy at 500 Hz on one of the 2 workers under the paced /v1/check load,
1,500 req/s, load average ~3; strace -c of a worker; the /v1/path endpoint piece by piece
in process). The worker's CPU was 85-90 % user time (strace run: 100-108 user ticks and
11-17 system ticks per worker). Of its samples:

- 23 % the response's ``write`` (the kernel's loopback TCP), 16 % uvloop's own loop
  (epoll, the ready callbacks);
- 10 % uvicorn's ``data_received`` around the handler (httptools callbacks, the scope, a
  ``RequestResponseCycle`` and its ``asyncio.Event``, a task per request: one more turn of
  the loop) and ~15 % the ASGI layers around the front door (uvicorn's proxy-headers
  wrapper, FastAPI's error, telemetry and three body-limit layers, two ASGI messages through
  as many send wrappers, uvicorn's two regular expressions per response header, the
  one-write transport's ``call_soon``);
- ~30 % the check endpoint itself, 4 % the msgspec decoding.

/v1/path in process (~300 µs on the loaded machine): A* ~200 µs, of which the heuristic
bound over all 1,296 milestones ~40 µs (it depends only on the goal and the cost) and the
milestone validity ~25 µs; the body's decoding 18 µs, the two ends 24 µs, the occupancy
10 µs, the re-verification of a found path 19 µs.

Changes (same bytes, same errors, same OpenAPI):

- ``server/fasthttp.py`` ``LeanHttpProtocol`` (what ``roombots serve`` runs): a hot request
  that the front door admits from its request line and headers is answered in the parser's
  own callback when its body is complete: the endpoint run at once (``coro.send(None)``:
  the hot endpoints return without waiting), its bytes written as uvicorn writes them
  (status line, uvicorn's ``date``/``server`` lines, the response's headers, one write), the
  request counted and the keep-alive timer armed as uvicorn does. No cycle, no task, no
  ASGI layers. Everything else takes uvicorn's way unchanged: other routes, HTTP/1.0,
  ``Connection: close``, upgrades, ``Expect: 100-continue``, a request behind one in flight
  (pipelining), a root path, a concurrency limit, the access log; a request the front door
  then declines (a body the decoder refuses, no database, the endpoint raises, or waits for
  a thread: a computed move) gets the cycle and task uvicorn would have made, with its body,
  marked so that FastAPI answers without the front door running the endpoint again. The test
  sends the same raw requests on one keep-alive connection to uvicorn with and without the
  lean lane and compares the bytes.
- ``server/hotpath.py`` ``FrontDoor``: the front door's decisions (route, admit by headers,
  the endpoint's coroutine, record) as plain steps shared by the ASGI middleware and the
  protocol.
- ``roombots/planning/planner.py``: ``heuristic`` memoised per roadmap by (goal, cost), at
  most 32 MiB of arrays, each call a copy (40 -> 3 µs per /v1/path; the same bytes).
- This benchmark: (a3), the worker's protocol in process on a fake transport, lean against
  uvicorn's own cycle and the ASGI app: the Python part of a worker's CPU without the kernel
  and the waiting, a figure that moves little with the machine's load.

After (py-spy, paced /v1/check, load average ~12): 80 % of the worker's samples in the
parser callback that answers, of which ~43 % the ``write`` syscall (sampled as wall time
while active: the client it wakes may run meanwhile) and ~27 % the endpoint, ~6 % the
decoding; 15 % uvloop's loop; uvicorn's parsing and the lean lane's own steps ~5 %. In
process (a3, load average 13-14): lean /v1/check 137-156 µs against 224-226 µs through
uvicorn's cycle and the ASGI app, /v1/path 350-405 against 465-489 µs, /v1/cloud 16-19
against 57 µs.

Over HTTP, server CPU per request (ms), before and after in the same sessions, alternating
fresh servers (short runs: 5,000-6,000 requests closed loop, 4 s paced; the machine shared
with seven other engineers, load average 9-20, so one run is noisy and requests batch more
per wake-up than on a quiet machine). Before = the code at b58ef0f (the second pass), after
= this pass; A = only the protocol switched (lean against one-write), B-D = the two trees:

| session (load average) | closed check | closed path | closed cloud | paced check | paced path |
|---|---|---|---|---|---|
| A (14-20) before | 0.328, 0.344 | 0.630, 0.776 | 0.134, 0.114 | 0.486, 0.356 | 0.958, 0.858 |
| A (14-20) after | 0.210, 0.208 | 0.442, 0.504 | 0.066, 0.052 | 0.262, 0.280 | 0.842, 0.808 |
| B (13-18) before | 0.324, 0.266 | 0.542, 0.462 | 0.074, 0.096 | 0.288, 0.288 | 0.758, 0.725 |
| B (13-18) after | 0.318, 0.280 | 0.492, 0.524 | 0.040, 0.048 | 0.258, 0.284 | 0.692, 0.717 |
| C (12-14) before | 0.335, 0.330 | 0.565, 0.632 | 0.087, 0.097 | 0.243, 0.350 | 0.675, 0.875 |
| C (12-14) after | 0.222 | 0.482 | 0.042 | 0.288 | 0.733 |
| D (9-15) before | 0.436, 0.338 | 0.654, 0.640 | 0.088, 0.098 | 0.366, 0.388 | 0.975, 1.050 |
| D (9-15) after | 0.272, 0.444 | 0.586, 0.678 | 0.082, 0.084 | 0.312, 0.340 | 0.842, 0.858 |

Medians, before -> after: closed check 0.335 -> 0.27, path 0.64 -> 0.52, cloud 0.095 ->
0.05, paced check 0.36 -> 0.29, paced path 0.90 -> 0.80 ms; the in-process figure (a3), which
does not depend on the load, is the clearer one: ~70-90 µs less per check, ~85-115 µs per
path, ~40 µs per cloud. Not judged here: the targets are for the quiet runs (the lead's).

Left: for /v1/check and /v1/cloud, the worker's CPU is now mostly the kernel's loopback write
and uvloop's loop per wake-up, then the check endpoint (~100 µs in process: the occupancy
bitset, the two joint-vector lookups and the edge, ``check_move``, the response); for
/v1/path, A* (~170 µs, the milestone validity ~25 µs of it; a word-major copy of the
milestones' element words would make it ~16 µs) and the body's decoding and ends (~40 µs).
On a quiet machine each paced request is its own wake-up (epoll, read, write), so the paced
figures there stay above the closed-loop ones.
"""


def markdown(res: dict[str, Any]) -> str:
    a = res["in_process"]
    lines = [
        "# Supervisor speed (`benchmarks/server.py`)", "",
        f"Database `{res['db']}`: {a['milestones']} milestones, {a['edges']} edges (SRS). "
        f"Machine: {res['machine']}. Run {res['date']}{' (quick run)' if res['quick'] else ''}.",
        "", "## (a) Path query in process", "",
        f"{a['queries']} random queries (random start and goal milestones, 10-60 occupied "
        "boxes within 3 boxes of the root). Targets for A*: p50 <= 1 ms, p99 <= 5 ms. "
        "`server_astar` is the whole `/v1/path` handler without HTTP (parse the request, "
        "A* with masked edges, re-verify, build and serialise the response).", "",
        "| planner | p50 (ms) | p99 (ms) | mean (ms) | clouds tested (mean) | statuses |",
        "|---|---|---|---|---|---|",
    ]
    for name in ("astar_mask", "astar_lazy", "greedy_report", "server_astar"):
        r = a[name]
        lines.append(f"| {name} | {r['p50_ms']:.3f} | {r['p99_ms']:.3f} | {r['mean_ms']:.3f} | "
                     f"{r['edges_checked_mean']:.0f} | {r['statuses']} |")
    g = res.get("asgi")
    if g:
        lines += ["", "## (a2) ASGI app in process", "",
                  "CPU time per request of the whole ASGI app (front door, middleware, FastAPI "
                  "where it answers, the endpoint, the response) called in process with a fake "
                  "receive/send, on the bodies of the HTTP runs (best of 3 passes of "
                  f"{g['requests_per_pass']} requests; CPU time, not wall).", "",
                  "| route | CPU per request (µs) |", "|---|---|",
                  *(f"| /v1/{name} | {g[name]:.1f} |" for name in ROUTES if name in g)]
    pr = res.get("protocol")
    if pr:
        lines += ["", "## (a3) The worker's protocol in process", "",
                  "CPU time per request of the worker's Python side: the raw HTTP/1.1 bytes of "
                  "the HTTP runs fed to uvicorn's protocol on a fake transport (uvloop), as "
                  "`roombots serve` runs it (`LeanHttpProtocol`: a hot request answered in the "
                  "parser's callback) and without the lean lane (`OneWriteHttpToolsProtocol`: "
                  "uvicorn's request cycle and task, the whole ASGI app); no kernel, no "
                  f"waiting (best of 3 passes of {pr['requests_per_pass']} requests; CPU time). "
                  f"Load average when measured: {res.get('load_average_asgi')}.", "",
                  "| route | lean (µs) | one-write, ASGI (µs) |", "|---|---|---|",
                  *(f"| /v1/{name} | {pr[f'{name}_lean']:.1f} | {pr[f'{name}_one_write']:.1f} |"
                    for name in ROUTES if f"{name}_lean" in pr)]
    h = res.get("http")
    if h:
        lines += ["", "## (b) Over HTTP", "",
                  f"`roombots serve --workers {h['workers']}` (uvicorn, uvloop, httptools) on "
                  "127.0.0.1, "
                  f"{h['clients']} concurrent keep-alive clients (raw HTTP/1.1, one asyncio "
                  "protocol per connection on uvloop, in the benchmark's process; every "
                  "response must be a 200 with a JSON body, else it is an error). Closed loop: "
                  "each client sends its next request when the previous answer arrives; "
                  "paced: the requests are due at the target rate over all clients and each "
                  "latency counts from its due time (a late send is not hidden). "
                  "/v1/cloud is a stored edge by milestone ids. "
                  "Targets: check >= 1500 req/s, path >= 300 req/s, p99 <= 50 ms, 0 errors; "
                  "server CPU per request (issue 12) closed loop check <= 0.25 ms, path <= "
                  "0.5 ms, cloud <= 0.2 ms, paced check <= 0.35 ms, path <= 1.0 ms. "
                  "Server CPU is the user + system time of the uvicorn processes during the "
                  "run divided by the requests (independent of the load generator).", ""]
        for k, run in enumerate(h.get("runs", [h]), 1):
            lines += [f"Run {k} of {len(h.get('runs', [h]))} (a fresh server; load average "
                      f"before {run.get('load_average_before')}, after "
                      f"{run.get('load_average_after')}):", "",
                      "| route | mode | requests | req/s | p50 (ms) | p99 (ms) | errors | "
                      "server CPU (ms/request) | machine freezes (n, max ms) | "
                      "p99 outside freezes (ms) |",
                      "|---|---|---|---|---|---|---|---|---|---|"]
            for key in (*ROUTES, *(f"{n}_paced" for n, _ in PACED)):
                r = run.get(key)
                if r is None:
                    continue
                cpu = r.get("server_cpu_ms_per_request")
                mode = f"paced {r['rate']:.0f}/s" if "rate" in r else "closed"
                lines.append(f"| /v1/{key.removesuffix('_paced')} | {mode} | {r['requests']} | "
                             f"{r['req_per_s']:.0f} | {r['p50_ms']:.2f} | {r['p99_ms']:.2f} | "
                             f"{r['errors']} | {'-' if cpu is None else f'{cpu:.3f}'} | "
                             f"{_freezes(r)} |")
            lines.append("")
    lines += ["", "The load generator runs on the same cores as the server, so the HTTP "
              "figures are a lower bound on what the server alone sustains.", "",
              f"Machine freezes: a separate process (real-time priority where allowed: "
              f"{_policy(h)}) sleeps 1 ms at a time during each run and records every gap of "
              f"{FREEZE_MS:.0f} ms or more. On this machine (a 2-vCPU virtual machine) such gaps "
              "happen whatever runs, on both vCPUs at once: the host deschedules the VM. A "
              "request whose span (due or sent -> answered) overlaps one waits for it, "
              "whatever the server does; 'p99 outside freezes' is over the other requests "
              "(requests due just after a freeze still wait for its backlog, so part of the "
              "freezes' effect remains in it). The targets are judged on the raw p99."]
    if h and "idle_freezes" in h:
        i = h["idle_freezes"]
        lines.append(f"Baseline, the machine idle (the meter alone for {i['seconds']:.0f} s "
                     f"before the server starts): {i['freezes']} freezes, "
                     f"{i['freezes_per_s']:.1f} per second, the longest "
                     f"{i['freeze_max_ms']:.0f} ms.")
    lines += ["", PROFILE_NOTES]
    lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--db", default=str(DEFAULT_DB_PATH), help="database (default %(default)s)")
    p.add_argument("--connection", default="SRS")
    p.add_argument("--queries", type=int, default=2000, help="in-process queries")
    p.add_argument("--requests", type=int, default=20000, help="HTTP requests per route")
    p.add_argument("--max-seconds", type=float, default=30.0, help="time bound per route")
    p.add_argument("--clients", type=int, default=32)
    p.add_argument("--workers", type=int, default=2, help="uvicorn workers")
    p.add_argument("--no-http", action="store_true")
    p.add_argument("--quick", action="store_true", help="small sizes: check that it works")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--runs", type=int, default=3,
                   help="consecutive HTTP runs, each on a fresh server (default %(default)s)")
    p.add_argument("--asgi-only", action="store_true",
                   help="only print the ASGI app's CPU per request in process (writes nothing)")
    args = p.parse_args(argv)
    if args.quick:
        args.queries, args.requests, args.max_seconds, args.runs = 200, 600, 10.0, 1
    db = Path(args.db)
    if not db.is_file():
        print(f"no database at {db}: run `roombots build-db` first (or pass --db)",
              file=sys.stderr)
        return 2
    with open_store(db) as store:
        rm = store.roadmap(args.connection)
    asgi_n = 300 if args.quick else 2000
    if args.asgi_only:
        print(json.dumps({**bench_asgi(db, rm, asgi_n, args.seed),
                          "protocol": bench_protocol(db, rm, asgi_n, args.seed)}))
        return 0
    res: dict[str, Any] = {
        "db": str(db), "quick": bool(args.quick),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
                   f"Python {platform.python_version()}",
        "in_process": bench_in_process(rm, args.queries, args.seed, db),
        "load_average_asgi": load_average(),
        "asgi": bench_asgi(db, rm, asgi_n, args.seed),
        "protocol": bench_protocol(db, rm, asgi_n, args.seed),
    }
    print("ASGI app in process, CPU per request (µs):", {
        k: round(v, 1) for k, v in res["asgi"].items() if k in ROUTES})
    print("protocol in process (lean / one-write), CPU per request (µs):", {
        k: round(v, 1) for k, v in res["protocol"].items() if k != "requests_per_pass"})
    a = res["in_process"]
    for name in ("astar_mask", "astar_lazy", "greedy_report", "server_astar"):
        r = a[name]
        print(f"{name:14s} p50 {r['p50_ms']:.3f} ms  p99 {r['p99_ms']:.3f} ms  {r['statuses']}")
    if not args.no_http:
        res["http"] = bench_http(db, rm, args.workers, args.clients, args.requests,
                                 args.max_seconds, args.seed, args.runs)
        for k, run in enumerate(res["http"]["runs"], 1):
            print(f"run {k}: load average before {run['load_average_before']}")
            for name in (*ROUTES, *(f"{n}_paced" for n, _ in PACED)):
                r = run[name]
                print(f"  /v1/{name:12s} {r['req_per_s']:.0f} req/s  p50 {r['p50_ms']:.2f} ms  "
                      f"p99 {r['p99_ms']:.2f} ms  errors {r['errors']}  server CPU "
                      f"{r.get('server_cpu_ms_per_request', float('nan')):.3f} ms/request  "
                      f"freezes {r['freezes']} (max {r['freeze_max_ms']:.0f} ms)  p99 outside "
                      f"{r['p99_ms_outside_freezes']:.2f} ms")
    OUT_JSON.parent.mkdir(parents=True, exist_ok=True)
    OUT_JSON.write_text(json.dumps(res, indent=2))
    OUT_MD.parent.mkdir(parents=True, exist_ok=True)
    OUT_MD.write_text(markdown(res) + kept_by_hand(OUT_MD))
    print(f"wrote {OUT_JSON} and {OUT_MD}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
