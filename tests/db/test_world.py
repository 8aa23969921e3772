"""The world database (db/world.py) directly: grants, progress, leases, waits, deadlock,
tokens, persistence, and the safety invariant under random interleavings (hypothesis)."""

from __future__ import annotations

import random
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from db.world import Conflict, NotFound, Proposal, RobotRow, Snapshot, World
from roombots.room.reservations import Holding, replay_events, violations

SHAPE = (4, 4, 2)
N_KEYS = 4 * 4 * 2


class Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def room_json() -> dict[str, Any]:
    return {"shape": list(SHAPE), "solid": [], "sites": []}


def step(boxes: set[int], after: set[int]) -> dict[str, Any]:
    """A plan step sweeping ``boxes`` that leaves the robot in ``after`` (within them)."""
    return {"kind": "move", "boxes": sorted(boxes | after),
            "after": {"fixed": "C0X", "site": [0, 0, 0, 0, 0, -1, 0], "q": [0.0] * 6,
                      "boxes": sorted(after)}}


def fixed_planner(proposal: Proposal) -> Any:
    def plan(snap: Snapshot, me: RobotRow) -> Proposal:
        return proposal
    return plan


def safe(world: World, room: str = "r") -> list[Any]:
    snap = world.snapshot(room)
    return violations(snap.holdings(), snap.lying_plates())


@pytest.fixture()
def world(tmp_path: Path) -> World:
    w = World(tmp_path / "world.sqlite", lease_s=10.0, clock=Clock())
    w.put_room("r", room_json())
    return w


def test_grant_progress_release(world: World) -> None:
    a, _ = world.add_robot("r", "a", "SRS", "C0X", [0, 0, 0, 0, 0, -1, 0], [0] * 6, {0})
    plan = fixed_planner(Proposal("found", (step({1, 2}, {2}), step({3}, {3}))))
    ans = world.request_walk("r", a, {"site": [1]}, plan)
    assert ans.status == "found" and ans.reservation is not None
    assert ans.reservation["boxes"] == [0, 1, 2, 3] and ans.reservation["steps"] == [0, 2]
    with pytest.raises(Conflict, match="step: expected 0"):
        world.progress("r", a, 1, "done")
    out = world.progress("r", a, 0, "done")
    assert out["state"] == "moving" and out["reservation"]["boxes"] == [2, 3]
    snap = world.snapshot("r")
    assert snap.robot(a).boxes == {2}
    out = world.progress("r", a, 1, "done")
    assert out["state"] == "idle" and out["reservation"] is None and out["plan_done"]
    assert world.snapshot("r").reservations == ()
    assert world.snapshot("r").robot(a).boxes == {3}


def test_horizon_reserves_only_the_next_steps(world: World) -> None:
    a, _ = world.add_robot("r", "a", "SRS", "C0X", [0, 0, 0, 0, 0, -1, 0], [0] * 6, {0})
    plan = fixed_planner(Proposal("found", (step({1}, {1}), step({2}, {2}), step({3}, {3}))))
    ans = world.request_walk("r", a, {"site": [1]}, plan, horizon=1)
    assert ans.reservation is not None and ans.reservation["boxes"] == [0, 1]
    assert ans.reservation["steps"] == [0, 1]
    out = world.progress("r", a, 0, "done")
    assert out["reservation"] is None and not out["plan_done"]


def test_conflicting_proposal_is_never_granted(world: World) -> None:
    a, _ = world.add_robot("r", "a", "SRS", "C0X", [0, 0, 0, 0, 0, -1, 0], [0] * 6, {0})
    b, _ = world.add_robot("r", "b", "SRS", "C0X", [0, 0, 0, 0, 0, -1, 0], [0] * 6, {9})
    assert world.request_walk("r", a, {}, fixed_planner(Proposal(
        "found", (step({1, 2}, {2}),)))).status == "found"
    # b's planner (stale, adversarial) proposes a's reserved box 2 and a's box 0
    for boxes in ({2, 10}, {0, 10}):
        ans = world.request_walk("r", b, {}, fixed_planner(Proposal(
            "found", (step(boxes, {10}),))))
        assert ans.status == "wait" and ans.waiting_for == (a,)
        assert ans.replans == world.max_replans
    assert safe(world) == []
    assert replay_events(world.all_events()) == []


def test_robot_boxes_must_be_free(world: World) -> None:
    world.add_robot("r", "a", "SRS", "C0X", [0, 0, 0, 0, 0, -1, 0], [0] * 6, {0, 1})
    with pytest.raises(Conflict, match="boxes"):
        world.add_robot("r", "b", "SRS", "C0X", [0, 0, 0, 0, 0, -1, 0], [0] * 6, {1, 5})
    with pytest.raises(Conflict, match="already has a robot"):
        world.add_robot("r", "a", "SRS", "C0X", [0, 0, 0, 0, 0, -1, 0], [0] * 6, {7})
    with pytest.raises(NotFound, match="no room"):
        world.add_robot("nowhere", "c", "SRS", "C0X", [0, 0, 0, 0, 0, -1, 0], [0] * 6, {7})
    with pytest.raises(ValueError, match="name: expected"):
        world.add_robot("r", "bad name!", "SRS", "C0X", [0] * 7, [0] * 6, {7})


def test_tokens(world: World) -> None:
    a, ta = world.add_robot("r", "a", "SRS", "C0X", [0, 0, 0, 0, 0, -1, 0], [0] * 6, {0})
    _b, tb = world.add_robot("r", "b", "SRS", "C0X", [0, 0, 0, 0, 0, -1, 0], [0] * 6, {5})
    assert ta != tb
    assert world.auth_robot("r", a, ta) == "ok"
    assert world.auth_robot("r", a, tb) == "forbidden"
    assert world.auth_robot("r", a, "guess") == "unknown"
    assert world.auth_robot("r", a, None) == "unknown"
    with pytest.raises(NotFound):
        world.auth_robot("r", 99, ta)


def test_lease_expiry_makes_the_robot_stale_and_keeps_its_boxes(world: World) -> None:
    clock = world.clock
    assert isinstance(clock, Clock)
    a, _ = world.add_robot("r", "a", "SRS", "C0X", [0, 0, 0, 0, 0, -1, 0], [0] * 6, {0})
    b, _ = world.add_robot("r", "b", "SRS", "C0X", [0, 0, 0, 0, 0, -1, 0], [0] * 6, {9})
    world.request_walk("r", a, {}, fixed_planner(Proposal("found", (step({1, 2}, {2}),))))
    clock.t += 11  # > the 10 s lease, no progress
    snap = world.snapshot("r")
    assert snap.robot(a).state == "stale"
    assert snap.reservations[0].state == "stale" and snap.reservations[0].boxes == {0, 1, 2}
    with pytest.raises(Conflict, match="stale"):
        world.request_walk("r", a, {}, fixed_planner(Proposal("found", (step({3}, {3}),))))
    with pytest.raises(Conflict, match="stale"):
        world.progress("r", a, 0, "done")
    ans = world.request_walk("r", b, {}, fixed_planner(Proposal("found", (step({1}, {1}),))))
    assert ans.status == "wait" and ans.waiting_for == (a,)
    world.clear("r", a)
    assert world.snapshot("r").robot(a).state == "idle"
    ans = world.request_walk("r", b, {}, fixed_planner(Proposal("found", (step({1}, {1}),))))
    assert ans.status == "found"
    assert [e["kind"] for e in world.events("r") if e["kind"] == "stale"] == ["stale"]


def test_progress_renews_the_lease(world: World) -> None:
    clock = world.clock
    assert isinstance(clock, Clock)
    a, _ = world.add_robot("r", "a", "SRS", "C0X", [0, 0, 0, 0, 0, -1, 0], [0] * 6, {0})
    world.request_walk("r", a, {}, fixed_planner(Proposal(
        "found", tuple(step({i}, {i}) for i in range(1, 5)))))
    for i in range(3):
        clock.t += 8
        assert world.progress("r", a, i, "done")["state"] == "moving"
    assert world.snapshot("r").robot(a).state == "moving"


def test_failed_keeps_boxes_until_the_robot_says_where_it_is(world: World) -> None:
    a, _ = world.add_robot("r", "a", "SRS", "C0X", [0, 0, 0, 0, 0, -1, 0], [0] * 6, {0})
    world.request_walk("r", a, {}, fixed_planner(Proposal("found", (step({1, 2}, {2}),))))
    out = world.progress("r", a, 0, "failed")
    assert out["state"] == "failed"
    snap = world.snapshot("r")
    assert snap.reservations[0].state == "failed" and snap.reservations[0].boxes == {0, 1, 2}
    with pytest.raises(Conflict, match="failed"):
        world.request_walk("r", a, {}, fixed_planner(Proposal("found", (step({3}, {3}),))))
    pose = {"fixed": "C0X", "site": [0, 0, 0, 0, 0, -1, 0], "q": [0.0] * 6, "boxes": [1]}
    out = world.progress("r", a, 0, "failed", pose)
    assert out["state"] == "idle"
    snap = world.snapshot("r")
    assert snap.reservations == () and snap.robot(a).boxes == {1}


def test_deadlock_is_detected_and_broken(world: World) -> None:
    a, _ = world.add_robot("r", "a", "SRS", "C0X", [0, 0, 0, 0, 0, -1, 0], [0] * 6, {0})
    b, _ = world.add_robot("r", "b", "SRS", "C0X", [0, 0, 0, 0, 0, -1, 0], [0] * 6, {20})
    world.request_walk("r", a, {}, fixed_planner(Proposal(
        "found", (step({1}, {1}), step({2}, {2}), step({3}, {3})))), horizon=3)
    world.request_walk("r", b, {}, fixed_planner(Proposal(
        "found", (step({21}, {21}), step({22}, {22}), step({23}, {23})))), horizon=3)
    # a wants through b's reservation, then b through a's: a cycle
    wa = world.request_walk("r", a, {}, fixed_planner(Proposal("wait", waiting_for=(b,))))
    assert wa.status == "wait" and wa.waiting_for == (b,)
    wb = world.request_walk("r", b, {}, fixed_planner(Proposal("wait", waiting_for=(a,))))
    assert wb.status == "yield" and wb.deadlock is not None and set(wb.deadlock) == {a, b}
    snap = world.snapshot("r")
    rb = next(v for v in snap.reservations if v.robot == b)
    assert rb.boxes == {20, 21}  # where it stands and the step in progress only
    assert next(e for e in world.events("r") if e["kind"] == "deadlock")["data"]["victim"] == b
    # a, asking again, is no longer blocked by b's released boxes
    ans = world.request_walk("r", a, {}, fixed_planner(Proposal(
        "found", (step({22, 23}, {23}),))))
    assert ans.status == "found"
    assert safe(world) == [] and replay_events(world.all_events()) == []


def test_planning_changes_nothing(world: World) -> None:
    """A ``planning`` answer (the planner needs more requests) keeps the robot as it was:
    its state stays, nothing is reserved or logged; a later decided answer replaces the
    wait (``no_path``: the robot waits no more, idle)."""
    a, _ = world.add_robot("r", "a", "SRS", "C0X", [0, 0, 0, 0, 0, -1, 0], [0] * 6, {0})
    b, _ = world.add_robot("r", "b", "SRS", "C0X", [0, 0, 0, 0, 0, -1, 0], [0] * 6, {20})
    world.request_walk("r", b, {}, fixed_planner(Proposal("found", (step({21}, {21}),))))
    world.request_walk("r", a, {}, fixed_planner(Proposal("wait", waiting_for=(b,))))
    n_events = len(world.events("r"))
    ans = world.request_walk("r", a, {}, fixed_planner(Proposal(
        "planning", reason="still planning", extra={"retry_after_ms": 30.0})))
    assert ans.status == "planning" and ans.reservation is None and ans.steps == ()
    assert ans.extra["retry_after_ms"] == 30.0 and ans.reason == "still planning"
    snap = world.snapshot("r")
    assert snap.robot(a).state == "waiting"
    assert len(world.events("r")) == n_events
    ans = world.request_walk("r", a, {}, fixed_planner(Proposal("no_path", reason="none")))
    assert ans.status == "no_path" and world.snapshot("r").robot(a).state == "idle"
    assert safe(world) == [] and replay_events(world.all_events()) == []


def test_a_stale_wait_edge_makes_no_false_deadlock(world: World) -> None:
    a, _ = world.add_robot("r", "a", "SRS", "C0X", [0, 0, 0, 0, 0, -1, 0], [0] * 6, {0})
    b, _ = world.add_robot("r", "b", "SRS", "C0X", [0, 0, 0, 0, 0, -1, 0], [0] * 6, {20})
    world.request_walk("r", b, {}, fixed_planner(Proposal("found", (step({21}, {21}),))))
    world.request_walk("r", a, {}, fixed_planner(Proposal("wait", waiting_for=(b,))))
    world.progress("r", b, 0, "done")  # b's reservation is gone: a's wait edge is stale
    wb = world.request_walk("r", b, {}, fixed_planner(Proposal("wait", waiting_for=(a,))))
    assert wb.status == "wait"


def test_state_survives_reopening(tmp_path: Path) -> None:
    path = tmp_path / "w.sqlite"
    w = World(path, clock=Clock())
    w.put_room("r", room_json())
    a, tok = w.add_robot("r", "a", "SRS", "C0X", [0, 0, 0, 0, 0, -1, 0], [0] * 6, {0})
    w.request_walk("r", a, {}, fixed_planner(Proposal("found", (step({1}, {1}),
                                                                 step({2}, {2})))))
    w.progress("r", a, 0, "done")
    before = w.snapshot("r")
    w.close()
    w2 = World(path, clock=Clock())
    after = w2.snapshot("r")
    assert after.robots == before.robots and after.reservations == before.reservations
    assert w2.auth_robot("r", a, tok) == "ok"
    assert w2.progress("r", a, 1, "done")["state"] == "idle"


# --- random interleavings ------------------------------------------------------------------

ops = st.lists(st.tuples(st.sampled_from(["walk", "walk", "done", "done", "fail", "tick",
                                          "clear", "where"]),
                         st.integers(0, 3), st.integers(0, 2**31 - 1)),
               min_size=1, max_size=40)


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(ops=ops)
def test_safety_invariant_under_random_interleavings(tmp_path_factory: pytest.TempPathFactory,
                                                     ops: list[tuple[str, int, int]]) -> None:
    """Four robots; adversarial planners propose random steps (often through others'
    boxes, as a planner working on a stale snapshot would); progress, failures, lease expiry
    and admin clears interleave. After every operation the state is safe, and replaying the
    event log finds no moment that was not."""
    clock = Clock()
    w = World(tmp_path_factory.mktemp("w") / "w.sqlite", lease_s=10.0, clock=clock,
              max_replans=1)
    w.put_room("r", room_json())
    ids = [w.add_robot("r", f"r{i}", "SRS", "C0X", [0, 0, 0, 0, 0, -1, 0], [0] * 6,
                       {i * 8})[0] for i in range(4)]
    for op, who, seed in ops:
        rng = random.Random(seed)
        rid = ids[who]
        snap = w.snapshot("r")
        me = snap.robot(rid)
        try:
            if op == "walk":
                n = rng.randint(1, 3)
                steps = []
                for _ in range(n):
                    boxes = set(rng.sample(range(N_KEYS), rng.randint(1, 4)))
                    steps.append(step(boxes, {rng.choice(sorted(boxes))}))
                kind = rng.choice(["found", "found", "wait", "no_path"])
                others = [i for i in ids if i != rid]
                prop = Proposal(kind, tuple(steps) if kind == "found" else (),
                                tuple(rng.sample(others, 1)) if kind == "wait" else ())
                w.request_walk("r", rid, {}, fixed_planner(prop),
                               rng.choice([None, 1, 2]))
            elif op == "done":
                mine = [v for v in snap.reservations if v.robot == rid]
                w.progress("r", rid, mine[0].next_step if mine else 0, "done")
            elif op == "fail":
                w.progress("r", rid, 0, "failed")
            elif op == "where":
                w.progress("r", rid, 0, "failed", {"fixed": "C0X", "site": [0] * 7,
                                                   "q": [0.0] * 6, "boxes": sorted(me.boxes)})
            elif op == "tick":
                clock.t += rng.choice([1.0, 6.0, 11.0])
            elif op == "clear":
                w.clear("r", rid)
        except Conflict:
            pass
        assert safe(w) == []
    holdings = w.snapshot("r").holdings()
    assert all(isinstance(h, Holding) for h in holdings)
    assert replay_events(w.all_events()) == []
    w.close()
