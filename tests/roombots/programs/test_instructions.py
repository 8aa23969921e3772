"""The instruction parser: good programs, and each kind of bad line with its line number."""

from __future__ import annotations

import pytest

from roombots.programs.instructions import (
    Approach,
    Grab,
    Lock,
    Move,
    PlacePlate,
    ProgramError,
    Reach,
    Step,
    format_program,
    parse_program,
)

GOOD = """\
# a U shape docking on the floor, then walking
step 10
move 0 0 1 1 0 0      # U shape
lock 1 C3X
unlock 0 c0x
movebw 0 0 0 0 0 0

reachVC 1 0 0 0 0 -1 0
MoveBwVC 0 1 0 0 0 0.5
reachbwLine 0 0 1 0 0 1 2
plate 2 0 0
plate 1.5 -1 0 1
movePlate 0 0 1 1 0 0
grab
release
"""


def test_good_program_parses_with_line_numbers() -> None:
    prog = parse_program(GOOD)
    kinds = [type(i) for i in prog.instructions]
    assert kinds == [Step, Move, Lock, Lock, Move, Reach, Move, Reach, PlacePlate, PlacePlate,
                     Move, Grab, Grab]
    step, move, lock, unlock, movebw, reach, movebwvc, reachline = prog.instructions[:8]
    assert step == Step(2, 10)
    assert move == Move(3, (0, 0, 1, 1, 0, 0))
    assert lock == Lock(4, 1, "C3X", True) and lock.index == 17
    assert unlock == Lock(5, 0, "C0X", False) and unlock.index == 0
    assert movebw == Move(6, (0,) * 6, backward=True)
    assert reach == Reach(8, (1, 0, 0, 0, 0, -1, 0), approach=Approach.VC)
    assert movebwvc == Move(9, (0, 1, 0, 0, 0, 0.5), True, Approach.VC)
    assert reachline == Reach(10, (0, 0, 1, 0, 0, 1, 2), True, Approach.LINE)
    assert prog.instructions[8] == PlacePlate(11, (2, 0, 0), 0.0)
    assert prog.instructions[9] == PlacePlate(12, (1.5, -1, 0), 1.0)
    assert prog.instructions[10].approach is Approach.PLATE  # type: ignore[union-attr]
    assert prog.instructions[11] == Grab(14, True)
    assert prog.instructions[12] == Grab(15, False)
    assert prog.source_line(3) == "move 0 0 1 1 0 0"


def test_format_round_trip() -> None:
    prog = parse_program(GOOD)
    again = parse_program(format_program(prog.instructions))
    assert [type(i) for i in again.instructions] == [type(i) for i in prog.instructions]
    strip = [{k: v for k, v in vars(i).items() if k != "line"} for i in prog.instructions]
    strip2 = [{k: v for k, v in vars(i).items() if k != "line"} for i in again.instructions]
    assert strip == strip2


def test_empty_and_comments_only() -> None:
    assert len(parse_program("")) == 0
    assert len(parse_program("# nothing\n\n   \n# more")) == 0


@pytest.mark.parametrize(
    ("line_text", "fragment"),
    [
        ("move 0 0 1 1 0", "move expects 6 numbers, got 5"),
        ("move 0 0 1 1 0 0 0", "move expects 6 numbers, got 7"),
        ("move 0 0 x 1 0 0", "argument 2: expected a number, got 'x'"),
        ("move 0 0 nan 1 0 0", "expected a finite number"),
        ("reach 1 0 0 0 0 -1", "reach expects 7 numbers, got 6"),
        ("reachVC 1 0 0 0 0 0 0", "expects a non-zero side"),
        ("step", "step expects 1 number, got 0"),
        ("step 1.5", "whole number of time steps"),
        ("step -2", "whole number of time steps"),
        ("lock 2 C3X", "expects module 0 or 1, got '2'"),
        ("lock 1 C1X", "expects a connector among C0X"),
        ("unlock 1", "expects a module (0 or 1) and a connector, got 1 arguments"),
        ("jump 1 2 3", "expected an instruction"),
        ("moveXY 0 0 0 0 0 0", "expected an instruction"),
        ("plate 1 2", "plate expects 3 or 4 numbers, got 2"),
        ("grab 1", "grab expects no arguments, got 1"),
    ],
)
def test_bad_line_reports_its_number(line_text: str, fragment: str) -> None:
    text = "# header\nstep 1\n" + line_text + "\nstep 2\n"
    with pytest.raises(ProgramError) as info:
        parse_program(text)
    assert info.value.line == 3
    assert str(info.value).startswith("line 3: ")
    assert fragment in str(info.value)
    assert isinstance(info.value, ValueError)


def test_first_bad_line_wins() -> None:
    with pytest.raises(ProgramError) as info:
        parse_program("move 0 0 0 0 0 0\n\n\nmove 1\nmove 2\n")
    assert info.value.line == 4
    assert str(info.value) == "line 4: move expects 6 numbers, got 1"
