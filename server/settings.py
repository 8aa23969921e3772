"""Settings of the supervisor service, read from the environment (prefix ``ROOMBOTS_``).

Example: ``ROOMBOTS_DB=/data/roombots.sqlite ROOMBOTS_TOKEN=secret roombots serve``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from db import DEFAULT_DB_PATH
from roombots.room.fleet_plans import DEFAULT_REQUEST_MS

DEFAULT_DB = DEFAULT_DB_PATH
"""The default database: ``db/roombots.sqlite`` in the installed package."""


class ServerSettings(BaseSettings):
    """Everything the service reads at start-up (defaults beside each field)."""

    model_config = SettingsConfigDict(env_prefix="ROOMBOTS_", frozen=True, extra="ignore")

    db: Path = Field(default=DEFAULT_DB, description="the cloud database (read-only)")
    host: str = Field(default="127.0.0.1", description="address the API binds")
    port: int = Field(default=8000, ge=0, le=65535, description="port of the API")
    viewer_port: int = Field(default=8080, ge=0, le=65535, description="port of the viewer")
    token: str | None = Field(
        default=None, description="bearer token; when set, every route but /healthz needs it"
    )
    max_body_bytes: int = Field(default=1_000_000, ge=1024, description="request body size limit")
    max_segments: int = Field(default=64, ge=1, description="most segments of a /v1/check")
    max_computed_segments: int = Field(
        default=8, ge=0, description="most segments per request not in the database"
    )
    max_joint_change_rad: float = Field(
        default=12.6, gt=0, description="a computed move may turn a joint by at most this (rad)"
    )
    max_path_steps: int = Field(
        default=256, ge=1, description="a planned path longer than this many steps is refused"
    )
    max_program_lines: int = Field(default=500, ge=1, description="most lines of one program")
    max_program_seconds: float = Field(
        default=600.0, gt=0, description="a program longer than this (simulated s) stops"
    )
    cloud_cache_size: int = Field(default=4096, ge=0, description="computed clouds kept in memory")
    workers: int = Field(default=1, ge=1, le=64, description="uvicorn worker processes")
    edge_check: Literal["mask", "lazy"] = Field(
        default="lazy", description="A*: test an edge's cloud when the search relaxes it (lazy; "
        "fewer clouds, docs/results/server.md) or mask every edge first (one vectorised AND)"
    )
    fallback_ms: float = Field(
        default=200.0, gt=0, le=600_000,
        description="time budget (ms) of the online fine-lattice fallback of one /v1/path")
    preload: bool = Field(default=True, description="load every connection's roadmap at start-up")
    world_db: Path | None = Field(
        default=None, description="the world database (rooms, robots, reservations; writable); "
        "default: world.sqlite beside the cloud database, or the user data directory")
    lease_s: float = Field(
        default=30.0, gt=0, le=86_400,
        description="a reservation's lease (s): without progress it expires, the robot is stale")
    room_walk_ms: float = Field(
        default=5_000.0, gt=0, le=600_000,
        description="time budget (ms) of one walk plan of POST /v1/rooms/{room}/robots/{id}/walk")
    fleet_request_ms: float = Field(
        default=DEFAULT_REQUEST_MS, ge=0, le=600_000,
        description="planning time (ms) one POST .../robots/{id}/walk may take: a walk that "
                    "needs more is planned over the robot's next requests (status 'planning', "
                    "ask again after retry_after_ms); 0: every request plans to the end "
                    "(room_walk_ms)")
