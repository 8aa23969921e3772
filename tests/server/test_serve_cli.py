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


def test_serve_serves_and_stops(db_path: Path) -> None:
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "cli", "serve", "--db", str(db_path), "--host", "127.0.0.1",
         "--port", str(port), "--no-viewer", "--no-build"],
        env=_env(), cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 90
        info = None
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                r = httpx.get(f"http://127.0.0.1:{port}/v1/info", timeout=2)
                if r.status_code == 200:
                    info = r.json()
                    break
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        assert info is not None, proc.stderr.read() if proc.poll() is not None else "no answer"
        assert info["connections"] == ["SRS"]
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            _, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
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
    proc = subprocess.Popen(
        [sys.executable, "-m", "cli", "serve", "--db", str(db_path), "--host", "127.0.0.1",
         "--port", str(port), "--no-viewer", "--no-build", "--workers", "2"],
        env=_env(), cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    clients: list[httpx.Client] = []
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                if httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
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
        proc.send_signal(signal.SIGTERM)
        try:
            _, err = proc.communicate(timeout=40)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
    assert proc.returncode == 0, err
    assert "2 workers" in err
    assert "Traceback" not in err, err
    for p in workers:
        try:
            state = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            state = "gone"
        assert state in ("gone", "Z"), f"worker {p} still running ({state})"
