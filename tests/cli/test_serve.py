"""``roombots serve`` as a real process: it serves the API on 127.0.0.1 and stops on SIGINT;
a missing database with --no-build is an error that says so."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from server.workers import reuse_port_available
from tests.server.conftest import free_port

ROOT = Path(__file__).resolve().parents[2]


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROOMBOTS_")}
    env["PYTHONPATH"] = str(ROOT)
    return env


def _serve(db_path: Path, port: int, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "cli", "serve", "--db", str(db_path), "--host", "127.0.0.1",
         "--port", str(port), "--no-viewer", "--no-build", *extra],
        env=_env(), cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for(proc: subprocess.Popen[str], url: str, timeout_s: float) -> httpx.Response | None:
    """The first 200 answer of ``url`` while the server runs, or None."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            r = httpx.get(url, timeout=2)
            if r.status_code == 200:
                return r
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    return None


def _stop(proc: subprocess.Popen[str], sig: int, timeout_s: float) -> str:
    """Send ``sig``, wait for the exit; the server's stderr."""
    proc.send_signal(sig)
    try:
        _, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
    return str(err)


def test_serve_serves_and_stops(db_path: Path) -> None:
    port = free_port()
    proc = _serve(db_path, port)
    err = ""
    try:
        r = _wait_for(proc, f"http://127.0.0.1:{port}/v1/info", 90)
        assert r is not None, proc.stderr.read() if proc.poll() is not None else "no answer"
        assert r.json()["connections"] == ["SRS"]
    finally:
        err = _stop(proc, signal.SIGINT, 30)
    assert proc.returncode == 0, err
    assert f"API at http://127.0.0.1:{port}" in err
    assert "Traceback" not in err and "ERROR" not in err, err


def test_serve_without_database_and_no_build_fails(tmp_path: Path) -> None:
    missing = tmp_path / "none.sqlite"
    proc = subprocess.run(
        [sys.executable, "-m", "cli", "serve", "--db", str(missing), "--port",
         str(free_port()), "--no-viewer", "--no-build"],
        env=_env(), cwd=ROOT, capture_output=True, text=True, timeout=90)
    assert proc.returncode != 0
    assert "missing file" in proc.stderr and "build-db" in proc.stderr


@pytest.mark.parametrize("damage", ["corrupt", "truncated"])
def test_serve_on_a_bad_database_says_why_in_one_line(
    db_path: Path, tmp_path: Path, damage: str
) -> None:
    """A corrupt or truncated database: one line saying why and the command to run, no
    traceback, a non-zero exit (and no uvicorn start-up)."""
    bad = tmp_path / f"{damage}.sqlite"
    data = bytearray(db_path.read_bytes())
    if damage == "truncated":
        data = data[: len(data) // 3]
    else:
        for k in range(0, len(data), 1024):  # scribble over every page, header included
            data[k: k + 100] = b"\xa5" * 100
    bad.write_bytes(bytes(data))
    proc = subprocess.run(
        [sys.executable, "-m", "cli", "serve", "--db", str(bad), "--port", str(free_port()),
         "--no-viewer"],
        env=_env(), cwd=ROOT, capture_output=True, text=True, timeout=90)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"roombots serve: database {bad}: ")
    assert damage in lines[0] or "corrupt" in lines[0]
    assert f"roombots build-db --out {bad}" in lines[0]
    assert "Traceback" not in proc.stderr and "startup failed" not in proc.stderr


def _children(pid: int) -> list[int]:
    out = []
    for e in os.listdir("/proc"):
        if e.isdigit():
            try:
                stat = Path(f"/proc/{e}/stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(stat[1]) == pid:
                out.append(int(e))
    return out


def _established_on(pid: int, port: int) -> int:
    """Connections to local ``port`` that process ``pid`` holds (from /proc)."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    n = 0
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        f = line.split()
        local_port = int(f[1].split(":")[1], 16)
        if local_port == port and f[3] == "01" and f[9] in inodes:  # 01: ESTABLISHED
            n += 1
    return n


@pytest.mark.skipif(not reuse_port_available(), reason="needs SO_REUSEPORT (Linux)")
def test_serve_workers_share_the_connections_and_stop(db_path: Path) -> None:
    """--workers 2: each worker has its own SO_REUSEPORT socket, so 24 keep-alive clients
    land on both (uvicorn's shared socket can give one worker all of them); SIGTERM stops
    every worker."""
    port = free_port()
    proc = _serve(db_path, port, "--workers", "2")
    clients: list[httpx.Client] = []
    workers: list[int] = []
    err = ""
    try:
        assert _wait_for(proc, f"http://127.0.0.1:{port}/healthz", 120) is not None
        workers = _children(proc.pid)
        for _ in range(24):
            c = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=10)
            assert c.get("/v1/info").status_code == 200
            clients.append(c)
        held = {p: _established_on(p, port) for p in workers}
        workers = [p for p, n in held.items() if n > 0]
        assert sum(held.values()) == 24, held
        assert len(workers) == 2, held
    finally:
        for c in clients:
            c.close()
        err = _stop(proc, signal.SIGTERM, 40)
    assert proc.returncode == 0, err
    assert "2 workers" in err
    assert "Traceback" not in err, err
    for p in workers:
        try:
            state = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            state = "gone"
        assert state in ("gone", "Z"), f"worker {p} still running ({state})"
