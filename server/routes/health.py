"""``GET /healthz`` (no token needed) and ``GET /metrics`` (Prometheus text)."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from server.schemas import ERROR_RESPONSES, HealthOut

router = APIRouter(tags=["health"], responses=ERROR_RESPONSES)


@router.get("/healthz", response_model=HealthOut)
async def healthz(request: Request) -> HealthOut:
    """``ok`` once the database is open and the roadmaps are loaded; 503 otherwise."""
    if getattr(request.app.state, "supervisor", None) is None:
        from server.errors import ServiceUnavailable

        raise ServiceUnavailable("database: not open yet")
    return HealthOut(status="ok")


@router.get("/metrics", response_class=Response,
            responses={200: {"content": {"text/plain": {}}}})
async def metrics(request: Request) -> Response:
    """Request counts and latencies by route (Prometheus text format)."""
    registry = request.app.state.metrics.registry
    return Response(generate_latest(registry), media_type=CONTENT_TYPE_LATEST)
