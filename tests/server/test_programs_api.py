"""``POST /v1/programs`` through real HTTP: every bound is a 422 naming the line and what was
expected (never a 500, never a huge body), a program block of docs/instructions.md does what
its text says, and the answer is the object ``roombots program --json`` prints."""

from __future__ import annotations

import json
from pathlib import Path

import httpx
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cli import main as cli_main
from tests.roombots.programs.test_bounds import instruction
from tests.test_docs_programs import program_blocks


def _detail(r: httpx.Response) -> str:
    assert r.status_code == 422, (r.status_code, r.text[:300])
    detail: str = r.json()["detail"]
    return detail


@pytest.mark.parametrize("n", ["1000000000", "99999999999999999999999", "2000000"])
def test_a_long_step_is_a_422_naming_its_line(client: httpx.Client, n: str) -> None:
    r = client.post("/v1/programs", json={"text": f"move 0 0 1 1 0 0\nstep {n}\n"})
    assert len(r.content) < 2000
    assert _detail(r) == (f"text: line 2: step expects at most 37500 time steps "
                          f"(max_duration_s=600 s of 16 ms), got {n}")


def test_the_longest_step_is_answered(client: httpx.Client) -> None:
    r = client.post("/v1/programs", json={"text": "step 37500\n"})
    assert r.status_code == 200, r.text[:300]
    body = r.json()
    assert body["ok"] and body["duration_s"] == pytest.approx(600.0)
    assert len(body["trajectory"]["times"]) == 37501


@pytest.mark.parametrize(("text", "want"), [
    ("plate 0 0 0 1e308", "text: line 1: plate argument 3: expected a number of magnitude at "
     "most 10000, got '1e308'"),
    ("step 1\nreachLine 1 0 0 0 0 -1 1e308", "text: line 2: reachLine argument 6: expected a "
     "number of magnitude at most 10000, got '1e308'"),
    ("move 0 0 nan 0 0 0", "text: line 1: move argument 2: expected a finite number, got 'nan'"),
    ("step 1\n\nmove 0 0 1 1 0 0\nmove 200 0 0 0 0 0", "text: line 4: move 200 0 0 0 0 0: "
     "expected a move the servos can end within max_duration=120 s, got one that needs at "
     "least 200 s"),
    ("move 0 0 1 1 0 0\nmove 1 2\n", "text: line 2: move expects 6 numbers, got 2"),
])
def test_bad_numbers_are_a_422_naming_the_line(client: httpx.Client, text: str,
                                               want: str) -> None:
    assert _detail(client.post("/v1/programs", json={"text": text})) == want


def test_too_many_lines_is_a_422(client: httpx.Client) -> None:
    r = client.post("/v1/programs", json={"text": "step 1\n" * 500})
    assert _detail(r) == "text: expected at most 500 lines, got 501"


@settings(max_examples=12, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(st.lists(instruction, min_size=1, max_size=3).map("\n".join))
def test_the_route_never_500s(client: httpx.Client, text: str) -> None:
    r = client.post("/v1/programs", json={"text": text})
    assert r.status_code in (200, 422), (text, r.status_code, r.text[:300])
    if r.status_code == 422:
        assert r.json()["detail"].startswith(("text: line ", "text: expected")), r.text


def test_a_doc_program_through_the_service(client: httpx.Client) -> None:
    walk = next(b for b in program_blocks() if b.startswith("# Walk like an inchworm"))
    r = client.post("/v1/programs", json={"text": walk})
    assert r.status_code == 200, r.text[:300]
    body = r.json()
    assert body["ok"] is True and body["issues"] == []
    assert body["final_root"] == "C0X"
    assert body["final_root2world"] == [[-1.0, 0.0, 0.0, 0.22], [0.0, -1.0, 0.0, 0.0],
                                        [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
    assert body["trajectory"]["q"][-1] == [0.0] * 6


def test_cli_json_is_the_http_answer(client: httpx.Client, tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    text = ("plate 2 0 0\nreachPlate 2 0 0 0 0 -1 0\ngrab\nmove 0 0 0 0 0 0\nrelease\n"
            "moveVC 0 0 1 1 0 0\n")
    for units in ("move", "rad"):
        http = client.post("/v1/programs", json={"text": text, "units": units,
                                                 "occupancy": {"boxes": [[1, 0, 2]]}})
        assert http.status_code == 200, http.text[:300]
        path = tmp_path / "p.txt"
        path.write_text(text)
        status = cli_main(["program", str(path), "--json", "--units", units,
                           "--occupancy", "1", "0", "2"])
        printed = json.loads(capsys.readouterr().out)
        answer = http.json()
        assert status == (0 if answer["ok"] else 1)
        assert printed.pop("elapsed_ms") >= 0 and answer.pop("elapsed_ms") >= 0
        assert printed == answer
        assert answer["moves"] and answer["plate_events"] and answer["approaches"]
