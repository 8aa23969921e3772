"""``POST /v1/programs``: run an instruction program (the report's language) given as text.

The text is parsed by :func:`roombots.programs.instructions.parse_program` (a bad line is a 422 with
its line number and what was expected) and run by :func:`roombots.programs.runner.run_program`:
the timed joint trajectory, lock events, each move's cloud and whether it is free in the
optional occupancy (boxes of the program frame: the root frame at the start), plates,
approaches, issues.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from fastapi import APIRouter

from roombots.programs.instructions import ProgramError, parse_program
from roombots.programs.runner import ProgramSettings, run_program
from server.deps import SupervisorDep
from server.schemas import ERROR_RESPONSES, ProgramIn
from server.units import rad_from_units, units_from_rad

router = APIRouter(prefix="/v1", tags=["programs"], responses=ERROR_RESPONSES)


def _r(a: Any, digits: int = 9) -> Any:
    return (np.round(np.asarray(a, dtype=np.float64), digits) + 0.0).tolist()


def result_object(res: Any, units: str) -> dict[str, Any]:
    """A :class:`roombots.programs.runner.ProgramResult` as the JSON object of docs/api.md."""
    moves = []
    for m in res.moves:
        cloud = m.cloud
        moves.append({
            "line": m.line, "instruction": m.instruction, "phase": m.phase,
            "from": units_from_rad(m.q_from, units), "to": units_from_rad(m.q_to, units),
            "t_start": float(m.t_start), "duration_s": float(m.duration_s),
            "root": m.root.value, "root2world": _r(m.root2world),
            "cloud": None if cloud is None else cloud.boxes.tolist(),
            "self_collision": False if cloud is None or cloud.self_collision is None else {
                "submodules": list(cloud.self_collision.submodules),
                "time_s": float(cloud.self_collision.time_s)},
            "free": m.free, "colliding_boxes": np.asarray(m.colliding_boxes).tolist(),
            "plate": m.plate, "plate_boxes": np.asarray(m.plate_boxes).tolist(),
        })
    return {
        "connection": res.connection.value,
        "units": units,
        "duration_s": float(res.duration_s),
        "free": res.free,
        "ok": bool(res.ok),
        "trajectory": {"times": _r(res.times, 6), "q": units_from_rad(res.q, units)
                       if len(res.q) else [], "roots": np.asarray(res.roots).tolist()},
        "locks": [{"line": e.line, "time_s": float(e.time_s), "module": e.module,
                   "connector": e.connector, "locked": e.locked, "root": e.root.value}
                  for e in res.locks],
        "moves": moves,
        "approaches": [{"line": a.line, "instruction": a.instruction,
                        "method": str(a.method), "used": str(a.used), "status": str(a.status),
                        "docking_angle": a.docking_angle,
                        "direct_docking_angle": a.direct_docking_angle, "message": a.message}
                       for a in res.approaches],
        "plate_events": [{"line": p.line, "time_s": float(p.time_s), "plate": p.plate,
                          "action": p.action, "plate2world": _r(p.plate2world),
                          "connector": p.connector} for p in res.plate_events],
        "plates": [{"index": p.index, "line": p.line, "plate2world": _r(p.plate2world),
                    "held_by": p.held_by} for p in res.plates],
        "issues": [{"line": i.line, "kind": i.kind, "message": i.message} for i in res.issues],
        "final_root": res.final_root.value,
        "final_root2world": _r(res.final_root2world),
        "elapsed_ms": float(res.elapsed_s) * 1e3,
    }


@router.post("/programs")
def programs(body: ProgramIn, sup: SupervisorDep) -> dict[str, Any]:
    """Timed joint trajectory, lock events and each move's cloud (free or not in the
    optional occupancy); a bad line is a 422 with its line number."""
    limits = sup.settings
    n_lines = body.text.count("\n") + 1
    if n_lines > limits.max_program_lines:
        raise ValueError(f"text: expected at most {limits.max_program_lines} lines, "
                         f"got {n_lines}")
    try:
        program = parse_program(body.text)
    except ProgramError as exc:
        line = getattr(exc, "line", None)
        msg = str(exc)
        raise ValueError(msg if line is None or f"line {line}" in msg
                         else f"text: line {line}: {msg}") from None
    occupancy = None
    if body.occupancy is not None:
        if body.occupancy.bits is not None:
            words = sup.grid.words_from_hex(body.occupancy.bits.strip().lower(),
                                            "occupancy.bits")
            occupancy = sup.grid.boxes_from_words(words)
        else:
            occupancy = np.asarray(body.occupancy.boxes or [], dtype=np.int64).reshape(-1, 3)
    q_start = None if body.q_start is None else rad_from_units(body.q_start, body.units,
                                                                "q_start")
    settings = ProgramSettings(max_instructions=limits.max_program_lines,
                               max_duration_s=limits.max_program_seconds)
    res = run_program(program, body.connection, settings, occupancy, q_start)
    return result_object(res, body.units)
