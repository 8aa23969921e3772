"""The lift language: what a supervisor writes to script a cooperative lift by a pair.

One instruction per line, ``#`` starts a comment, keywords are case-insensitive:

- ``lift H``: raise the plate by ``H`` metres (negative lowers it);
- ``carry DX DY``: move it horizontally by (DX, DY) metres (room axes);
- ``turn A``: turn it by ``A`` degrees about the vertical through its centre (right hand, +z);
- ``put``: lower it back onto the floor it was lifted from (the height it lay at).

The pair grips the plate before the first instruction (approach, lock) and releases it after
the last (unlock, depart). Every number must be finite and at most :data:`MAX_LIFT_ARGUMENT`
in magnitude; at most :data:`MAX_LIFT_LINES` instructions. A bad line is a
:class:`~roombots.programs.instructions.ProgramError` (a ``ValueError``) saying ``line N: ...``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from roombots.model.constants import FloatArray
from roombots.programs.instructions import ProgramError
from roombots.room.lift_plate import PlateSegment, turn_about_z

MAX_LIFT_ARGUMENT: float = 10.0
"""Largest magnitude of a lift, carry (m) or turn (here in units of 360°: 3600°) argument."""
MAX_LIFT_LINES: int = 256
"""Largest number of instructions of a lift program."""
_ARITY = {"lift": 1, "carry": 2, "turn": 1, "put": 0}


@dataclass(frozen=True)
class LiftInstruction:
    """One instruction with its line number and arguments (metres, degrees for ``turn``)."""

    line: int
    op: str
    args: tuple[float, ...]

    def text(self) -> str:
        return " ".join([self.op, *(f"{a:g}" for a in self.args)])


def parse_lift_program(text: str) -> tuple[LiftInstruction, ...]:
    """The instructions of ``text``; ``ProgramError`` naming the line for a bad one."""
    out: list[LiftInstruction] = []
    for number, raw in enumerate(text.splitlines(), start=1):
        body = raw.split("#", 1)[0].strip()
        if not body:
            continue
        words = body.split()
        op = words[0].lower()
        if op not in _ARITY:
            raise ProgramError(number, f"expected one of {sorted(_ARITY)}, got {words[0]!r}")
        n = _ARITY[op]
        if len(words) - 1 != n:
            raise ProgramError(number, f"{op} expects {n} number{'s' if n != 1 else ''}, got "
                                       f"{len(words) - 1}")
        vals = []
        for w in words[1:]:
            try:
                v = float(w)
            except ValueError:
                raise ProgramError(number, f"{op}: expected a number, got {w!r}") from None
            limit = MAX_LIFT_ARGUMENT * (360.0 if op == "turn" else 1.0)
            if not math.isfinite(v) or abs(v) > limit:
                raise ProgramError(number, f"{op}: expected a finite number of magnitude at "
                                           f"most {limit:g}, got {w}")
            vals.append(v)
        out.append(LiftInstruction(number, op, tuple(vals)))
        if len(out) > MAX_LIFT_LINES:
            raise ProgramError(number, f"expected at most {MAX_LIFT_LINES} instructions")
    if not out:
        raise ProgramError(1, "expected at least one instruction (lift, carry, turn, put)")
    return tuple(out)


def program_segments(program: tuple[LiftInstruction, ...], rest: FloatArray
                     ) -> list[tuple[int, PlateSegment]]:
    """The plate's legs (with their line numbers) from the lying pose ``rest`` (4, 4);
    legs of zero length are left out."""
    pose = rest.copy()
    out: list[tuple[int, PlateSegment]] = []
    for ins in program:
        nxt = pose.copy()
        if ins.op == "lift":
            nxt[2, 3] += ins.args[0]
        elif ins.op == "carry":
            nxt[:2, 3] += np.asarray(ins.args)
        elif ins.op == "turn":
            nxt = turn_about_z(pose, math.radians(ins.args[0]))
        else:  # put
            nxt[2, 3] = rest[2, 3]
        seg = PlateSegment(f"{ins.op} (line {ins.line})", pose, nxt)
        if seg.extent(0.3) > 1e-12:
            out.append((ins.line, seg))
        pose = nxt
    return out


def task_program(lift: float, carry: tuple[float, float] | None = None,
                 turn: float | None = None) -> str:
    """The program text of the HTTP target ``{lift, carry?, turn?}`` (turn in rad)."""
    lines = [f"lift {lift:g}"]
    if carry is not None and any(abs(c) > 0 for c in carry):
        lines.append(f"carry {carry[0]:g} {carry[1]:g}")
    if turn is not None and abs(turn) > 0:
        lines.append(f"turn {math.degrees(turn):.12g}")
    lines.append("put")
    return "\n".join(lines) + "\n"
