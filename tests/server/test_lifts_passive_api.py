"""``POST /v1/lifts`` with ``plate.passive_roll`` through real HTTP: the passive joints'
angles in the answer, a turn the rigid grip refuses, the 422 of a non-boolean, and the CLI
printing the same object."""

from __future__ import annotations

import json
import math
from pathlib import Path

import httpx
import numpy as np
import pytest

from cli import main as cli_main
from tests.roombots.room.test_lift_passive import passive_grip
from tests.server.test_lifts_api import body


def passive_body(target: dict[str, object], clouds: bool = True) -> dict[str, object]:
    b = body(target, clouds=clouds)
    b["plate"] = {"size": [0.44, 0.22, 0.0016], "at": [6.0, 3, 1], "passive_roll": True}
    a, c = passive_grip()
    b["robots"][0]["q"] = list(a.q)  # type: ignore[index]
    b["robots"][1]["q"] = list(c.q)  # type: ignore[index]
    return b


def test_a_passive_roll_turn_is_answered_with_the_joint_angles(client: httpx.Client) -> None:
    r = client.post("/v1/lifts", json=passive_body({"lift": 0.1, "turn": math.radians(20)}))
    assert r.status_code == 200, r.text[:500]
    out = r.json()
    assert out["status"] == "ok", out["reason"]
    assert out["max_constraint_error"]["position_m"] <= 1e-3
    assert out["max_constraint_error"]["angle_rad"] <= math.radians(0.5)
    angles = np.asarray(out["passive_roll"]["angles_rad"])
    assert angles.shape == (len(out["trajectory"]["times"]), 2)
    lo_hi = np.asarray(out["passive_roll"]["range_rad"])
    assert np.all(lo_hi[:, 1] - lo_hi[:, 0] > math.radians(5))
    rigid = client.post("/v1/lifts", json=body({"lift": 0.1, "turn": math.radians(20)})).json()
    assert rigid["status"] != "ok" and "passive_roll" not in rigid


def test_passive_roll_must_be_a_boolean(client: httpx.Client) -> None:
    b = passive_body({"lift": 0.1}, clouds=False)
    b["plate"]["passive_roll"] = "yes"  # type: ignore[index]
    r = client.post("/v1/lifts", json=b)
    assert r.status_code == 422
    assert "passive_roll" in json.dumps(r.json()["detail"])


def test_cli_prints_the_same_passive_answer(client: httpx.Client, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    b = passive_body({"lift": 0.05}, clouds=False)
    f = tmp_path / "lift.json"
    f.write_text(json.dumps(b))
    assert cli_main(["lift", str(f), "--json"]) == 0
    cli = json.loads(capsys.readouterr().out)
    http = client.post("/v1/lifts", json=b).json()
    assert cli["status"] == http["status"] == "ok"
    assert np.allclose(cli["passive_roll"]["range_rad"], http["passive_roll"]["range_rad"])
