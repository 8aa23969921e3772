"""One router per resource; :data:`ROUTERS` is what ``create_app`` mounts."""

from __future__ import annotations

from fastapi import APIRouter

from server.routes.check import router as check_router
from server.routes.cloud import router as cloud_router
from server.routes.events import router as events_router
from server.routes.health import router as health_router
from server.routes.info import router as info_router
from server.routes.kinematics import router as kinematics_router
from server.routes.lifts import router as lifts_router
from server.routes.milestones import router as milestones_router
from server.routes.path import router as path_router
from server.routes.programs import router as programs_router
from server.routes.relay import router as relay_router
from server.routes.rooms import router as rooms_router
from server.routes.walk import router as walk_router

ROUTERS: list[APIRouter] = [
    check_router, path_router, health_router, info_router, milestones_router, cloud_router,
    kinematics_router, programs_router, lifts_router, rooms_router, events_router, walk_router,
    relay_router,
]
"""What ``create_app`` mounts. The hot routes come first: the router tries the routes in
this order, so /v1/check and /v1/path match without testing the others."""
