"""``roombots serve``: the supervisor's HTTP API (uvicorn) and, beside it, the viewer.

Start-up: the database is opened (and checked) before uvicorn starts, so a missing, corrupt
or stale database is one line saying why and what to run, and a non-zero exit. On a first
start (no database, one worker) the default database is built in the background with the
default connection type first (:class:`FirstStart`): the API answers as soon as that type is
built, the other types' routes answer 503 until the whole database is written, then the
supervisor switches to it."""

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
    p.add_argument("--world", default=None, metavar="PATH",
                   help="the world database (rooms, robots, reservations; writable; default "
                   "ROOMBOTS_WORLD_DB or world.sqlite beside the database)")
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
    p.add_argument("--build-workers", type=int, default=None, metavar="N",
                   help="first start: processes building the database (default: one per CPU)")
    p.set_defaults(handler=run_serve)


class BuildCancelled(Exception):
    """Raised in the build's progress callback to stop a first-start build (resumable)."""


class FirstStart:
    """The first start's build of the default database at ``path`` in a background thread:
    the ``first`` connection type's tasks first (its database alone is written beside
    ``path`` as soon as they are done: :attr:`stage`), then the rest; ``path`` itself is
    written atomically once complete, with the same content as ``roombots build-db``.
    Progress goes to stderr as lines."""

    def __init__(self, path: Path, first: str, workers: int | None = None) -> None:
        self.path = path
        self.first = first
        self.workers = workers
        self.stage: Path | None = None
        self.error: BaseException | None = None
        self.finished = threading.Event()
        self.stage_ready = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="first-start-build",
                                        daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        from cli.db_cmds import ProgressLines
        from db.build import build_database

        lines = ProgressLines(sys.stderr, label="roombots serve: building the database")

        def progress(done: int, total: int) -> None:
            if self._stop.is_set():
                raise BuildCancelled
            lines(done, total)

        def on_first(stage: Path) -> None:
            self.stage = stage
            self.stage_ready.set()

        try:
            build_database(self.path, workers=self.workers, progress=progress,
                           first=self.first, on_first=on_first)
        except BaseException as exc:  # reported by the serve command
            self.error = exc
        finally:
            self.finished.set()
            self.stage_ready.set()

    def stop(self, timeout_s: float = 60.0) -> None:
        """Stop the build at its next finished task (the partial file stays: the next start
        resumes it)."""
        self._stop.set()
        self._thread.join(timeout_s)


class BuildFailed(Exception):
    """A first-start build that failed before anything could be served."""


def _first_supervisor(build: FirstStart, settings: Any) -> Any:
    """The supervisor of a first start: on the first connection type's database (the others
    answer 503 until the build is done), or on the whole one if the build is done already."""
    from db.errors import DatabaseError
    from roombots.model.constants import Connection
    from server.state import Supervisor

    build.stage_ready.wait()
    if build.stage is not None and not build.finished.is_set():
        others = tuple(c for c in Connection if c.value != build.first)
        try:
            return Supervisor.open(settings, path=build.stage, building=others)
        except DatabaseError:
            if not build.finished.is_set():
                raise
    build.finished.wait()  # done meanwhile (its first-stage file is gone) or failed
    if build.error is not None:
        raise BuildFailed(f"building {build.path} failed: {build.error}") from None
    return Supervisor.open(settings)


def ensure_database(path: Path) -> None:
    """Build the default database at ``path`` if it is missing, with the same command as
    CI and the Dockerfile (``roombots build-db``), progress bar (or lines) included."""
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

    from db.errors import DatabaseError
    from server.app import create_app, replace_supervisor
    from server.settings import ServerSettings
    from server.state import Supervisor

    db = Path(args.db)
    first_start = not args.no_build and not db.is_file()
    if first_start and args.workers > 1:
        ensure_database(db)  # worker processes each open the whole database
        first_start = False
    overrides = {"db": str(db), "host": args.host, "port": args.port,
                 "viewer_port": args.viewer_port, "workers": args.workers}
    if getattr(args, "world", None):
        overrides["world_db"] = str(Path(args.world).resolve())
    for key, value in overrides.items():  # so that worker processes see the same settings
        os.environ[f"ROOMBOTS_{key.upper()}"] = str(value)
    settings = ServerSettings()
    shown = "127.0.0.1" if settings.host in ("0.0.0.0", "::") else settings.host
    api_url = f"http://{shown}:{settings.port}"
    if settings.workers > 1:
        try:  # the workers open it again; a bad database is one line here, not a traceback
            from db.store import open_store

            open_store(db).close()
        except DatabaseError as exc:
            print(f"roombots serve: {exc}", file=sys.stderr)
            return 2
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
    build: FirstStart | None = None
    try:
        if first_start:
            from roombots.model.constants import DEFAULT_CONNECTION

            print(f"roombots serve: no database at {db}; building it ({DEFAULT_CONNECTION.value} "
                  f"first: the API answers once it is built, the other connection types "
                  f"follow)", file=sys.stderr)
            build = FirstStart(db, DEFAULT_CONNECTION.value, args.build_workers)
            build.start()
            sup = _first_supervisor(build, settings)
        else:
            sup = Supervisor.open(settings)
    except (DatabaseError, BuildFailed) as exc:
        print(f"roombots serve: {exc}", file=sys.stderr)
        if build is not None:
            build.stop()
        return 2
    app = create_app(settings, supervisor=sup, close_supervisor=True)
    if build is not None:
        first_build = build

        def watch() -> None:
            """Once the build is done: serve the whole database (or say why not)."""
            first_build.finished.wait()
            err = first_build.error
            if isinstance(err, BuildCancelled):
                return
            if err is not None:
                sup.building = ()
                print(f"roombots serve: building the database failed: {err}; serving "
                      f"{[c.value for c in sup.available]} only; rerun "
                      f"`roombots build-db --out {db}`", file=sys.stderr)
                return
            if app.state.supervisor is sup and sup.building:
                try:
                    replace_supervisor(app, Supervisor.open(settings))
                except DatabaseError as exc:
                    print(f"roombots serve: {exc}", file=sys.stderr)
                    return
                print(f"roombots serve: database complete ({db}); serving every connection "
                      f"type", file=sys.stderr)

        threading.Thread(target=watch, name="first-start-watch", daemon=True).start()
    from server.fasthttp import LeanHttpProtocol  # hot requests answered in the parser

    config = uvicorn.Config(app, host=settings.host, port=settings.port,
                            log_level="info", access_log=args.access_log,
                            http=LeanHttpProtocol)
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
        if build is not None and not build.finished.is_set():
            build.stop()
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
