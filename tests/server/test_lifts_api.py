"""``POST /v1/lifts`` through real HTTP: a lift that works, the statuses that say why one is
impossible, 422s naming the field, and the same object as ``roombots lift --json``."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest

from cli import main as cli_main
from roombots import model
from server.settings import ServerSettings
from tests.roombots.room.test_lift import ROOM, grip_q
from tests.roombots.room.test_walk import full_srs_db
from tests.server.conftest import start_server


def body(target: dict[str, object], units: str = "rad", **extra: object) -> dict[str, object]:
    a, b = grip_q()
    q = [list(a), list(b)]
    if units == "move":
        q = [model.move_from_rad(np.array(v)).tolist() for v in q]
    return {"connection": "SRS", "units": units, "room": ROOM.to_json(),
            "plate": {"size": [0.44, 0.22, 0.0016], "at": [6.0, 3, 1]},
            "robots": [{"fixed": "C0X", "site": [3, 3, 1, 0, 0, -1, 1], "q": q[0]},
                       {"fixed": "C0X", "site": [9, 3, 1, 0, 0, -1, 3], "q": q[1]}],
            "target": target, **extra}


def test_a_lift_is_answered_with_both_servo_vectors_at_every_step(client: httpx.Client) -> None:
    r = client.post("/v1/lifts", json=body({"lift": 0.1, "carry": [0, 0.03]}))
    assert r.status_code == 200, r.text[:500]
    out = r.json()
    assert out["status"] == "ok", out["reason"]
    times, q = out["trajectory"]["times"], out["trajectory"]["q"]
    assert len(q) == len(times) == len(out["plate_poses"])
    assert np.asarray(q).shape[1:] == (2, 6)
    assert np.allclose(np.diff(times), 0.016)
    assert out["grip"][0] < out["grip"][1]
    assert out["max_constraint_error"]["position_m"] <= 1e-3
    assert out["program"] == "lift 0.1\ncarry 0 0.03\nput\n"
    assert out["clouds"] and all(len(c["robots"]) == 2 for c in out["clouds"])


def test_statuses_say_why_a_lift_is_impossible(client: httpx.Client) -> None:
    r = client.post("/v1/lifts", json=body({"lift": 0.6}, clouds=False))
    assert r.status_code == 200
    assert r.json()["status"] == "out_of_reach"
    strict = body({"lift": 0.1}, clouds=False)
    r = client.post("/v1/lifts", json=strict)
    assert r.json()["status"] == "ok"


@pytest.mark.parametrize(("change", "field"), [
    ({"plate": {"size": [0.1, 0.22, 0.0016], "at": [6.0, 3, 1]}}, "plate.size"),
    ({"target": {"program": "lift 0.1\nfly 2\n"}}, "target.program: line 2"),
    ({"target": {"lift": 0.1, "program": "put"}}, "target"),
])
def test_bad_fields_are_422s_naming_them(client: httpx.Client, change: dict[str, object],
                                         field: str) -> None:
    b = body({"lift": 0.1}, clouds=False)
    b.update(change)
    r = client.post("/v1/lifts", json=b)
    assert r.status_code == 422, r.text[:300]
    assert field in json.dumps(r.json()["detail"])


def test_a_site_not_of_the_room_is_a_422(client: httpx.Client) -> None:
    b = body({"lift": 0.1}, clouds=False)
    b["robots"][0]["site"] = [3, 3, 0, 0, 0, -1, 1]  # type: ignore[index]
    r = client.post("/v1/lifts", json=b)
    assert r.status_code == 422
    assert "robots[0].site" in r.json()["detail"]


def test_cli_prints_the_same_object(client: httpx.Client, tmp_path: Path,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    b = body({"lift": 0.05}, units="move", clouds=False)
    f = tmp_path / "lift.json"
    f.write_text(json.dumps(b))
    assert cli_main(["lift", str(f), "--json"]) == 0
    cli = json.loads(capsys.readouterr().out)
    http = client.post("/v1/lifts", json=b).json()
    for k in ("status", "trajectory", "grip", "plate_poses", "max_constraint_error", "program"):
        assert cli[k] == http[k] if k != "max_constraint_error" else \
            cli[k]["position_m"] == pytest.approx(http[k]["position_m"], abs=1e-12)


def test_allow_regrip_keeps_a_lift_the_footholds_can_do_and_refuses_it_with_a_program(
        client: httpx.Client) -> None:
    plain = client.post("/v1/lifts", json=body({"lift": 0.1}, clouds=False)).json()
    assert "regrip" not in plain and "legs" not in plain  # the old answer, unchanged
    r = client.post("/v1/lifts", json=body({"lift": 0.1, "allow_regrip": True}, clouds=False))
    assert r.status_code == 200, r.text[:300]
    out = r.json()
    assert out["status"] == "ok" and out["regrip"] is False
    assert out["trajectory"] == plain["trajectory"] and out["program"] == plain["program"]
    r = client.post("/v1/lifts", json=body({"program": "lift 0.1\nput\n",
                                            "allow_regrip": True}, clouds=False))
    assert r.status_code == 422
    assert "target.allow_regrip" in r.text


def test_cli_allow_regrip_needs_no_database_when_the_footholds_reach(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    b = body({"lift": 0.05, "allow_regrip": True}, clouds=False)
    f = tmp_path / "lift.json"
    f.write_text(json.dumps(b))
    assert cli_main(["lift", str(f), "--json", "--db", str(tmp_path / "absent.sqlite")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "ok" and out["regrip"] is False


@pytest.fixture(scope="module")
def walk_client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[httpx.Client]:
    """A server on the full SRS database: its roadmap serves a regrip's walks."""
    srv = start_server(ServerSettings(db=full_srs_db(tmp_path_factory)))
    try:
        with httpx.Client(base_url=srv.url, timeout=300) as c:
            yield c
    finally:
        srv.stop()


def test_allow_regrip_plans_legs_with_a_planned_departure_and_approach(
        walk_client: httpx.Client) -> None:
    """+20° is two legs of 10° (legs of at most 15°): after leg 1 each robot departs from its
    grip along the planned connection to a milestone and approaches leg 2's grip from one."""
    r = walk_client.post("/v1/lifts", json=body({"lift": 0.1, "turn": math.radians(20),
                                                 "allow_regrip": True}))
    assert r.status_code == 200, r.text[:300]
    out = r.json()
    assert out["status"] == "ok", out["reason"]
    assert out["regrip"] is True and len(out["legs"]) == 2
    assert out["max_constraint_error"]["position_m"] <= 1e-3
    assert [g["before_leg"] for g in out["regrips"]][-1] == 2
    start = body({})["robots"]
    for g in out["regrips"]:
        leg = out["legs"][g["before_leg"] - 1]
        for w in g["robots"]:
            i = w["robot"]
            # the departure starts where the robot stood (the previous leg's end, or its grip
            # at the start), the approach ends where the leg starts it
            was = (out["legs"][g["before_leg"] - 2]["trajectory"]["q"][-1][i]
                   if g["before_leg"] > 1 else start[i]["q"])  # type: ignore[index]
            back, approach = np.asarray(w["back"]["path"]), np.asarray(w["approach"]["path"])
            assert np.allclose(back[0], was, atol=1e-8)
            assert np.allclose(approach[-1], leg["trajectory"]["q"][0][i], atol=1e-8)
            assert w["back"]["retreat_m"] is not None and w["approach"]["cloud"]
        assert leg["phases"][0]["name"] == "approach"


def test_allow_regrip_grips_a_leg_from_new_sites_after_walks(walk_client: httpx.Client) -> None:
    """+30° in legs of 15° with 24 stance pairs per leg (``target.max_stances``): leg 2 is
    gripped from other boxes than the robots started on, reached by walks next to the lying
    plate (its slab checked exactly); ``max_stances`` without ``allow_regrip`` is a 422."""
    r = walk_client.post("/v1/lifts", json=body({"lift": 0.1, "turn": math.radians(30),
                                                 "allow_regrip": True, "max_stances": 24}))
    assert r.status_code == 200, r.text[:300]
    out = r.json()
    assert out["status"] == "ok", out["reason"]
    assert len(out["legs"]) == 2 and out["max_constraint_error"]["position_m"] <= 1e-3
    start = [s["site"][:3] for s in body({})["robots"]]  # type: ignore[index]
    sites = [rb["site"][:3] for rb in out["legs"][1]["robots"]]
    assert sites[0] != start[0] and sites[1] != start[1]
    walks = [w for g in out["regrips"] for w in g["robots"] if g["before_leg"] == 2]
    assert len(walks) == 2 and all(w["walk"] and w["walk"]["steps"] for w in walks)
    assert [w["foothold"]["site"][:3] for w in walks] == sites
    for extra, field in [({"max_stances": 24}, "target.max_stances"),
                         ({"carry_step": 0.055}, "target.carry_step"),
                         ({"walk_filter": True}, "target.walk_filter"),
                         ({"backtrack": 2}, "target.backtrack")]:
        r = walk_client.post("/v1/lifts", json=body({"lift": 0.1, **extra}))
        assert r.status_code == 422 and field in r.text, (field, r.text[:200])
    r = walk_client.post("/v1/lifts", json=body({"lift": 0.1, "allow_regrip": True,
                                                 "carry_step": 0.07}))
    assert r.status_code == 422 and "carry_step" in r.text
