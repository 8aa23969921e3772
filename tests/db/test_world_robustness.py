"""The world database's robustness (issue 15 follow-up): idempotent progress reports (also
across a restart after the commit), leases renewed by the robot's own calls, heartbeats and
the start-up grace, and the ``wake`` event a waiting robot can retry on."""

from __future__ import annotations

import sqlite3
from pathlib import Path
from typing import Any

import pytest

from db.world import Conflict, Proposal, World
from roombots.room.reservations import replay_events
from tests.db.test_world import Clock, fixed_planner, room_json, safe, step

SITE = [0, 0, 0, 0, 0, -1, 0]


@pytest.fixture()
def world(tmp_path: Path) -> World:
    w = World(tmp_path / "world.sqlite", lease_s=10.0, clock=Clock())
    w.put_room("r", room_json())
    return w


def _robot(world: World, name: str, box: int) -> int:
    rid, _ = world.add_robot("r", name, "SRS", "C0X", SITE, [0] * 6, {box})
    return rid


def _walk(world: World, rid: int, *steps: dict[str, Any], horizon: int | None = None) -> Any:
    return world.request_walk("r", rid, {}, fixed_planner(Proposal("found", steps)), horizon)


def _rows(world: World) -> tuple[Any, ...]:
    snap = world.snapshot("r")
    return snap.robots, snap.reservations, snap.plates


def test_a_resent_done_report_answers_the_first_answer_and_changes_nothing(
        world: World) -> None:
    a = _robot(world, "a", 0)
    _walk(world, a, step({1, 2}, {2}), step({3}, {3}))
    first = world.progress("r", a, 0, "done")
    assert first["repeated"] is False and first["state"] == "moving"
    n_events, before = len(world.all_events()), _rows(world)
    again = world.progress("r", a, 0, "done")
    assert again == {**first, "repeated": True}
    assert len(world.all_events()) == n_events and _rows(world) == before
    # the next step goes on as usual, and its own resend after the plan's end too
    last = world.progress("r", a, 1, "done")
    assert last["state"] == "idle" and last["plan_done"] and not last["repeated"]
    assert world.progress("r", a, 1, "done") == {**last, "repeated": True}
    assert world.progress("r", a, 0, "done") == {**first, "repeated": True}
    assert world.snapshot("r").robot(a).boxes == {3}
    assert replay_events(world.all_events()) == []


def test_a_different_report_of_a_reported_step_is_a_conflict_naming_the_first(
        world: World) -> None:
    a = _robot(world, "a", 0)
    _walk(world, a, step({1, 2}, {2}), step({3}, {3}))
    world.progress("r", a, 0, "done")
    with pytest.raises(Conflict, match=r"step 0 of plan .* already reported done"):
        world.progress("r", a, 0, "failed")
    pose = {"fixed": "C0X", "site": SITE, "q": [0.0] * 6, "boxes": [2]}
    with pytest.raises(Conflict, match="already reported done"):
        world.progress("r", a, 0, "failed", pose)
    assert world.snapshot("r").robot(a).state == "moving"


def test_failed_then_where_it_is_then_resends(world: World) -> None:
    a = _robot(world, "a", 0)
    _walk(world, a, step({1, 2}, {2}))
    failed = world.progress("r", a, 0, "failed")
    assert world.progress("r", a, 0, "failed") == {**failed, "repeated": True}
    assert sum(e["kind"] == "reservation" and e["data"]["state"] == "failed"
               for e in world.all_events()) == 1
    pose = {"fixed": "C0X", "site": SITE, "q": [0.0] * 6, "boxes": [1]}
    where = world.progress("r", a, 0, "failed", pose)  # the protocol's follow-up: applied
    assert where["state"] == "idle" and not where["repeated"]
    assert world.progress("r", a, 0, "failed", dict(pose)) == {**where, "repeated": True}
    with pytest.raises(Conflict, match="already reported failed with pose"):
        world.progress("r", a, 0, "failed", {**pose, "boxes": [2]})
    with pytest.raises(Conflict, match="already reported failed"):
        world.progress("r", a, 0, "failed")
    assert world.snapshot("r").robot(a).boxes == {1}


def test_a_resend_after_a_restart_between_commit_and_answer(tmp_path: Path) -> None:
    """The report was committed and the process died before answering (the file is all
    that is left): a new process answers the resend from the stored answer."""
    path = tmp_path / "w.sqlite"
    w = World(path, lease_s=10.0, clock=Clock())
    w.put_room("r", room_json())
    a, _ = w.add_robot("r", "a", "SRS", "C0X", SITE, [0] * 6, {0})
    w.request_walk("r", a, {}, fixed_planner(Proposal("found", (step({1}, {1}),
                                                                 step({2}, {2})))))
    first = w.progress("r", a, 0, "done")
    del w  # no close: as if killed (the commit is in the WAL)
    w2 = World(path, lease_s=10.0, clock=Clock())
    n = len(w2.all_events())
    assert w2.progress("r", a, 0, "done") == {**first, "repeated": True}
    assert len(w2.all_events()) == n
    assert w2.progress("r", a, 1, "done")["plan_done"]


def test_the_plan_names_which_walk_a_report_belongs_to(world: World) -> None:
    a = _robot(world, "a", 0)
    p1 = _walk(world, a, step({1}, {1})).plan
    first = world.progress("r", a, 0, "done", plan=p1)
    p2 = _walk(world, a, step({2}, {2})).plan
    assert p2 != p1
    # a late resend of the old plan's step 0 is recognised by its plan ...
    assert world.progress("r", a, 0, "done", plan=p1) == {**first, "repeated": True}
    # ... and step 0 of the new plan is a new report
    new = world.progress("r", a, 0, "done", plan=p2)
    assert not new["repeated"] and world.snapshot("r").robot(a).boxes == {2}
    with pytest.raises(Conflict, match=r"plan: robot .* is on plan"):
        world.progress("r", a, 0, "done", plan=p2 + 5)


def test_an_older_world_file_gains_the_report_table(tmp_path: Path) -> None:
    path = tmp_path / "old.sqlite"
    World(path, clock=Clock()).close()
    with sqlite3.connect(path) as con:
        con.execute("DROP TABLE progress_reports")
    w = World(path, clock=Clock())
    w.put_room("r", room_json())
    a, _ = w.add_robot("r", "a", "SRS", "C0X", SITE, [0] * 6, {0})
    w.request_walk("r", a, {}, fixed_planner(Proposal("found", (step({1}, {1}),))))
    assert w.progress("r", a, 0, "done")["plan_done"]


def test_the_robots_own_call_renews_its_lease_before_leases_are_checked(world: World) -> None:
    clock = world.clock
    assert isinstance(clock, Clock)
    a = _robot(world, "a", 0)
    _walk(world, a, step({1}, {1}), step({2}, {2}))
    clock.t += 15  # past the 10 s lease, but nobody looked: its late report is a sign of life
    out = world.progress("r", a, 0, "done")
    assert out["state"] == "moving"
    clock.t += 15  # now another robot's call looks first: a is stale
    b = _robot(world, "b", 20)
    assert world.snapshot("r").robot(a).state == "stale"
    with pytest.raises(Conflict, match="stale"):
        world.progress("r", a, 1, "done")
    with pytest.raises(Conflict, match="stale"):
        world.heartbeat("r", a)
    assert world.snapshot("r").robot(b).state == "idle"


def test_heartbeats_keep_a_slow_step_alive(world: World) -> None:
    clock = world.clock
    assert isinstance(clock, Clock)
    a = _robot(world, "a", 0)
    b = _robot(world, "b", 20)
    _walk(world, a, step({1}, {1}))
    for _ in range(4):  # a 32 s step, a heartbeat every 8 s
        clock.t += 8
        hb = world.heartbeat("r", a)
        assert hb == {"robot": a, "state": "moving", "lease_s": 10.0,
                      "expires_at": clock.t + 10.0}
        assert world.snapshot("r").robot(a).state == "moving"  # b's view agrees
    assert world.heartbeat("r", b)["expires_at"] is None  # no reservation: nothing to renew
    assert world.progress("r", a, 0, "done")["plan_done"]


def test_start_grace_expires_no_lease_in_a_new_process_s_first_lease(tmp_path: Path) -> None:
    path = tmp_path / "w.sqlite"
    clock = Clock()
    w = World(path, lease_s=10.0, clock=clock)
    w.put_room("r", room_json())
    a, _ = w.add_robot("r", "a", "SRS", "C0X", SITE, [0] * 6, {0})
    w.request_walk("r", a, {}, fixed_planner(Proposal("found", (step({1}, {1}),))))
    granted = w.snapshot("r").reservations
    clock.t += 9  # 1 s left: the server is killed and restarts now
    del w
    w2 = World(path, lease_s=10.0, clock=clock)
    assert w2.start_grace() == clock.t + 10.0
    clock.t += 9.5  # 18.5 s after the grant, 9.5 s after the restart: not stale
    snap = w2.snapshot("r")
    assert snap.robot(a).state == "moving"
    assert snap.reservations == granted  # the database is as the last answer left it
    clock.t += 1  # the grace is over and the lease long past: stale as usual
    assert w2.snapshot("r").robot(a).state == "stale"
    # a process without the grace (a script, a test) expires at once
    w3 = World(path, lease_s=10.0, clock=clock)
    assert w3.snapshot("r").robot(a).state == "stale"


def test_a_waiting_robot_is_woken_when_the_blocker_gives_boxes_up(world: World) -> None:
    a = _robot(world, "a", 0)
    b = _robot(world, "b", 20)
    _walk(world, a, step({1}, {1}), step({2}, {2}))
    ans = world.request_walk("r", b, {}, fixed_planner(Proposal("wait", waiting_for=(a,))))
    assert ans.status == "wait"
    seen = world.events("r")[-1]["seq"]
    world.progress("r", a, 0, "done")
    wakes = [e for e in world.events("r", seen) if e["kind"] == "wake"]
    assert [(e["robot"], e["data"]) for e in wakes] == [(a, {"waiting": [b],
                                                             "released_by": a})]
    seen = world.events("r")[-1]["seq"]
    world.progress("r", a, 1, "done")  # the release
    assert [e["data"]["waiting"] for e in world.events("r", seen) if e["kind"] == "wake"
            ] == [[b]]
    # a robot nobody waits for wakes no one
    ans = world.request_walk("r", b, {}, fixed_planner(Proposal("found", (step({21}, {21}),))))
    assert ans.status == "found"
    seen = world.events("r")[-1]["seq"]
    world.progress("r", b, 0, "done")
    assert not [e for e in world.events("r", seen) if e["kind"] == "wake"]
    assert safe(world) == [] and replay_events(world.all_events()) == []


def test_a_deadlock_victim_and_a_clear_wake_the_waiters(world: World) -> None:
    clock = world.clock
    assert isinstance(clock, Clock)
    a = _robot(world, "a", 0)
    b = _robot(world, "b", 20)
    _walk(world, a, step({1}, {1}), step({2}, {2}), horizon=2)
    _walk(world, b, step({21}, {21}), step({22}, {22}), horizon=2)
    world.request_walk("r", a, {}, fixed_planner(Proposal("wait", waiting_for=(b,))))
    seen = world.events("r")[-1]["seq"]
    wb = world.request_walk("r", b, {}, fixed_planner(Proposal("wait", waiting_for=(a,))))
    assert wb.status == "yield"
    assert [e["data"]["waiting"] for e in world.events("r", seen) if e["kind"] == "wake"
            ] == [[a]]
    c = _robot(world, "c", 30)
    world.request_walk("r", c, {}, fixed_planner(Proposal("wait", waiting_for=(a,))))
    clock.t += 11  # a goes stale: its boxes stay reserved, nobody is woken
    seen = world.events("r")[-1]["seq"]
    assert world.snapshot("r").robot(a).state == "stale"
    assert not [e for e in world.events("r", seen) if e["kind"] == "wake"]
    world.clear("r", a)  # the admin frees them: c, still waiting for a, is woken
    assert [e["data"]["waiting"] for e in world.events("r", seen) if e["kind"] == "wake"
            ] == [[c]]
