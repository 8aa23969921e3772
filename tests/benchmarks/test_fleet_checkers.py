"""The fleet benchmark's checkers (benchmarks/fleet_http.py) find what they are there for:
a double grant, an acknowledged change missing from the event log, a half-granted plan, and
the client's pose bookkeeping follows a walk's locks and unlocks. (The benchmark itself runs
a server for minutes: not a test; its ``--smoke`` mode takes about a minute.)"""

from __future__ import annotations

import sqlite3
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

from fleet_http import Pose, double_grants, half_granted, lost_acks, read_events

from db.world import Proposal, RobotRow, Snapshot, World


def ev(seq: int, room: str, robot: int, res: int, boxes: list[int], state: str = "active",
       **extra: Any) -> dict[str, Any]:
    return {"seq": seq, "room": room, "kind": "reservation", "robot": robot,
            "data": {"reservation": res, "robot": robot, "boxes": boxes, "state": state,
                     **extra}}


def test_double_grants_counts_a_grant_into_another_robots_reservation() -> None:
    log = [ev(1, "bench", 1, 10, [1, 2], plan=1), ev(2, "bench", 2, 11, [2, 3], plan=2)]
    assert double_grants(log, "bench") == (2, 1)
    # the same boxes in another room, or after the first is released: no double grant
    other = [ev(1, "warmup", 1, 10, [1, 2], plan=1), ev(2, "bench", 2, 11, [2, 3], plan=2)]
    assert double_grants(other, "bench") == (1, 0)
    released = [ev(1, "bench", 1, 10, [1, 2], plan=1),
                ev(2, "bench", 1, 10, [], "released", step=0),
                ev(3, "bench", 2, 11, [2, 3], plan=2)]
    assert double_grants(released, "bench") == (2, 0)
    # a robot's own new grant over its old reservation is not double
    own = [ev(1, "bench", 1, 10, [1, 2], plan=1), ev(2, "bench", 1, 11, [2, 3], plan=2)]
    assert double_grants(own, "bench") == (2, 0)


def test_lost_acks_names_what_the_log_lacks() -> None:
    log = [ev(1, "bench", 1, 10, [1, 2], plan=1), ev(2, "bench", 1, 10, [2], step=0)]
    assert lost_acks(log, [10], [(10, 0)]) == []
    assert lost_acks(log, [10, 12], [(10, 0), (10, 1)]) == [
        "grant of reservation 12", "step 1 of reservation 10"]


def test_half_granted_reads_the_world_file(tmp_path: Path) -> None:
    path = tmp_path / "world.sqlite"
    w = World(path, lease_s=60.0, clock=lambda: 1000.0)
    w.put_room("r", {"shape": [4, 4, 2], "solid": [], "sites": []})
    a, _ = w.add_robot("r", "a", "SRS", "C0X", [0, 0, 0, 0, 0, -1, 0], [0] * 6, {0})
    st = {"kind": "move", "boxes": [0, 1],
          "after": {"fixed": "C0X", "site": [0, 0, 0, 0, 0, -1, 0], "q": [0.0] * 6,
                    "boxes": [1]}}

    def plan(snap: Snapshot, me: RobotRow) -> Proposal:
        return Proposal("found", (st, st))

    assert w.request_walk("r", a, {"site": [1, 0, 0, 0, 0, -1]}, plan).status == "found"
    w.close()
    assert half_granted(path) == []
    events = read_events(path)
    assert [e["kind"] for e in events][-1] == "reservation"
    con = sqlite3.connect(path)
    con.execute("UPDATE robots SET plan = NULL")  # the robot no longer knows its plan
    con.commit()
    con.close()
    bad = half_granted(path)
    assert len(bad) == 1 and "robot's plan None" in bad[0]


def test_pose_after_follows_locks_and_unlocks() -> None:
    start = Pose("C0X", [1, 1, 1, 0, 0, -1, 0], [0.0] * 6)
    steps = [{"kind": "move", "path": [[0] * 6, [0, 0, 1, 1, 0, 0]]},
             {"kind": "lock", "connector": "C3X", "site": [2, 1, 1, 0, 0, -1, 0]},
             {"kind": "unlock", "connector": "C0X"},
             {"kind": "move", "path": [[0, 0, 1, 1, 0, 0], [0, 0, 0, 1, 0, 0]]}]
    assert start.after(steps, 0) == Pose("C0X", [1, 1, 1, 0, 0, -1, 0], [0, 0, 1, 1, 0, 0])
    assert start.after(steps, 1).fixed == "C0X"
    assert start.after(steps, 2) == Pose("C3X", [2, 1, 1, 0, 0, -1, 0], [0, 0, 1, 1, 0, 0])
    assert start.after(steps, 3) == Pose("C3X", [2, 1, 1, 0, 0, -1, 0], [0, 0, 0, 1, 0, 0])
