"""Time to the first answer of a first start (no database yet), before and after the staged
first start.

- ``before``: what ``roombots serve`` did on a first start until now: build the whole default
  database (``roombots build-db``), then serve it; the clock stops at the first 200 of
  ``GET /v1/info``.
- ``after``: ``roombots serve`` on a missing database: it builds SRS first, serves it, and
  builds the other types in the background; the clock stops at the first 200 of
  ``/v1/info`` (SRS served) and again when ``/v1/info`` says nothing is building any more.

Usage: ``python benchmarks/first_start.py [--only before|after]``; writes
``benchmarks/out/first_start.json``. Each run is a full default build (minutes).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROOMBOTS_")}
    env["PYTHONPATH"] = str(ROOT)
    return env


def _serve(db: Path, port: int) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "cli", "serve", "--db", str(db), "--host", "127.0.0.1",
         "--port", str(port), "--no-viewer"],
        cwd=ROOT, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _poll(proc: subprocess.Popen[str], url: str, until_complete: bool, t0: float,
          timeout_s: float = 3600) -> tuple[float | None, float | None]:
    first = complete = None
    while time.monotonic() - t0 < timeout_s and proc.poll() is None:
        try:
            r = httpx.get(url, timeout=5)
            if r.status_code == 200:
                if first is None:
                    first = time.monotonic() - t0
                if not r.json().get("building"):
                    complete = time.monotonic() - t0
                if complete is not None or not until_complete:
                    break
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    return first, complete


def before(tmp: Path) -> dict[str, float | None]:
    db = tmp / "before.sqlite"
    port = _port()
    t0 = time.monotonic()
    subprocess.run([sys.executable, "-m", "cli", "build-db", "--out", str(db), "--no-progress"],
                   cwd=ROOT, env=_env(), check=True)
    built = time.monotonic() - t0
    proc = _serve(db, port)
    try:
        first, _ = _poll(proc, f"http://127.0.0.1:{port}/v1/info", False, t0)
    finally:
        proc.terminate()
        proc.communicate(timeout=60)
    return {"build_s": round(built, 1), "first_answer_s": None if first is None
            else round(first, 1)}


def after(tmp: Path) -> dict[str, float | None]:
    db = tmp / "after.sqlite"
    port = _port()
    t0 = time.monotonic()
    proc = _serve(db, port)
    try:
        first, complete = _poll(proc, f"http://127.0.0.1:{port}/v1/info", True, t0)
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=120)
    lines = [ln for ln in err.splitlines() if "building the database" in ln]
    return {"first_answer_s": None if first is None else round(first, 1),
            "all_connections_s": None if complete is None else round(complete, 1),
            "progress_lines": len(lines)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=["before", "after"], default=None)
    args = ap.parse_args()
    out: dict[str, object] = {"cpus": os.cpu_count()}
    with tempfile.TemporaryDirectory() as d:
        if args.only in (None, "after"):
            out["after"] = after(Path(d))
            print("after", out["after"], flush=True)
        if args.only in (None, "before"):
            out["before"] = before(Path(d))
            print("before", out["before"], flush=True)
    dest = ROOT / "benchmarks" / "out" / "first_start.json"
    dest.parent.mkdir(parents=True, exist_ok=True)
    dest.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
