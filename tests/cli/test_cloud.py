"""``roombots cloud`` through a real subprocess."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "cli", "cloud", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120, check=False)


def _json(*args: str) -> dict[str, Any]:
    proc = _run(*args, "--json")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 1
    return json.loads(lines[0])  # type: ignore[no-any-return]


def _boxes(report: dict[str, Any]) -> set[tuple[int, ...]]:
    return {tuple(b) for b in report["boxes"]}


def test_cloud_json_of_the_issue_example() -> None:
    r = _json("--connection", "SRS", "--from", *"000000", "--to", *"001100", "--units", "move")
    assert r["size"] == len(r["boxes"]) > 4
    assert all(len(b) == 3 and all(isinstance(v, int) for v in b) for b in r["boxes"])
    assert [0, 0, 0] in r["boxes"]
    # start (I shape) and end (U shape) boxes are in it
    assert {(0, 0, 0), (0, 0, 1), (0, 0, 2), (0, 0, 3)} <= _boxes(r)
    assert {(1, 0, 1), (1, 0, 0)} <= _boxes(r)
    assert r["duration_s"] > 0.5
    assert r["self_collision"] is False


def test_radians_accept_negative_numbers() -> None:
    s = f"{-2 * math.pi / 3:.10f}"
    rad = _json("--units", "rad", "--from", s, "0", "0", "0", "0", "0", "--to", *"000000")
    move = _json("--units", "move", "--from", "-1", "0", "0", "0", "0", "0", "--to", *"000000")
    assert _boxes(rad) == _boxes(move)
    assert rad["q_path_rad"][0][0] < 0


def test_via_is_the_union_of_the_legs() -> None:
    a, v, b = "000000", "001100", "101100"
    whole = _json("--from", *a, "--via", *v, "--to", *b)
    leg1 = _json("--from", *a, "--to", *v)
    leg2 = _json("--from", *v, "--to", *b)
    assert _boxes(whole) == _boxes(leg1) | _boxes(leg2)
    assert whole["duration_s"] == leg1["duration_s"] + leg2["duration_s"]
    assert len(whole["q_path_rad"]) == 3


def test_constant_law_duration() -> None:
    # one S step at full speed (2π/3 rad/s) takes 1 s, rounded up to 16 ms steps
    r = _json("--law", "constant", "--from", *"000000", "--to", *"000001")
    assert r["law"] == "constant"
    assert 1.0 <= r["duration_s"] <= 1.016 + 1e-9
    servo = _json("--from", *"000000", "--to", *"000001")
    assert servo["duration_s"] > r["duration_s"]


def test_text_output_and_bad_input() -> None:
    proc = _run("--from", *"000000", "--to", *"000010")
    assert proc.returncode == 0
    assert "size" in proc.stdout and "(0,0,0)" in proc.stdout
    bad = _run("--from", *"000000", "--to", *"000010", "--accuracy", "5")
    assert bad.returncode == 2
    assert "accuracy" in bad.stderr and "expected" in bad.stderr
    short = _run("--from", "0", "0", "--to", *"000000")
    assert short.returncode != 0
