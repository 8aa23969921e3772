"""``roombots room`` through a real process: describe, presets, --out, errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from roombots.room.builders import PRESETS, preset
from roombots.room.room import Room
from tests.cli.test_model import run


@pytest.mark.parametrize("name", list(PRESETS))
def test_preset_written_and_read_back(name: str, tmp_path: Path) -> None:
    out = tmp_path / "room.json"
    made = run("room", "--preset", name, "--out", str(out), "--json")
    assert made.returncode == 0, made.stderr
    summary = json.loads(made.stdout)
    room = preset(name)
    assert summary["shape"] == list(room.shape) and summary["sites"] == room.n_sites
    assert Room.from_json(json.loads(out.read_text())) == room
    read = run("room", str(out), "--json")
    assert read.returncode == 0, read.stderr
    again = json.loads(read.stdout)
    assert again == {k: v for k, v in summary.items() if k != "written"}


def test_describe_text_bits_and_site_list(tmp_path: Path) -> None:
    path = tmp_path / "r.json"
    room = Room.from_boxes((3, 3, 2), [[i, j, 0] for i in range(3) for j in range(3)],
                           [[1, 1, 0], [0, 0, 0]], name="plate")
    path.write_text(json.dumps(room.to_json(bits=True)))
    text = run("room", str(path), "--sites")
    assert text.returncode == 0, text.stderr
    assert "3 × 3 × 2 = 18 boxes, 9 solid (2 with sites), 9 free, 2 sites" in text.stdout
    assert "site 0 0 1 0 0 -1" in text.stdout and "site 1 1 1 0 0 -1" in text.stdout
    js = json.loads(run("room", str(path), "--sites", "--json").stdout)
    assert js["site_list"] == [[0, 0, 1, 0, 0, -1], [1, 1, 1, 0, 0, -1]]


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ('{"shape": [2, 2, 2], "solid": [[0, 0, 3]]}', "solid[0]: box [0, 0, 3] is outside"),
        ('{"shape": [300, 2, 2], "solid": []}', "shape: expected 1..256"),
        ('{"shape": [2, 2, 2], "solid": [], "sites": [[0, 0, 0]]}', "not in solid"),
        ("not json", "not JSON"),
    ],
)
def test_invalid_rooms_exit_2_with_the_field(content: str, message: str,
                                             tmp_path: Path) -> None:
    path = tmp_path / "bad.json"
    path.write_text(content)
    out = run("room", str(path))
    assert out.returncode == 2
    assert message in out.stderr and "Traceback" not in out.stderr


def test_needs_a_file_or_a_preset() -> None:
    out = run("room")
    assert out.returncode == 2 and "expected a room FILE or --preset" in out.stderr
    missing = run("room", "/nonexistent/room.json")
    assert missing.returncode == 2 and "cannot read" in missing.stderr
