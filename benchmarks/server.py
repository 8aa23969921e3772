"""Speed of the supervisor: path queries in process, and /v1/check and /v1/path over HTTP.

(a) In process, on the default database: random start/goal milestones and random obstacle
    sets (10-60 occupied boxes around the metamodule); p50/p99 of A* (masked edges, the
    server's default, and lazy edge tests) and of the report's greedy search on the same
    queries. Targets: A* p50 <= 1 ms, p99 <= 5 ms.
(b) Over HTTP: a real uvicorn process on 127.0.0.1, 32 concurrent clients (httpx async),
    a bounded number of requests: /v1/check (a database edge in an occupancy) and /v1/path.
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

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from db import DEFAULT_DB_PATH  # noqa: E402
from db.store import open_store  # noqa: E402
from roombots import model, planner  # noqa: E402
from roombots.roadmap import Roadmap  # noqa: E402

OUT_JSON = ROOT / "benchmarks" / "out" / "server.json"
OUT_MD = ROOT / "docs" / "results" / "server.md"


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
    from server.routes.path import plan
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
            "occupancy": {"bits": grid.hex_from_words(o)}})
        out = plan(sup, body)
        out.model_dump_json()
        return out.status, out.edges_checked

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


async def _request(reader: asyncio.StreamReader, writer: asyncio.StreamWriter,
                   raw: bytes) -> int:
    """One keep-alive HTTP/1.1 exchange; returns the status code."""
    writer.write(raw)
    head = await reader.readuntil(b"\r\n\r\n")
    status = int(head[9:12])
    length = 0
    for line in head.split(b"\r\n"):
        if line[:15].lower() == b"content-length:":
            length = int(line[15:])
    await reader.readexactly(length)
    return status


async def load(host: str, port: int, path: str, bodies: list[dict[str, Any]], clients: int,
               total: int, max_s: float) -> dict[str, Any]:
    """``clients`` concurrent keep-alive connections posting ``bodies`` in turn until
    ``total`` requests or ``max_s`` seconds. A minimal raw HTTP/1.1 client (asyncio streams)
    so that the load generator costs little CPU next to the server on the same machine."""
    raws = []
    for body in bodies:
        data = json.dumps(body).encode()
        raws.append(f"POST {path} HTTP/1.1\r\nHost: {host}:{port}\r\n"
                    f"Content-Type: application/json\r\nContent-Length: {len(data)}\r\n"
                    f"\r\n".encode() + data)
    latencies: list[float] = []
    errors = 0
    sent = 0
    t_end = time.perf_counter() + max_s

    async def worker(k: int) -> None:
        nonlocal errors, sent
        reader, writer = await asyncio.open_connection(host, port)
        i = k
        try:
            while sent < total and time.perf_counter() < t_end:
                sent += 1
                raw = raws[i % len(raws)]
                i += clients
                t0 = time.perf_counter()
                try:
                    ok = await _request(reader, writer, raw) == 200
                except (OSError, asyncio.IncompleteReadError, ValueError):
                    ok = False
                    writer.close()
                    reader, writer = await asyncio.open_connection(host, port)
                latencies.append((time.perf_counter() - t0) * 1e3)
                errors += 0 if ok else 1
        finally:
            writer.close()

    t0 = time.perf_counter()
    await asyncio.gather(*(worker(k) for k in range(clients)))
    wall = time.perf_counter() - t0
    return {"requests": len(latencies), "errors": errors, "wall_s": wall,
            "req_per_s": len(latencies) / wall if wall > 0 else 0.0, **percentiles(latencies)}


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
        paths.append({"start": np.round(model.move_from_rad(rm.q_rad[s]), 9).tolist(),
                      "goal": np.round(model.move_from_rad(rm.q_rad[g]), 9).tolist(),
                      "occupancy": {"boxes": boxes}})
    return checks, paths


def bench_http(db: Path, rm: Roadmap, workers: int, clients: int, total: int,
               max_s: float, seed: int) -> dict[str, Any]:
    checks, paths = http_bodies(rm, 200, seed)
    port = free_port()
    proc = start_uvicorn(db, port, workers)
    try:
        host = "127.0.0.1"
        asyncio.run(load(host, port, "/v1/check", checks[:20], 4, 200, 10))  # warm up
        asyncio.run(load(host, port, "/v1/path", paths[:20], 4, 200, 10))
        check = asyncio.run(load(host, port, "/v1/check", checks, clients, total, max_s))
        path = asyncio.run(load(host, port, "/v1/path", paths, clients, total, max_s))
    finally:
        proc.terminate()
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
    return {"workers": workers, "clients": clients, "check": check, "path": path}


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
    h = res.get("http")
    if h:
        lines += ["", "## (b) Over HTTP", "",
                  f"`roombots serve --workers {h['workers']}` (uvicorn, uvloop, httptools) on "
                  "127.0.0.1, "
                  f"{h['clients']} concurrent keep-alive clients (raw HTTP/1.1 on asyncio, one "
                  "process). Targets: "
                  "check >= 1500 req/s, path >= 300 req/s, p99 <= 50 ms, 0 errors.", "",
                  "| route | requests | req/s | p50 (ms) | p99 (ms) | errors |",
                  "|---|---|---|---|---|---|"]
        for name in ("check", "path"):
            r = h[name]
            lines.append(f"| /v1/{name} | {r['requests']} | {r['req_per_s']:.0f} | "
                         f"{r['p50_ms']:.2f} | {r['p99_ms']:.2f} | {r['errors']} |")
    lines += ["", "The load generator runs on the same cores as the server, so the HTTP "
              "figures are a lower bound on what the server alone sustains.", ""]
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
    args = p.parse_args(argv)
    if args.quick:
        args.queries, args.requests, args.max_seconds = 200, 600, 10.0
    db = Path(args.db)
    if not db.is_file():
        print(f"no database at {db}: run `roombots build-db` first (or pass --db)",
              file=sys.stderr)
        return 2
    with open_store(db) as store:
        rm = store.roadmap(args.connection)
    res: dict[str, Any] = {
        "db": str(db), "quick": bool(args.quick),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
                   f"Python {platform.python_version()}",
        "in_process": bench_in_process(rm, args.queries, args.seed, db),
    }
    a = res["in_process"]
    for name in ("astar_mask", "astar_lazy", "greedy_report", "server_astar"):
        r = a[name]
        print(f"{name:14s} p50 {r['p50_ms']:.3f} ms  p99 {r['p99_ms']:.3f} ms  {r['statuses']}")
    if not args.no_http:
        res["http"] = bench_http(db, rm, args.workers, args.clients, args.requests,
                                 args.max_seconds, args.seed)
        for name in ("check", "path"):
            r = res["http"][name]
            print(f"/v1/{name:6s} {r['req_per_s']:.0f} req/s  p50 {r['p50_ms']:.2f} ms  "
                  f"p99 {r['p99_ms']:.2f} ms  errors {r['errors']}")
    OUT_JSON.parent.mkdir(parents=True, exist_ok=True)
    OUT_JSON.write_text(json.dumps(res, indent=2))
    OUT_MD.parent.mkdir(parents=True, exist_ok=True)
    OUT_MD.write_text(markdown(res))
    print(f"wrote {OUT_JSON} and {OUT_MD}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
