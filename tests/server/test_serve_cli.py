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


def test_serve_without_database_and_no_build_fails(tmp_path: Path) -> None:
    missing = tmp_path / "none.sqlite"
    proc = subprocess.run(
        [sys.executable, "-m", "cli", "serve", "--db", str(missing), "--port",
         str(free_port()), "--no-viewer", "--no-build"],
        env=_env(), cwd=ROOT, capture_output=True, text=True, timeout=90)
    assert proc.returncode != 0
    assert "missing file" in proc.stderr and "build-db" in proc.stderr
