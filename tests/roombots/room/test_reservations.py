"""roombots.room.reservations: box keys, the invariant checker, the wait-for graph, the
event-log replay checker."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from roombots.room.reservations import (
    Holding,
    box_keys,
    boxes_of_keys,
    choose_victim,
    conflicts,
    find_cycle,
    replay_events,
    reservation_boxes,
    violations,
)


@given(st.lists(st.tuples(st.integers(0, 6), st.integers(0, 4), st.integers(0, 2)),
                max_size=30))
def test_keys_round_trip(boxes: list[tuple[int, int, int]]) -> None:
    shape = (7, 5, 3)
    keys = box_keys(np.array(boxes, dtype=np.int64).reshape(-1, 3), shape)
    assert len(keys) == len(set(boxes))
    back = {tuple(b) for b in boxes_of_keys(keys, shape).tolist()}
    assert back == set(boxes)


def test_keys_outside_the_room_are_refused() -> None:
    with pytest.raises(ValueError, match=r"inside the room \[0, 0, 0\]..\[6, 4, 2\], got "
                                         r"\[7, 0, 0\]"):
        box_keys([[7, 0, 0]], (7, 5, 3))


def test_violations() -> None:
    h = [Holding(1, frozenset({0}), frozenset({0, 1, 2})), Holding(2, frozenset({5}),
                                                                  frozenset({5, 6}))]
    assert violations(h) == []
    assert violations(h, {9: frozenset({7})}) == []
    bad = violations([*h, Holding(3, frozenset({2}), frozenset({2, 6}))])
    kinds = sorted((v.kind, v.a, v.b) for v in bad)
    assert kinds == [("reservation_meets_robot", 1, 3), ("reservations_overlap", 1, 3),
                     ("reservations_overlap", 2, 3)]
    assert [v.kind for v in violations(h, {4: frozenset({6})})] == ["reservation_meets_plate"]
    with pytest.raises(ValueError, match="one per robot"):
        violations([h[0], h[0]])


def test_conflicts() -> None:
    h = [Holding(1, frozenset({0}), frozenset({0, 1})), Holding(2, frozenset({5}))]
    assert conflicts({1, 5, 8}, 3, h, {7: frozenset({8})}) == {
        "reserved": [1], "current": [2], "plates": [7]}
    assert conflicts({0, 1}, 1, h) == {"reserved": [], "current": [], "plates": []}


def test_cycles() -> None:
    assert find_cycle({1: [2], 2: [3]}) is None
    assert find_cycle({1: [2], 2: [1]}) in ([1, 2], [2, 1])
    assert find_cycle({1: [2], 2: [3], 3: [1]}, start=2) == [2, 3, 1]
    assert find_cycle({1: [2], 2: [3], 3: [2]}, start=1) is None  # 1 is not on the cycle
    assert find_cycle({1: [2], 2: [3], 3: [2]}) == [2, 3]
    assert choose_victim([1, 2, 3], 2) == 2
    assert choose_victim([1, 5, 3]) == 5
    with pytest.raises(ValueError):
        choose_victim([])


@given(st.dictionaries(st.integers(0, 6), st.lists(st.integers(0, 6), max_size=3),
                       max_size=7))
def test_cycle_is_a_real_cycle(graph: dict[int, list[int]]) -> None:
    c = find_cycle(graph)
    # brute force: is there any cycle?
    def reach(a: int, b: int) -> bool:
        seen, todo = set(), [a]
        while todo:
            n = todo.pop()
            for m in graph.get(n, []):
                if m == b:
                    return True
                if m not in seen:
                    seen.add(m)
                    todo.append(m)
        return False
    has = any(reach(n, n) for n in graph)
    assert (c is not None) == has
    if c is not None:
        for x, y in zip(c, c[1:] + c[:1], strict=True):
            assert y in graph[x]


def test_reservation_boxes_and_horizon() -> None:
    from roombots.room.footholds import Fixed
    from roombots.room.walk import LockStep, MoveStep, WalkStep

    def move(cloud: list[list[int]]) -> MoveStep:
        return MoveStep(Fixed.C0X, (0, 0, 0, 0, 0, -1, 0), np.zeros((2, 6)), np.zeros((2, 6)),
                        np.array(cloud), 1.0, "none", np.zeros(1, dtype=np.int64))

    steps: list[WalkStep] = [move([[0, 0, 1], [0, 0, 2]]),
                             LockStep(Fixed.C3X, (0, 0, 0, 0, 0, -1, 0)), move([[1, 0, 1]])]
    cur = [[0, 0, 0]]
    assert reservation_boxes(steps, cur).tolist() == [[0, 0, 0], [0, 0, 1], [0, 0, 2],
                                                      [1, 0, 1]]
    assert reservation_boxes(steps, cur, 2).tolist() == [[0, 0, 0], [0, 0, 1], [0, 0, 2]]
    with pytest.raises(ValueError, match="horizon"):
        reservation_boxes(steps, cur, 0)


def test_replay_finds_a_double_grant() -> None:
    ok = [{"seq": 1, "kind": "robot", "data": {"robot_boxes": {"1": [0]}}},
          {"seq": 2, "kind": "robot", "data": {"robot_boxes": {"2": [9]}}},
          {"seq": 3, "kind": "reservation", "data": {"reservation": 1, "robot": 1,
                                                     "boxes": [0, 1], "state": "active"}},
          {"seq": 4, "kind": "reservation", "data": {"reservation": 1, "robot": 1,
                                                     "boxes": [], "state": "released"}},
          {"seq": 5, "kind": "reservation", "data": {"reservation": 2, "robot": 2,
                                                     "boxes": [9, 1], "state": "active"}}]
    assert replay_events(ok) == []
    bad = [*ok[:3], ok[4]]
    assert len(replay_events(bad)) == 1 and "share [1]" in replay_events(bad)[0]
    meets = [*ok[:3], {"seq": 6, "kind": "robot", "data": {"robot_boxes": {"2": [1]}}}]
    assert "meets robot 2" in replay_events(meets)[0]
