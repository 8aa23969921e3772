"""FastAPI dependencies (``Annotated`` aliases) shared by the route modules."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request

from server.errors import ServiceUnavailable
from server.settings import ServerSettings
from server.state import Supervisor


async def get_supervisor(request: Request) -> Supervisor:
    """The app's :class:`Supervisor` (opened by the lifespan). ``async`` so that FastAPI
    calls it inline instead of in its thread pool (a thread hop per request)."""
    sup = getattr(request.app.state, "supervisor", None)
    if sup is None:
        raise ServiceUnavailable("database: the supervisor is not ready (no database open)")
    return sup  # type: ignore[no-any-return]


async def get_settings(request: Request) -> ServerSettings:
    """The app's settings."""
    return request.app.state.settings  # type: ignore[no-any-return]


SupervisorDep = Annotated[Supervisor, Depends(get_supervisor)]
SettingsDep = Annotated[ServerSettings, Depends(get_settings)]
