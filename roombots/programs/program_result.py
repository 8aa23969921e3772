"""What a program run gives (:mod:`roombots.programs.runner`): the root that holds the
metamodule, the records of its moves, approaches, locks and plates, the issues, the
:class:`ProgramResult` itself, and its one JSON view (:func:`program_result_to_dict`: the
CLI's ``--json`` and ``POST /v1/programs``). Values only: no interpreter here."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from roombots import model
from roombots.clouds.api import Cloud
from roombots.model.constants import Connection, FloatArray, IntArray
from roombots.programs.docking import ApproachMethod, ApproachStatus


class Root(enum.StrEnum):
    """The connector that holds the metamodule."""

    C0X = "C0X"
    """Module 0's C0X: the forward chain."""
    C3X = "C3X"
    """Module 1's C3X: the backward chain."""

    @property
    def backward(self) -> bool:
        return self is Root.C3X


@dataclass(frozen=True)
class LockEvent:
    """A ``lock`` / ``unlock`` at ``time_s``; ``root``: the root after it."""

    line: int
    time_s: float
    module: int
    connector: str
    locked: bool
    root: Root


@dataclass(frozen=True)
class MoveRecord:
    """One move (a leg of an instruction's motion).

    Attributes:
        line: the instruction's line; ``instruction``: its text.
        phase: ``direct``, ``approach``, ``vc``, ``line``, ``aligned`` or ``goal``.
        q_from, q_to: joint vectors (rad, forward joint order), shape (6,).
        t_start, duration_s: when it starts and how long it lasts (s).
        root: the root during the move; ``root2world`` (4, 4) its frame in the world.
        cloud: the boxes it sweeps, metamodule and held plate (root frame), or ``None``.
        free: whether the cloud misses the occupancy and the lying plates (``None`` when
            there was nothing to check or the root frame is off the grid).
        colliding_boxes: the cloud's boxes that are occupied, shape (M, 3), root frame.
        plate: index of the plate held during the move, or ``None``.
        plate_boxes: the boxes the held plate sweeps on its own, shape (P, 3), root frame
            (only with ``ProgramSettings.plate_boxes``; the cloud always includes them).
    """

    line: int
    instruction: str
    phase: str
    q_from: FloatArray
    q_to: FloatArray
    t_start: float
    duration_s: float
    root: Root
    root2world: FloatArray
    cloud: Cloud | None
    free: bool | None
    colliding_boxes: IntArray
    plate: int | None = None
    plate_boxes: IntArray = field(default_factory=lambda: np.zeros((0, 3), dtype=np.int64))


@dataclass(frozen=True)
class ApproachRecord:
    """The approach of one ``VC`` / ``Line`` / ``Aligned`` / ``Plate`` instruction.

    ``docking_angle`` (rad) of the executed motion, ``direct_docking_angle`` of the direct
    move when a rule computed it; ``used``: the method executed.
    """

    line: int
    instruction: str
    method: ApproachMethod
    used: ApproachMethod
    status: ApproachStatus
    docking_angle: float | None
    direct_docking_angle: float | None
    message: str = ""


@dataclass(frozen=True)
class PlateEvent:
    """A plate placed, grabbed or released at ``time_s``; its pose then (world frame)."""

    line: int
    time_s: float
    plate: int
    action: str
    plate2world: FloatArray
    connector: int | None = None


@dataclass(frozen=True)
class PlateState:
    """A plate at the end of the program: world pose, holding connector (or ``None``)."""

    index: int
    line: int
    plate2world: FloatArray
    held_by: int | None


@dataclass(frozen=True)
class ProgramIssue:
    """Something that went wrong at a line: ``kind`` names it, ``message`` explains it.

    Kinds: ``ik_unreachable``, ``ik_not_converged`` (a reach or its approach; the
    instruction is skipped), ``approach_fallback`` (a VC or line approach went direct),
    ``chain_mismatch``, ``self_collision``, ``collision``, ``no_plate``, ``plate_held``,
    ``not_holding``, ``unsupported`` (the metamodule held by nothing), ``off_grid``,
    ``too_long``.
    """

    line: int
    kind: str
    message: str


@dataclass(frozen=True)
class ProgramResult:
    """Outcome of :func:`run_program`.

    Attributes:
        connection: the connection type.
        times: sample times (s), shape (T,), every ``dt``.
        q: joint vectors (rad, forward joint order), shape (T, 6).
        roots: the root at each sample, shape (T,) of 0 (C0X) / 1 (C3X).
        locks, moves, approaches, plate_events, plates, issues: see their classes.
        final_root, final_root2world: the root at the end and its frame (4, 4).
        elapsed_s: wall time of the run (s).
    """

    connection: Connection
    times: FloatArray
    q: FloatArray
    roots: IntArray
    locks: tuple[LockEvent, ...]
    moves: tuple[MoveRecord, ...]
    approaches: tuple[ApproachRecord, ...]
    plate_events: tuple[PlateEvent, ...]
    plates: tuple[PlateState, ...]
    issues: tuple[ProgramIssue, ...]
    final_root: Root
    final_root2world: FloatArray
    elapsed_s: float

    @property
    def duration_s(self) -> float:
        """Simulated duration (s)."""
        return float(self.times[-1]) if len(self.times) else 0.0

    @property
    def ok(self) -> bool:
        """No issue and every checked move free."""
        return not self.issues and all(m.free is not False for m in self.moves)

    @property
    def free(self) -> bool | None:
        """Whether every checked move is free (``None`` if none was checked)."""
        checked = [m.free for m in self.moves if m.free is not None]
        return all(checked) if checked else None


def _rounded(a: npt.ArrayLike, digits: int = 9) -> list[object]:
    """Nested lists of floats rounded to ``digits`` (rounding noise and -0.0 removed)."""
    out: list[object] = (np.round(np.asarray(a, dtype=np.float64), digits) + 0.0).tolist()
    return out


def _joints_out(q_rad: FloatArray, units: str) -> list[object]:
    """Joint vector(s) (6,) or (K, 6) in ``units`` as lists, noise below 1e-12 removed."""
    q = model.move_from_rad(q_rad) if units == "move" else np.asarray(q_rad, dtype=np.float64)
    return _rounded(q, 12)


def _float_or_none(v: float | None) -> float | None:
    return None if v is None else float(v)


def program_result_to_dict(result: ProgramResult, units: str = "move") -> dict[str, object]:
    """The one JSON view of a program result (``roombots program --json`` prints it,
    ``POST /v1/programs`` returns it); joint vectors in ``units`` (``move`` or ``rad``).

    Fields are documented in ``docs/instructions.md`` ("Result") and ``docs/api.md``.
    """
    if units not in ("move", "rad"):
        raise ValueError(f"units: expected 'move' or 'rad', got {units!r}")
    moves = []
    for m in result.moves:
        cloud = m.cloud
        sc = None if cloud is None else cloud.self_collision
        moves.append({
            "line": m.line, "instruction": m.instruction, "phase": m.phase,
            "from": _joints_out(m.q_from, units), "to": _joints_out(m.q_to, units),
            "t_start": float(m.t_start), "duration_s": float(m.duration_s),
            "root": m.root.value, "root2world": _rounded(m.root2world),
            "cloud": None if cloud is None else cloud.boxes.tolist(),
            "self_collision": False if sc is None else {
                "submodules": list(sc.submodules), "time_s": float(sc.time_s)},
            "free": m.free, "colliding_boxes": np.asarray(m.colliding_boxes).tolist(),
            "plate": m.plate, "plate_boxes": np.asarray(m.plate_boxes).tolist(),
        })
    return {
        "connection": result.connection.value,
        "units": units,
        "duration_s": float(result.duration_s),
        "free": result.free,
        "ok": bool(result.ok),
        "trajectory": {"times": _rounded(result.times, 6),
                       "q": _joints_out(result.q, units) if len(result.q) else [],
                       "roots": np.asarray(result.roots).tolist()},
        "locks": [{"line": e.line, "time_s": float(e.time_s), "module": e.module,
                   "connector": e.connector, "locked": e.locked, "root": e.root.value}
                  for e in result.locks],
        "moves": moves,
        "approaches": [{"line": a.line, "instruction": a.instruction,
                        "method": a.method.value, "used": a.used.value,
                        "status": a.status.value,
                        "docking_angle": _float_or_none(a.docking_angle),
                        "direct_docking_angle": _float_or_none(a.direct_docking_angle),
                        "message": a.message}
                       for a in result.approaches],
        "plate_events": [{"line": e.line, "time_s": float(e.time_s), "plate": e.plate,
                          "action": e.action, "plate2world": _rounded(e.plate2world),
                          "connector": e.connector} for e in result.plate_events],
        "plates": [{"index": p.index, "line": p.line, "plate2world": _rounded(p.plate2world),
                    "held_by": p.held_by} for p in result.plates],
        "issues": [{"line": i.line, "kind": i.kind, "message": i.message}
                   for i in result.issues],
        "final_root": result.final_root.value,
        "final_root2world": _rounded(result.final_root2world),
        "elapsed_ms": float(result.elapsed_s) * 1e3,
    }
