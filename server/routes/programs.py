"""``POST /v1/programs``: run an instruction program (the report's language) as text."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from server.deps import SupervisorDep
from server.errors import ServiceUnavailable
from server.schemas import ProgramIn

router = APIRouter(prefix="/v1", tags=["programs"])


@router.post("/programs")
def programs(body: ProgramIn, sup: SupervisorDep) -> dict[str, Any]:
    """Timed joint trajectory, lock events and each move's cloud (free or not in the
    optional occupancy); a bad line is a 422 with its line number."""
    import importlib

    try:
        prog = importlib.import_module("roombots.program")
    except ImportError as exc:
        raise ServiceUnavailable(f"programs: not available yet ({exc})") from None
    raise ServiceUnavailable(f"programs: not wired yet ({prog.__name__})")
