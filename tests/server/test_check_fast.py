"""The check's hot path on Python ints (issue 12) against the numpy path it replaces: the
occupancy decodes (hex and boxes), the AND and colliding boxes of a stored edge cloud, the
(row, row) -> edge table and the edge's step, and the route's bytes for hex and box bodies."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from roombots import model
from roombots.model.constants import Connection, wrap_angle
from roombots.model.grid import Grid
from roombots.planning import planner
from roombots.planning.checks import check_mask, check_move
from roombots.planning.lookup import MATCH_TOLERANCE
from roombots.planning.roadmap import Roadmap
from server.app import create_app
from server.routes.check import occupancy_mask
from server.schemas import Occupancy
from server.settings import ServerSettings
from server.state import Supervisor, sorted_boxes
from tests.roombots.room.test_walk import full_srs_db

GRIDS = [Grid.centred((4, 4, 4)), Grid.centred((3, 2, 1)), Grid.centred((0, 0, 0)),
         Grid((2, -5, 0), (5, 3, 7))]


def bitsets(grid: Grid) -> st.SearchStrategy[int]:
    return st.integers(min_value=0, max_value=(1 << grid.n_bits) - 1)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(GRIDS), st.data())
def test_mask_from_hex_is_the_words_of_words_from_hex(grid: Grid, data: st.DataObject) -> None:
    words = grid.words_from_mask(data.draw(bitsets(grid)))
    text = grid.hex_from_words(words)
    mask = grid.mask_from_hex(text)
    assert mask == grid.mask_from_words(grid.words_from_hex(text))
    assert np.array_equal(grid.words_from_mask(mask), words)
    assert grid.box_list_from_mask(mask) == grid.boxes_from_words(words).tolist()


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(GRIDS), st.text(alphabet="0123456789abcdefxyz ABC", max_size=40))
def test_mask_from_hex_fails_as_words_from_hex(grid: Grid, text: str) -> None:
    try:
        expected: int | str = grid.mask_from_words(grid.words_from_hex(text, "occupancy.bits"))
    except ValueError as err:
        expected = str(err)
    try:
        got: int | str = grid.mask_from_hex(text, "occupancy.bits")
    except ValueError as err:
        got = str(err)
    assert got == expected


def test_mask_from_hex_refuses_bits_past_the_grid() -> None:
    grid = Grid.centred((1, 1, 1))  # 27 bits: bits 27..31 of the last byte are past it
    text = "00" * 3 + "f8"
    with pytest.raises(ValueError, match="bits set past the last box 26"):
        grid.mask_from_hex(text, "occupancy.bits")
    with pytest.raises(ValueError, match="bits set past the last box 26"):
        grid.words_from_hex(text, "occupancy.bits")


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(GRIDS), st.lists(st.lists(st.integers(-7, 7), min_size=3, max_size=3),
                                        max_size=30))
def test_mask_from_box_list_is_words_from_box_list(grid: Grid,
                                                   boxes: list[list[int]]) -> None:
    try:
        expected: int | str = grid.mask_from_words(grid.words_from_box_list(boxes, "o.boxes"))
    except ValueError as err:
        expected = str(err)
    try:
        got: int | str = grid.mask_from_box_list(boxes, "o.boxes")
    except ValueError as err:
        got = str(err)
    assert got == expected


def outcome(f: object, *args: object) -> object:
    try:
        return f(*args)  # type: ignore[operator]
    except ValueError as err:
        return f"ValueError: {err}"


@pytest.mark.parametrize("boxes", [[[0, 0]], [[0, 0, 0, 0]], [[0.5, 0, 0]], [[99, 0, 0]],
                                   [[1, 2, 3], [4, 4, 5]], [[-4, -4, -4], [4, 4, 4]]])
def test_mask_from_box_list_fails_as_words_from_box_list(boxes: list[list[float]]) -> None:
    """Odd boxes: the numpy path's answer (an error, or a bitset of what numpy casts)."""
    grid = GRIDS[0]
    old = outcome(lambda b: grid.mask_from_words(grid.words_from_box_list(b, "o.boxes")), boxes)
    assert outcome(grid.mask_from_box_list, boxes, "o.boxes") == old


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(GRIDS), st.data(), st.booleans())
def test_check_mask_answers_as_check_move(grid: Grid, data: st.DataObject,
                                          self_collides: bool) -> None:
    """A stored edge cloud (its bitset's boxes, sorted) against random occupancies."""
    cloud = data.draw(bitsets(grid))
    occ = data.draw(st.one_of(bitsets(grid), st.just(0),
                              st.just(cloud), st.builds(lambda m: m & cloud, bitsets(grid))))
    words = grid.words_from_mask(cloud)
    boxes = sorted_boxes(grid.boxes_from_words(words))
    old = check_move(boxes, words, self_collides, grid.words_from_mask(occ), grid)
    free, hits = check_mask(cloud, self_collides, occ, grid)
    assert free == old.free
    assert hits == old.colliding_boxes.tolist()


@pytest.fixture(scope="module")
def sup(db_path: Path) -> Iterator[Supervisor]:
    s = Supervisor.open(ServerSettings(db=db_path))
    try:
        yield s
    finally:
        s.close()


def test_edge_table_is_edge_between(sup: Supervisor) -> None:
    data = sup.connection(Connection.SRS)
    rm = data.roadmap
    assert len(data.edge_of) > 0
    for (i, j), e in data.edge_of.items():
        assert rm.edge_between(i, j) == e
    for i in range(rm.n_milestones):  # every pair: None where there is no edge
        for j in range(rm.n_milestones):
            assert data.edge_of.get((i, j)) == rm.edge_between(i, j)


def old_edge_move(sup: Supervisor, q_from: np.ndarray,
                  q_to: np.ndarray) -> tuple[int | None, int | None, int | None]:
    """Supervisor.edge_move before issue 12 (numpy)."""
    i = sup.milestone_row(Connection.SRS, q_from)
    j = sup.milestone_row(Connection.SRS, q_to) if i is not None else None
    if i is None or j is None:
        return None, i, j
    rm = sup.connection(Connection.SRS).roadmap
    e = rm.edge_between(i, j)
    if e is None:
        return None, i, j
    step = wrap_angle(rm.q_rad[j] - rm.q_rad[i])
    if np.abs((q_to - q_from) - step).max() > MATCH_TOLERANCE:
        return None, i, j
    return e, i, j


def test_edge_move_answers_as_before(sup: Supervisor) -> None:
    rm = sup.connection(Connection.SRS).roadmap
    rng = np.random.default_rng(3)
    found = 0
    for e in rng.integers(rm.n_edges, size=300).tolist():
        a = rm.q_rad[rm.src[e]] + 2 * np.pi * rng.integers(-1, 2, size=6)
        step = wrap_angle(rm.q_rad[rm.dst[e]] - rm.q_rad[rm.src[e]])
        # the edge's move, a turn around the circle, off by about the tolerance, a non-edge
        for b in (a + step, a + step + 2 * np.pi, a + step + MATCH_TOLERANCE * 0.999,
                  a + step + MATCH_TOLERANCE * 1.001, a + step * 0.5,
                  rm.q_rad[rng.integers(rm.n_milestones)]):
            new = sup.edge_move(Connection.SRS, a, b)
            assert new == old_edge_move(sup, a, b)
            found += new[0] is not None
    assert found >= 300


@pytest.fixture(scope="module")
def tc(db_path: Path) -> Iterator[TestClient]:
    with TestClient(create_app(ServerSettings(db=db_path))) as c:
        yield c


def test_hex_and_box_bodies_answer_the_same_bytes(tc: TestClient, sup: Supervisor) -> None:
    """Hex occupancies (decoded once per string, then from the memo) and the same boxes."""
    rm = sup.connection(Connection.SRS).roadmap
    grid = sup.grid
    rng = np.random.default_rng(5)
    collided = 0
    for _ in range(3):  # the second and third passes hit the hex memo
        rng = np.random.default_rng(5)
        for e in rng.integers(rm.n_edges, size=40).tolist():
            a = model.move_from_rad(rm.q_rad[rm.src[e]])
            b = a + model.move_from_rad(wrap_angle(rm.q_rad[rm.dst[e]] - rm.q_rad[rm.src[e]]))
            occ = rng.integers(-2, 3, size=(int(rng.integers(0, 40)), 3)).tolist()
            words = grid.words_from_box_list(occ)
            body = {"from": a.tolist(), "to": b.tolist()}
            r_boxes = tc.post("/v1/check", json={**body, "occupancy": {"boxes": occ}})
            r_hex = tc.post("/v1/check", json={
                **body, "occupancy": {"bits": grid.hex_from_words(words).upper()}})
            assert r_boxes.status_code == r_hex.status_code == 200
            assert r_boxes.content == r_hex.content
            seg = r_boxes.json()["segments"][0]
            assert seg["source"] == "database"
            expected = occupancy_mask(Occupancy(boxes=occ, bits=None), grid)
            assert seg["colliding_boxes"] == sorted(
                grid.box_list_from_mask(expected & grid.mask_from_words(rm.words[e])))
            collided += bool(seg["colliding_boxes"])
    assert collided > 0


def test_a_bad_hex_body_is_refused_every_time(tc: TestClient, sup: Supervisor) -> None:
    body = {"from": [0] * 6, "to": [0] * 6,
            "occupancy": {"bits": "zz" * (sup.grid.n_hex // 2)}}
    for _ in range(2):  # an error is not memoised
        r = tc.post("/v1/check", json=body)
        assert r.status_code == 422
        assert "occupancy.bits: expected only hex digits" in r.text


@pytest.fixture(scope="module")
def full_roadmap(tmp_path_factory: pytest.TempPathFactory) -> Roadmap:
    """A full SRS roadmap (every milestone an edge source): the session's shared full SRS
    database, built by the real builder on a clean clone (``full_srs_db``)."""
    from db.store import open_store

    with open_store(full_srs_db(tmp_path_factory)) as store:
        return store.roadmap("SRS")


@settings(max_examples=150, deadline=None)
@given(st.data())
def test_valid_milestones_is_the_and_over_every_milestone(full_roadmap: Roadmap,
                                                          data: st.DataObject) -> None:
    """The table by bit against the AND of every milestone's element words (the formula
    before issue 12), for sparse, dense, empty and full occupancies and bits past the grid."""
    rm = full_roadmap
    grid = rm.grid
    n_bits = data.draw(st.sampled_from([grid.n_bits, grid.n_words * 64]))
    occ_mask = data.draw(st.one_of(
        st.integers(0, (1 << n_bits) - 1),
        st.sets(st.integers(0, grid.n_bits - 1), max_size=60).map(
            lambda s: sum(1 << b for b in s)),
        st.just(0), st.just((1 << grid.n_bits) - 1)))
    occ = grid.words_from_mask(occ_mask)
    old = ~((rm.element_words & occ[None, :]) != 0).any(axis=1)
    new = planner.valid_milestones(rm, occ)
    assert new.dtype == np.bool_ and new.shape == (rm.n_milestones,)
    assert np.array_equal(new, old)
    for m in range(0, rm.n_milestones, 97):
        assert planner.milestone_valid(rm, m, occ) == bool(new[m])


def test_memoised_moves_answer_as_fresh_ones(tc: TestClient, sup: Supervisor) -> None:
    """A single move's joints come from an LRU: the same bytes as with an empty LRU, for
    edges and computed moves, ints or floats, in both units; a path of 3 is not memoised."""
    from server.routes.check import _move_joints

    rm = sup.connection(Connection.SRS).roadmap
    e = 0
    a = model.move_from_rad(rm.q_rad[rm.src[e]])
    b = a + model.move_from_rad(wrap_angle(rm.q_rad[rm.dst[e]] - rm.q_rad[rm.src[e]]))
    occ = {"boxes": [[1, 0, 0], [0, 1, 1]]}
    bodies = [{"from": a.tolist(), "to": b.tolist(), "occupancy": occ},
              {"from": [int(v) for v in a], "to": b.tolist(), "occupancy": occ},
              {"from": [0.0] * 6, "to": [0.0, 0.0, 0.25, 0.0, 0.0, 0.0], "occupancy": occ},
              {"from": [-0.0] * 6, "to": [0.0, 0.0, 0.25, 0.0, 0.0, 0.0], "occupancy": occ},
              {"from": [0.0] * 6, "to": [0.0, 0.0, 0.4, 0.0, 0.0, 0.0], "units": "rad",
               "occupancy": occ},
              {"path": [[0.0] * 6, [0.0, 0.0, 0.25, 0.0, 0.0, 0.0], [0.0] * 6],
               "occupancy": occ}]
    fresh = []
    for body in bodies:
        _move_joints.cache_clear()
        r = tc.post("/v1/check", json=body)
        assert r.status_code == 200, r.text
        fresh.append(r.content)
    for _ in range(2):
        assert [tc.post("/v1/check", json=body).content for body in bodies] == fresh
    assert _move_joints.cache_info().hits > 0
    q, _ = _move_joints(((0.0,) * 6, (0.0,) * 6, "move"), "to")
    assert not q.flags.writeable


def old_verify_path(roadmap: Roadmap, edge_ids: np.ndarray, occ: np.ndarray,
                    path: np.ndarray | None) -> bool:
    """planner.verify_path before issue 12 (numpy chain checks)."""
    e = np.asarray(edge_ids, dtype=np.int64).reshape(-1)
    if len(e) and (e.min() < 0 or e.max() >= roadmap.n_edges):
        return False
    if len(e) > 1 and not np.array_equal(roadmap.dst[e[:-1]], roadmap.src[e[1:]]):
        return False
    if path is not None:
        p = np.asarray(path, dtype=np.int64).reshape(-1)
        if len(p) != len(e) + 1 or len(p) == 0:
            return False
        if p.min() < 0 or p.max() >= roadmap.n_milestones:
            return False
        if len(e) and not (np.array_equal(roadmap.src[e], p[:-1])
                           and np.array_equal(roadmap.dst[e], p[1:])):
            return False
        if bool((roadmap.element_words[p] & occ[None, :]).any()):
            return False
    if roadmap.self_collides is not None and roadmap.self_collides[e].any():
        return False
    return not bool((roadmap.words[e] & occ).any())


@settings(max_examples=300, deadline=None)
@given(st.data())
def test_verify_path_answers_as_before(full_roadmap: Roadmap, data: st.DataObject) -> None:
    """Chained walks over the roadmap (then broken: an edge swapped, a row changed, out of
    range, lengths off, no path rows) against random occupancies."""
    rm = full_roadmap
    offsets, out = rm.out_offsets, rm.out_edges
    row = data.draw(st.integers(0, rm.n_milestones - 1))
    rows, edges = [row], []
    for _ in range(data.draw(st.integers(0, 6))):
        lo, hi = int(offsets[row]), int(offsets[row + 1])
        if lo == hi:
            break
        e = int(out[data.draw(st.integers(lo, hi - 1))])
        edges.append(e)
        row = int(rm.dst[e])
        rows.append(row)
    n = rm.n_edges
    edit = data.draw(st.sampled_from(["none", "edge", "row", "edge_out", "row_out", "short",
                                      "no_path", "empty"]))
    if edit == "edge" and edges:
        edges[data.draw(st.integers(0, len(edges) - 1))] = data.draw(st.integers(0, n - 1))
    elif edit == "row":
        rows[data.draw(st.integers(0, len(rows) - 1))] = data.draw(
            st.integers(0, rm.n_milestones - 1))
    elif edit == "edge_out" and edges:
        edges[-1] = data.draw(st.sampled_from([-1, n]))
    elif edit == "row_out":
        rows[0] = data.draw(st.sampled_from([-1, rm.n_milestones]))
    elif edit == "short":
        rows = rows[:-1]
    elif edit == "empty":
        rows, edges = [], []
    path = None if edit == "no_path" else np.array(rows, dtype=np.int64)
    e_arr = np.array(edges, dtype=np.int64)
    grid = rm.grid
    occ = grid.words_from_mask(data.draw(st.one_of(
        st.just(0), st.sets(st.integers(0, grid.n_bits - 1), max_size=30).map(
            lambda s: sum(1 << b for b in s)))))
    assert planner.verify_path(rm, e_arr, occ, path) == old_verify_path(rm, e_arr, occ, path)
