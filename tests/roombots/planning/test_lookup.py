"""MilestoneIndex: ids are not rows; lookups by joint vector (modulo 2π), id and name."""

from __future__ import annotations

import numpy as np
import pytest

from roombots import model
from roombots.model.shapes import shape_table
from roombots.planning.lookup import MilestoneIndex, angle_key, joint_pattern


@pytest.fixture(scope="module")
def table():  # type: ignore[no-untyped-def]
    return shape_table("SRS")


def test_ids_offset_and_subset_are_not_rows(table) -> None:  # type: ignore[no-untyped-def]
    rows = np.arange(len(table))[::7]  # a subset of the milestones
    ids = rows + 1000
    idx = MilestoneIndex.build(table.q_rad[rows], ids,
                               [table.names[r] for r in rows], [table.kinds[r] for r in rows])
    for r in (0, 5, len(rows) - 1):
        assert idx.id_of(idx.row_of_id(int(ids[r]))) == ids[r]  # type: ignore[arg-type]
        assert idx.row_of_id(int(ids[r])) == r
        assert idx.row_of_q(table.q_rad[rows[r]] + 2 * np.pi) == r
        assert idx.resolve(int(ids[r]), "start") == r
        assert idx.resolve(idx.names[r], "start") == r
    assert idx.row_of_id(0) is None  # a row number is not an id here
    with pytest.raises(ValueError, match="start: the milestone id 3 is not a milestone"):
        idx.resolve(3, "start")
    assert idx.ids_of([0, 1]) == [1000, 1007]


def test_unique_names_and_shared_shapes(table) -> None:  # type: ignore[no-untyped-def]
    idx = MilestoneIndex.build(table.q_rad, None, table.names, table.kinds)
    assert len(set(idx.names)) == len(idx) == 1296
    assert len(set(idx.shapes)) == 63
    r = idx.row_of_q(model.rad_from_move(np.array([0, 0, 1, 1, 0, 0.0])))
    assert r is not None and idx.names[r] == "U/0,0,1,1,0,0"
    assert idx.row_of_name("U/0,0,1,1,0,0") == r
    with pytest.raises(ValueError, match=r"goal: shape .* is the shape of [0-9]+ milestones"):
        idx.row_of_name(idx.shapes[0], "goal")
    assert idx.row_of_name("nothing") is None
    # a shape family name that one milestone has names it
    one = MilestoneIndex.build(table.q_rad[:2], None, ["A", "B"], ["I", "I"])
    assert one.row_of_name("B") == 1


def test_key_edges_fall_back_to_the_exact_match(table) -> None:  # type: ignore[no-untyped-def]
    idx = MilestoneIndex.build(table.q_rad)
    q = table.q_rad[9].copy()
    for d in (4.9e-7, -4.9e-7):
        assert idx.row_of_q(q + d) == 9
    assert idx.row_of_q(q + 1e-3) is None
    assert angle_key(q) == angle_key(q + 2 * np.pi)
    assert joint_pattern(q) == ",".join(
        f"{v:g}" for v in np.round(model.move_from_rad(q), 6) + 0.0)
    with pytest.raises(ValueError, match="ids: expected distinct"):
        MilestoneIndex.build(table.q_rad[:2], [4, 4])
