"""The FastAPI application of the supervisor: ``create_app(settings) -> FastAPI``.

The lifespan opens the database read-only through ``db.store.open_store`` (which checks the
schema version, the model hash and the file's integrity) and loads the roadmaps; a problem
there stops the start-up with the store's message. ``roombots serve`` opens the supervisor
before uvicorn instead (a bad database is then one line, not a traceback) and passes it in;
on a first start it serves the first connection type built and swaps in the full database
with :func:`replace_supervisor` when the rest is built. Run it with
``uvicorn --factory server.app:app_from_env`` or ``roombots serve``.

``/docs`` (Swagger UI) and ``/redoc`` load their scripts and styles from this server
(``fastapi-offline`` ships them), not from a CDN: they work without internet.
"""

from __future__ import annotations

import gc
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi_offline import FastAPIOffline

from server.errors import install_error_handlers
from server.hotpath import HotPathMiddleware
from server.middleware import GuardMiddleware, Metrics, MetricsMiddleware
from server.routes import ROUTERS
from server.settings import ServerSettings
from server.state import Supervisor

API_VERSION = "1"


DOCS_STATIC_URL = "/static-offline-docs"
"""Where the Swagger UI and ReDoc assets are served from (local files, no CDN)."""


def create_app(settings: ServerSettings | None = None,
               supervisor: Supervisor | None = None, *,
               close_supervisor: bool = False) -> FastAPI:
    """The supervisor app. With ``supervisor`` given it serves that (already open) state
    (and closes the current one at shutdown if ``close_supervisor``), otherwise the lifespan
    opens ``settings.db``."""
    s = settings if settings is not None else ServerSettings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        owned = supervisor is None or close_supervisor
        app.state.supervisor = Supervisor.open(s) if supervisor is None else supervisor
        # What start-up allocated lives as long as the process: keep it out of the cyclic
        # garbage collector's full passes (shorter pauses under load).
        gc.collect()
        gc.freeze()
        try:
            yield
        finally:
            gc.unfreeze()
            if owned:
                app.state.supervisor.close()
            app.state.supervisor = None

    app = FastAPIOffline(
        static_url=DOCS_STATIC_URL,
        title="Roombots supervisor",
        version=API_VERSION,
        description="Collision clouds, collision checks and milestone path planning for "
        "Roombots metamodules (see docs/api.md).",
        lifespan=lifespan,
        max_body_size=s.max_body_bytes,
    )
    app.state.settings = s
    app.state.supervisor = None
    metrics = Metrics()
    app.state.metrics = metrics
    install_error_handlers(app)
    for router in ROUTERS:
        app.include_router(router)
    app.add_middleware(GuardMiddleware, token=s.token)
    app.add_middleware(MetricsMiddleware, metrics=metrics)
    app.add_middleware(HotPathMiddleware)  # outermost: hot routes skip FastAPI's machinery
    return app


def replace_supervisor(app: FastAPI, supervisor: Supervisor) -> None:
    """Serve ``supervisor`` from now on (one reference swap: a request sees the old state
    or the new one, never a mix). The old one is not closed: requests in flight may still
    use it; it goes when they are done."""
    app.state.supervisor = supervisor
    gc.collect()
    gc.freeze()


def app_from_env() -> FastAPI:
    """App factory for uvicorn (``--factory``): settings from the ``ROOMBOTS_*`` environment."""
    return create_app(ServerSettings())
