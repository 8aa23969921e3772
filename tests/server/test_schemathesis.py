"""schemathesis against the live OpenAPI of a real uvicorn server on 127.0.0.1: no request
it generates gets a server error (5xx), and every response matches the documented status
codes and schemas.

One schemathesis worker: with two, hypothesis's lambda descriptions call ``ast.parse`` from two
threads at once, which CPython 3.11 can fail with "SystemError: AST constructor recursion depth
mismatch" (a runtime error of the tool, not of the server)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from server.app import create_app
from server.settings import ServerSettings
from tests.server.conftest import start_server


@pytest.mark.slow
def test_schemathesis_finds_no_server_error(db_path: Path, tmp_path: Path) -> None:
    srv = start_server(ServerSettings(db=db_path, max_computed_segments=2))
    try:
        exe = shutil.which("schemathesis")
        cmd = [exe] if exe else [sys.executable, "-m", "schemathesis.cli"]
        proc = subprocess.run(
            [*cmd, "run", f"{srv.url}/openapi.json", "--checks",
             "not_a_server_error,response_schema_conformance,status_code_conformance",
             "--max-examples", "10", "--phases", "examples,coverage,fuzzing",
             "--request-timeout", "30", "--workers", "1", "--max-time", "45",
             "--suppress-health-check", "all", "--no-color"],
            capture_output=True, text=True, timeout=150, cwd=tmp_path,
        )
    finally:
        srv.stop()
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-4000:]
    n_ops = sum(len(ops) for ops in create_app(ServerSettings(db=db_path)).openapi()["paths"]
                .values())
    assert f"{n_ops} selected / {n_ops} total" in out, out[-2000:]  # every operation tested
