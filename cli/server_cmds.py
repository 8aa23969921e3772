"""``roombots serve``: the supervisor's HTTP API (uvicorn) and, beside it, the viewer."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``serve``."""
    from server.settings import ServerSettings

    d = ServerSettings()
    p = sub.add_parser("serve", help="serve the HTTP API (and the viewer beside it)",
                       description="Serve the supervisor's HTTP API with uvicorn; on first "
                       "start with no database, build the default one first. Settings not "
                       "given here come from ROOMBOTS_* environment variables.")
    p.add_argument("--db", default=str(d.db), help="database file (default %(default)s)")
    p.add_argument("--host", default=d.host, help="address to bind (default %(default)s)")
    p.add_argument("--port", type=int, default=d.port, help="API port (default %(default)s)")
    p.add_argument("--viewer-port", type=int, default=d.viewer_port,
                   help="viewer port (default %(default)s)")
    p.add_argument("--no-viewer", action="store_true", help="do not start the viewer")
    p.add_argument("--workers", type=int, default=d.workers,
                   help="uvicorn worker processes (default %(default)s)")
    p.add_argument("--access-log", action="store_true",
                   help="log every request (off by default: /metrics counts them)")
    p.add_argument("--no-build", action="store_true",
                   help="fail instead of building a missing database")
    p.set_defaults(handler=run_serve)


def ensure_database(path: Path) -> None:
    """Build the default database at ``path`` if it is missing, with the same command as
    CI and the Dockerfile (``roombots build-db``), progress bar included."""
    if path.is_file():
        return
    print(f"roombots serve: no database at {path}; building it (roombots build-db)",
          file=sys.stderr)
    from cli import build_parser

    args = build_parser().parse_args(["build-db", "--out", str(path)])
    code = int(args.handler(args))
    if code != 0:
        raise ValueError(f"db: building {path} failed (exit code {code})")


def run_serve(args: argparse.Namespace) -> int:
    """``roombots serve``."""
    import uvicorn

    from server.app import create_app
    from server.settings import ServerSettings

    db = Path(args.db)
    if not args.no_build:
        ensure_database(db)
    overrides = {"db": str(db), "host": args.host, "port": args.port,
                 "viewer_port": args.viewer_port, "workers": args.workers}
    for key, value in overrides.items():  # so that worker processes see the same settings
        os.environ[f"ROOMBOTS_{key.upper()}"] = str(value)
    settings = ServerSettings()
    shown = "127.0.0.1" if settings.host in ("0.0.0.0", "::") else settings.host
    api_url = f"http://{shown}:{settings.port}"
    if settings.workers > 1:
        if not args.no_viewer:
            threading.Thread(target=_viewer_when_up, args=(api_url, settings), daemon=True
                             ).start()
        from server.workers import WorkerPool, reuse_port_available

        if reuse_port_available():  # a socket per worker: the kernel shares the connections
            def announce() -> None:
                print(f"roombots serve: API at {api_url} (docs {api_url}/docs), "
                      f"{settings.workers} workers", file=sys.stderr)

            return WorkerPool(settings.host, settings.port, settings.workers,
                              access_log=args.access_log, on_ready=announce).run()
        uvicorn.run("server.app:app_from_env", factory=True, host=settings.host,
                    port=settings.port, workers=settings.workers, log_level="info",
                    access_log=args.access_log)
        return 0
    config = uvicorn.Config(create_app(settings), host=settings.host, port=settings.port,
                            log_level="info", access_log=args.access_log)
    server = uvicorn.Server(config)
    viewers: list[Any] = []

    def announce_and_start_viewer() -> None:
        """Once the API is up: print its address and start the viewer beside it."""
        while not server.started:
            if server.should_exit:
                return
            time.sleep(0.05)
        print(f"roombots serve: API at {api_url} (docs {api_url}/docs)", file=sys.stderr)
        if not args.no_viewer:
            viewers.append(_start_viewer(api_url, settings))

    threading.Thread(target=announce_and_start_viewer, name="announce", daemon=True).start()
    # uvicorn in the main thread: it handles SIGINT/SIGTERM, shuts down cleanly, then
    # re-raises the signal it caught. With Python's default SIGINT handler in place, asyncio
    # turns that into a KeyboardInterrupt inside the closing loop (a lifespan traceback in
    # the log, for a requested stop); with this handler the re-raised signal is just noted.
    stops: list[int] = []
    previous = {sig: signal.signal(sig, lambda signum, frame: stops.append(signum))
                for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        server.run()
    except KeyboardInterrupt:
        pass
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        for viewer in viewers:
            if viewer is not None:
                viewer.stop()
    return 0 if server.started else 1


def _start_viewer(api_url: str, settings: object) -> Any:
    """The viewer beside the API when the viewer package provides ``start_viewer``."""
    try:
        from viewer.app import start_viewer
    except ImportError:
        print("roombots serve: viewer not available (viewer/app.py missing)", file=sys.stderr)
        return None
    token = getattr(settings, "token", None)
    port = int(getattr(settings, "viewer_port", 8080))
    host = str(getattr(settings, "host", "127.0.0.1"))
    handle = start_viewer(api_url, port, host=host, token=token)
    print(f"roombots serve: viewer at {getattr(handle, 'url', f'http://{host}:{port}')}",
          file=sys.stderr)
    return handle


def _viewer_when_up(api_url: str, settings: object) -> None:
    import httpx

    for _ in range(600):
        try:
            if httpx.get(f"{api_url}/healthz", timeout=2).status_code == 200:
                break
        except httpx.HTTPError:
            pass
        time.sleep(0.5)
    _start_viewer(api_url, settings)
