"""The instruction language of the Roombots supervisor (report 2.1.3, 2.3, 2.5).

An instruction file is text, one instruction per line; ``#`` starts a comment,
blank lines are allowed, keywords are case-insensitive. The instructions
(full description and an example program in ``docs/instructions.md``):

- ``step n``: stay still for ``n`` basic time steps (16 ms each).
- ``lock m C`` / ``unlock m C``: (de)activate connector ``C`` (C0X ... C3Z) of module
  ``m`` (0 or 1); locking and unlocking the two end connectors swaps the root.
- ``move a0..a5``: go to a joint vector in move units (S joints in 2π/3, M joints in π/2).
- ``reach i j k sx sy sz r``: put the end connector (module 1's C3X) on a box side.
- ``movebw`` / ``reachbw``: the same with module 1's C3X as the fixed connector (the joint
  vector in reversed order; the target for module 0's C0X, in the frame rooted at C3X).
- suffix ``VC`` (``moveVC``, ``movebwVC``, ``reachVC``, ``reachbwVC``): the three-step
  virtual connector approach (report 2.3.3); suffix ``Line``: the straight-line approach
  along the goal normal; suffix ``Aligned``: the normal kept on the goal's over the last
  centimetre (:mod:`roombots.programs.docking`); suffix ``Plate`` (``movePlate``,
  ``reachPlate``, ...): the plate approach of report 2.5 (a virtual connector and a goal
  both offset by the plate thickness).
- ``plate x y z [roll]``: a plate lying on the floor under box (x, y, z) (its connector on
  top, at ``((x, y, z - 1/2)·BOX + thickness)``), roll in π/2 units about +z.
- ``grab`` / ``release``: lock the free end connector onto the plate connector in front of
  it / unlock it, leaving the plate where it is.

:func:`parse_program` turns the text into a :class:`Program` of frozen dataclasses
that carry their line numbers; a bad line raises :class:`ProgramError` (a
``ValueError``) whose ``.line`` is the line number and whose message says what
was expected, e.g. ``line 3: move expects 6 numbers, got 5``. Every number must be finite
and, but for ``step``, of magnitude at most :data:`MAX_ARGUMENT` (move units, boxes, π/2
units); ``step`` is bounded by the run's ``max_duration_s``
(:func:`roombots.programs.runner.run_program` checks it before any work).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from roombots import model

MAX_ARGUMENT: float = 1.0e4
"""Largest magnitude of a numeric argument other than ``step``'s (move units, boxes, π/2 units):
far beyond any reachable box or any move the servos end within the motion law's
``max_duration``, small enough that no computation on it overflows."""


class ProgramError(ValueError):
    """A line of an instruction file that cannot be parsed; ``.line`` is its number (1-based)."""

    def __init__(self, line: int, message: str) -> None:
        super().__init__(f"line {line}: {message}")
        self.line = line
        self.detail = message


class Approach(enum.StrEnum):
    """How a move or reach approaches its goal."""

    DIRECT = "direct"
    """Straight to the goal joint vector (``move``, ``reach``)."""
    VC = "vc"
    """Three steps through the virtual connector (report 2.3.3)."""
    LINE = "line"
    """Along a straight line on the goal normal for the last centimetres (improved)."""
    ALIGNED = "aligned"
    """The normal kept on the goal's for the last centimetre (improved, the best)."""
    PLATE = "plate"
    """Report 2.5: virtual connector and goal offset by the plate thickness."""


@dataclass(frozen=True)
class Step:
    """``step n``: stay still for ``n`` time steps."""

    line: int
    n: int


@dataclass(frozen=True)
class Lock:
    """``lock m C`` (``locked=True``) or ``unlock m C``."""

    line: int
    module: int
    connector: str
    locked: bool

    @property
    def index(self) -> int:
        """Connector index 0..19 (module*10 + position in ``CONNECTOR_NAMES``)."""
        return self.module * 10 + model.CONNECTOR_NAMES.index(self.connector)


@dataclass(frozen=True)
class Move:
    """``move`` / ``movebw`` (+ suffix): a joint vector in move units, shape (6,).

    ``backward``: the vector is in reversed joint order (module 1's S2 first), the
    chain rooted at module 1's C3X.
    """

    line: int
    q_move: tuple[float, ...]
    backward: bool = False
    approach: Approach = Approach.DIRECT


@dataclass(frozen=True)
class Reach:
    """``reach`` / ``reachbw`` (+ suffix): seven arguments ``i j k sx sy sz r``."""

    line: int
    args: tuple[float, ...]
    backward: bool = False
    approach: Approach = Approach.DIRECT


@dataclass(frozen=True)
class PlacePlate:
    """``plate x y z [roll]``: a plate lying on the floor under box (x, y, z)."""

    line: int
    box: tuple[float, float, float]
    roll: float = 0.0


@dataclass(frozen=True)
class Grab:
    """``grab`` (``hold=True``) or ``release``: the free end connector and a plate."""

    line: int
    hold: bool


Instruction = Step | Lock | Move | Reach | PlacePlate | Grab


@dataclass(frozen=True)
class Program:
    """A parsed instruction file."""

    instructions: tuple[Instruction, ...]
    text: str = ""

    def __len__(self) -> int:
        return len(self.instructions)

    def source_line(self, line: int) -> str:
        """The text of line ``line`` (1-based), without its comment."""
        lines = self.text.splitlines()
        if 1 <= line <= len(lines):
            return lines[line - 1].split("#", 1)[0].strip()
        return ""


_SUFFIXES = {"": Approach.DIRECT, "vc": Approach.VC, "line": Approach.LINE,
             "aligned": Approach.ALIGNED, "plate": Approach.PLATE}
_KEYWORDS = ("step", "lock", "unlock", "move", "reach", "movebw", "reachbw", "plate", "grab",
             "release")
_CONNECTORS_UPPER = {name.upper(): name for name in model.CONNECTOR_NAMES}


def _numbers(line: int, keyword: str, words: list[str], counts: tuple[int, ...],
             limit: float | None = MAX_ARGUMENT) -> list[float]:
    """The arguments as finite floats of magnitude at most ``limit`` (``None``: any finite);
    their count must be one of ``counts``."""
    if len(words) not in counts:
        expected = " or ".join(str(c) for c in counts)
        noun = "number" if counts == (1,) else "numbers"
        raise ProgramError(line, f"{keyword} expects {expected} {noun}, got {len(words)}")
    out: list[float] = []
    for pos, w in enumerate(words):
        try:
            value = float(w)
        except ValueError:
            raise ProgramError(
                line, f"{keyword} argument {pos}: expected a number, got {w!r}"
            ) from None
        if not math.isfinite(value):
            raise ProgramError(line, f"{keyword} argument {pos}: expected a finite number, "
                               f"got {w!r}")
        if limit is not None and abs(value) > limit:
            raise ProgramError(line, f"{keyword} argument {pos}: expected a number of "
                               f"magnitude at most {limit:g}, got {w!r}")
        out.append(value)
    return out


def _split_motion_keyword(word: str) -> tuple[str, bool, Approach] | None:
    """``movebwVC`` -> (``move``, True, VC); ``None`` if it is not a motion keyword."""
    low = word.lower()
    for base in ("move", "reach"):
        if not low.startswith(base):
            continue
        rest = low[len(base):]
        backward = rest.startswith("bw")
        if backward:
            rest = rest[2:]
        if rest in _SUFFIXES:
            return base, backward, _SUFFIXES[rest]
    return None


def parse_line(line: int, text: str) -> Instruction | None:
    """One instruction from one line (``None`` for a blank or comment line)."""
    words = text.split("#", 1)[0].split()
    if not words:
        return None
    keyword, args = words[0], words[1:]
    low = keyword.lower()
    if low == "step":
        (n,) = _numbers(line, "step", args, (1,), limit=None)  # bounded by the run
        if n < 0 or n != int(n):
            raise ProgramError(line, f"step expects a whole number of time steps >= 0, "
                               f"got {args[0]}")
        return Step(line, int(n))
    if low in ("lock", "unlock"):
        if len(args) != 2:
            raise ProgramError(line, f"{low} expects a module (0 or 1) and a connector, "
                               f"got {len(args)} arguments")
        if args[0] not in ("0", "1"):
            raise ProgramError(line, f"{low} expects module 0 or 1, got {args[0]!r}")
        name = _CONNECTORS_UPPER.get(args[1].upper())
        if name is None:
            raise ProgramError(line, f"{low} expects a connector among "
                               f"{' '.join(model.CONNECTOR_NAMES)}, got {args[1]!r}")
        return Lock(line, int(args[0]), name, low == "lock")
    if low == "plate":
        values = _numbers(line, "plate", args, (3, 4))
        roll = values[3] if len(values) == 4 else 0.0
        return PlacePlate(line, (values[0], values[1], values[2]), roll)
    if low in ("grab", "release"):
        if args:
            raise ProgramError(line, f"{low} expects no arguments, got {len(args)}")
        return Grab(line, low == "grab")
    motion = _split_motion_keyword(keyword)
    if motion is None:
        raise ProgramError(
            line, f"expected an instruction ({', '.join(_KEYWORDS)}, or move/reach/movebw/"
            f"reachbw with a VC, Line, Aligned or Plate suffix), got {keyword!r}"
        )
    base, backward, approach = motion
    name = keyword
    if base == "move":
        q = _numbers(line, name, args, (6,))
        return Move(line, tuple(q), backward, approach)
    values = _numbers(line, name, args, (7,))
    side = values[3:6]
    if math.sqrt(sum(v * v for v in side)) < 1e-9:
        raise ProgramError(line, f"{name} expects a non-zero side (arguments 3..5), got "
                           f"{' '.join(args[3:6])}")
    return Reach(line, tuple(values), backward, approach)


def parse_program(text: str) -> Program:
    """Parse an instruction file; a bad line raises :class:`ProgramError` with its line number."""
    if not isinstance(text, str):
        raise ValueError(f"text: expected a string, got {type(text).__name__}")
    out: list[Instruction] = []
    for number, raw in enumerate(text.splitlines(), start=1):
        ins = parse_line(number, raw)
        if ins is not None:
            out.append(ins)
    return Program(tuple(out), text)


def format_instruction(ins: Instruction) -> str:
    """The instruction as one line of the language (``parse_line`` reads it back)."""

    def num(v: float) -> str:
        return f"{v:g}" if v == round(v, 9) else repr(v)

    match ins:
        case Step(n=n):
            return f"step {n}"
        case Lock(module=m, connector=c, locked=locked):
            return f"{'lock' if locked else 'unlock'} {m} {c}"
        case PlacePlate(box=box, roll=roll):
            extra = f" {num(roll)}" if roll else ""
            return "plate " + " ".join(num(v) for v in box) + extra
        case Grab(hold=hold):
            return "grab" if hold else "release"
        case Move() | Reach():
            base = "move" if isinstance(ins, Move) else "reach"
            values = ins.q_move if isinstance(ins, Move) else ins.args
            suffix = {Approach.DIRECT: "", Approach.VC: "VC", Approach.LINE: "Line",
                      Approach.ALIGNED: "Aligned", Approach.PLATE: "Plate"}[ins.approach]
            return f"{base}{'bw' if ins.backward else ''}{suffix} " + " ".join(
                num(v) for v in values)
    raise ValueError(f"instruction: expected one of the instruction types, got {ins!r}")


def format_program(instructions: list[Instruction] | tuple[Instruction, ...]) -> str:
    """Program text of a list of instructions, one per line."""
    return "".join(format_instruction(i) + "\n" for i in instructions)


__all__ = [
    "MAX_ARGUMENT",
    "Approach",
    "Grab",
    "Instruction",
    "Lock",
    "Move",
    "PlacePlate",
    "Program",
    "ProgramError",
    "Reach",
    "Step",
    "format_instruction",
    "format_program",
    "parse_line",
    "parse_program",
]
