"""``roombots relay``: the offline plan is the HTTP dry run's answer (one JSON view,
``relay_view``), from a room file or ``--floor``; text output lists the legs; exit statuses
(0 planned, 1 no_chain, 2 bad argument)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from cli import main
from roombots.room.builders import floor
from roombots.room.relay import spot_boxes
from roombots.room.room import Room
from server.settings import ServerSettings
from tests.roombots.room.test_walk import full_srs_db
from tests.server.conftest import LiveServer, start_server

ROOM = floor(Room.empty((14, 13, 6)))
STANDS = [[4, 3, 1, 0, 0, -1, 0], [4, 8, 1, 0, 0, -1, 1], [9, 8, 1, 0, 0, -1, 2]]
ROBOTS = [a for s in STANDS for a in ("--robot", *map(str, s))]
ARGS = [*ROBOTS, "--plate", "6", "3", "1", "--to", "9", "5.5", "1"]
ADMIN = {"Authorization": "Bearer admin-secret"}


@pytest.fixture(scope="module")
def db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return full_srs_db(tmp_path_factory)


@pytest.fixture(scope="module")
def server(db: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    world = tmp_path_factory.mktemp("relay-cli") / "world.sqlite"
    srv = start_server(ServerSettings(db=db, world_db=world, token="admin-secret",
                                      preload=False))
    try:
        yield srv
    finally:
        srv.stop()


def test_cli_json_is_the_http_dry_run(db: Path, server: LiveServer, tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    room_file = tmp_path / "floor.json"
    room_file.write_text(json.dumps(ROOM.to_json(bits=True)))
    assert main(["relay", str(room_file), *ARGS, "--db", str(db), "--json", "--steps"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "planned" and out["chain"] == [1, 2, 3], out
    with httpx.Client(base_url=server.url, timeout=300) as http:
        assert http.put("/v1/rooms/cli", headers=ADMIN, json=ROOM.to_json(bits=True)
                        ).status_code == 200
        for n, site in enumerate(STANDS):
            r = http.post("/v1/rooms/cli/robots", headers=ADMIN, json={
                "name": f"m{n}", "connection": "SRS", "fixed": "C0X", "site": site,
                "q": [0] * 6})
            assert r.json()["id"] == n + 1, r.text
        boxes = spot_boxes((6.0, 3.0, 1.0), ROOM).tolist()
        plate = http.post("/v1/rooms/cli/plates", headers=ADMIN,
                          json={"name": "p", "boxes": boxes}).json()["id"]
        assert plate == 1
        ans = http.post("/v1/rooms/cli/tasks/relay", headers=ADMIN, json={
            "plate": 1, "to": {"at": [9, 5.5, 1]}, "dry_run": True}).json()
    assert {k: v for k, v in ans.items() if k not in ("task", "reservation")} == out
    # --floor gives the same room; the text lists each leg.
    assert main(["relay", "--floor", "14", "13", "6", *ARGS, "--db", str(db)]) == 0
    text = capsys.readouterr().out
    assert text.startswith("relay: planned\n  chain [1, 2, 3]: 3 legs, 55 steps")
    assert "leg 2: robot 3 picks at [6.5, 8.0, 1.0], puts at [9.0, 5.5, 1.0]" in text


def test_cli_statuses(capsys: pytest.CaptureFixture[str]) -> None:
    one = ["--robot", *map(str, STANDS[0]), "--plate", "6", "3", "1", "--to", "9", "5.5", "1"]
    assert main(["relay", "--floor", "14", "13", "6", *one, "--no-turns", "--json"]) == 1
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "no_chain" and out["why"] == "too_few_robots"
    bad = [*ROBOTS, "--plate", "6", "3", "1", "--to", "9", "5.25", "1"]
    assert main(["relay", "--floor", "14", "13", "6", *bad, "--no-turns"]) == 2
    assert "to: expected whole or half boxes" in capsys.readouterr().err
    assert main(["relay", *ARGS, "--no-turns"]) == 2  # no room
    assert "expected one of a room FILE" in capsys.readouterr().err
    assert main(["relay", "--floor", "1", "13", "6", *ARGS, "--no-turns"]) == 2
    assert "floor: expected 3 sizes in 2..256" in capsys.readouterr().err
    twice = ["--robot", *map(str, STANDS[0]), *ARGS]
    assert main(["relay", "--floor", "14", "13", "6", *twice, "--no-turns"]) == 2
    assert "meet robot 1's" in capsys.readouterr().err
