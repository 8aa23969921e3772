"""``POST /v1/programs``: run an instruction program (the report's language) given as text.

The text is parsed by :func:`roombots.programs.instructions.parse_program` and run by
:func:`roombots.programs.runner.run_program`: the timed joint trajectory, lock events, each
move's cloud and whether it is free in the optional occupancy (boxes of the program frame:
the root frame at the start), plates, approaches, issues; the answer is
:func:`roombots.programs.runner.program_result_to_dict` (the object ``roombots program
--json`` prints). Every bound (the number of lines, each number, each ``step`` against
``max_program_seconds``, each move against the motion law) is checked before the work it
bounds; a bad line is a 422 ``text: line N: ...`` saying what was expected.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from fastapi import APIRouter

from roombots.programs.instructions import ProgramError, parse_program
from roombots.programs.runner import ProgramSettings, program_result_to_dict, run_program
from server.deps import SupervisorDep
from server.schemas import ERROR_RESPONSES, ProgramIn, ProgramOut
from server.units import rad_from_units

router = APIRouter(prefix="/v1", tags=["programs"], responses=ERROR_RESPONSES)


@router.post("/programs", response_model=ProgramOut)
def programs(body: ProgramIn, sup: SupervisorDep) -> dict[str, Any]:
    """Timed joint trajectory, lock events and each move's cloud (free or not in the
    optional occupancy); a bad line is a 422 ``text: line N: ...``."""
    limits = sup.settings
    n_lines = body.text.count("\n") + 1
    if n_lines > limits.max_program_lines:
        raise ValueError(f"text: expected at most {limits.max_program_lines} lines, "
                         f"got {n_lines}")
    try:
        program = parse_program(body.text)
    except ProgramError as exc:
        raise ValueError(f"text: {exc}") from None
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
                               max_duration_s=limits.max_program_seconds,
                               cloud=sup.cloud_settings)
    try:
        res = run_program(program, body.connection, settings, occupancy, q_start)
    except ProgramError as exc:
        raise ValueError(f"text: {exc}") from None
    return program_result_to_dict(res, body.units)
