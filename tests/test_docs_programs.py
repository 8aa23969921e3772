"""Every program block of docs/instructions.md runs through the core runner and does what its
text says (the HTTP side: tests/server/test_programs_api.py runs one through the service)."""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from roombots import model
from roombots.model.constants import BOX
from roombots.model.kinematics import forward_kinematics
from roombots.programs.instructions import parse_program
from roombots.programs.runner import ProgramResult, Root, run_program

DOC = Path(__file__).parents[1] / "docs" / "instructions.md"
FLOOR = np.array([[i, j, -1] for i in range(-6, 7) for j in range(-6, 7)])
RZ180 = np.diag([-1.0, -1.0, 1.0])


def program_blocks() -> list[str]:
    """The ```text blocks of docs/instructions.md, in order."""
    return re.findall(r"^```text\n(.*?)^```", DOC.read_text(), re.S | re.M)


def _walk(r: ProgramResult) -> None:
    # Line 3: the U shape, the end connector on the floor under box (1, 0, 0), facing down.
    first = [m for m in r.moves if m.line == 3][-1]
    fk = forward_kinematics(first.q_to, "SRS")
    np.testing.assert_allclose(fk.end_position_root[0], [BOX, 0, -BOX / 2], atol=1e-9)
    np.testing.assert_allclose(fk.end_normal_root[0], [0, 0, -1], atol=1e-9)
    # Line 5 swaps to C3X, line 10 back: two boxes along +x, turned by π about z, standing up.
    assert [(e.line, e.root) for e in r.locks] == [
        (4, Root.C0X), (5, Root.C3X), (9, Root.C3X), (10, Root.C0X)]
    assert r.final_root is Root.C0X
    np.testing.assert_allclose(r.final_root2world[:3, :3], RZ180, atol=1e-12)
    np.testing.assert_allclose(r.final_root2world[:3, 3], [2 * BOX, 0, 0], atol=1e-12)
    np.testing.assert_array_equal(r.q[-1], np.zeros(6))


def _plate(r: ProgramResult) -> None:
    (plate,) = r.plates
    assert plate.held_by == model.END_CONNECTOR_INDEX
    assert [e.action for e in r.plate_events] == ["place", "grab"]
    assert r.moves[-1].plate == 0 and r.moves[-1].line == 5
    np.testing.assert_array_equal(r.q[-1], np.zeros(6))
    np.testing.assert_allclose(plate.plate2world[:3, 3], [0, 0, 3.5 * BOX], atol=1e-6)
    np.testing.assert_allclose(plate.plate2world[:3, 0], [0, 0, -1], atol=1e-6)


EXPECTED: dict[str, tuple[Callable[[ProgramResult], None], bool]] = {
    "# Walk like an inchworm": (_walk, True),
    "# Pick a plate up beside the module": (_plate, False),
}
"""First words of each block -> what its text says of the end state, and whether the text
says it runs clean against the floor as well."""


def expectation(block: str) -> Callable[[ProgramResult], None]:
    for start, (check, _) in EXPECTED.items():
        if block.startswith(start):
            return check
    raise AssertionError(f"a program block of docs/instructions.md without a test: "
                         f"{block.splitlines()[0]!r}")


def test_every_block_has_its_expectation() -> None:
    blocks = program_blocks()
    assert len(blocks) == len(EXPECTED)
    assert sorted(expectation(b).__name__ for b in blocks) == sorted(
        c.__name__ for c, _ in EXPECTED.values())


@pytest.mark.parametrize("block", program_blocks(), ids=lambda b: b.splitlines()[0][2:30])
def test_doc_program_does_what_its_text_says(block: str) -> None:
    r = run_program(parse_program(block), "SRS")
    assert r.ok and not r.issues, [(i.line, i.kind, i.message) for i in r.issues]
    assert all(m.cloud is not None and m.cloud.self_collision is None for m in r.moves)
    expectation(block)(r)
    with_floor = next(f for s, (_, f) in EXPECTED.items() if block.startswith(s))
    if with_floor:
        on_floor = run_program(parse_program(block), "SRS", occupancy=FLOOR)
        assert on_floor.ok and on_floor.free, [(i.line, i.kind) for i in on_floor.issues]
