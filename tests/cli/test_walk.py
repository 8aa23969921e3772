"""``roombots walk``: the same walk as POST /v1/walk (one JSON view), a room file or a preset,
the program written and run clean, exit statuses (0 found, 1 not found, 2 bad argument)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from cli import main
from roombots.room.builders import bridge_8x6x4
from server.settings import ServerSettings
from tests.roombots.room.test_walk import full_srs_db
from tests.server.conftest import start_server

ARGS = ["--start-site", "1", "2", "1", "0", "0", "-1", "0", "--start-q", "0", "0", "1", "1",
        "0", "0", "--goal-site", "6", "2", "1", "0", "0", "-1"]


@pytest.fixture(scope="module")
def db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return full_srs_db(tmp_path_factory)


def _volatile(out: dict[str, object]) -> dict[str, object]:
    return {k: v for k, v in out.items() if k not in ("elapsed_ms", "run")}


def test_cli_json_is_the_http_answer(db: Path, tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    room_file = tmp_path / "bridge.json"
    room_file.write_text(json.dumps(bridge_8x6x4().to_json(bits=True)))
    prog = tmp_path / "walk.txt"
    assert main(["walk", str(room_file), *ARGS, "--db", str(db), "--json", "--run",
                 "--program", str(prog)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "found" and out["unlocks"] >= 2
    assert out["run"]["ok"] and out["run"]["problems"] == []
    assert prog.read_text() == out["program"]
    srv = start_server(ServerSettings(db=db))
    try:
        with httpx.Client(base_url=srv.url, timeout=120) as c:
            r = c.post("/v1/walk", json={
                "room": bridge_8x6x4().to_json(),
                "start": {"fixed": "C0X", "site": [1, 2, 1, 0, 0, -1, 0],
                          "q": [0, 0, 1, 1, 0, 0]},
                "goal": {"site": [6, 2, 1, 0, 0, -1]}})
    finally:
        srv.stop()
    assert r.status_code == 200
    assert _volatile(r.json()) == _volatile(out)


def test_cli_preset_text_and_exit_statuses(db: Path, capsys: pytest.CaptureFixture[str]
                                           ) -> None:
    assert main(["walk", "--preset", "bridge-8x6x4", *ARGS, "--db", str(db)]) == 0
    text = capsys.readouterr().out
    assert text.startswith("walk: found") and "unlock" in text and "lock C3X" in text
    blocked = ["--start-site", "1", "5", "1", "0", "0", "-1", "0", "--start-q", *["0"] * 6,
               "--goal-site", "2", "2", "1", "0", "0", "-1"]
    assert main(["walk", "--preset", "bridge-8x6x4", *blocked, "--db", str(db)]) == 1
    assert "no_path" in capsys.readouterr().out
    bad = [a if a != "2" else "9" for a in ARGS[:8]] + ARGS[8:]
    assert main(["walk", "--preset", "bridge-8x6x4", *bad, "--db", str(db)]) == 2
    assert "start.site" in capsys.readouterr().err


def test_cli_bad_room_file(db: Path, tmp_path: Path) -> None:
    f = tmp_path / "room.json"
    f.write_text(json.dumps({"shape": [300, 2, 2], "solid": []}))
    proc = subprocess.run([sys.executable, "-m", "cli", "walk", str(f), *ARGS, "--db",
                           str(db)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "room.shape" in proc.stderr
