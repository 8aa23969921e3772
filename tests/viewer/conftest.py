"""Fixtures of the viewer tests: free ports, a viser server, a running supervisor, viewers
and a headless Chromium.

The supervisor runs in this process (uvicorn in a thread on a free 127.0.0.1 port) on the
default database when it opens, else on a small database built once per session into a
temporary directory (one connection type, the first milestone's edges within 8 cm of end
displacement: a few seconds). ``walk_supervisor`` serves the full SRS database of
``tests/roombots/room/test_walk.py`` (walks need every milestone's edges).

``viewer_factory(supervisor, **settings)`` starts viewers (stopped after the test);
``viewer`` is one on ``supervisor``. ``browser`` is a headless Chromium (Playwright) with
``open(handle)`` and ``screenshot(page, path)``; ``screenshot(url, path)`` does both for a
page that needs no clicks. Set ``ROOMBOTS_SCREENSHOT_DIR`` to keep every screenshot taken
(under the file name the test gives).
"""

from __future__ import annotations

import base64
import io
import os
import shutil
import socket
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
import viser

from viewer.app import ViewerHandle, ViewerSettings, start_viewer

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--no-first-run",
    "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
]
needs_chromium = pytest.mark.skipif(not Path(CHROMIUM).exists(),
                                    reason=f"Debian's chromium is not installed at {CHROMIUM}")


def wait_for(predicate: Callable[[], Any], timeout: float = 30.0,
             what: str = "the condition") -> None:
    """Poll ``predicate`` every 50 ms until it is true; fail after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def viser_server() -> Iterator[viser.ViserServer]:
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        yield server
    finally:
        server.stop()


@dataclass(frozen=True)
class RunningSupervisor:
    """A supervisor serving ``db`` at ``url``; ``start``/``goal`` (move units) are joined
    by a path in its roadmap."""

    url: str
    db: Path
    connection: str
    start: tuple[float, ...]
    goal: tuple[float, ...]


def _database(tmp: Path) -> Path:
    from db import DEFAULT_DB_PATH

    if DEFAULT_DB_PATH.exists():
        try:
            from db.store import open_store

            open_store(DEFAULT_DB_PATH).close()
            return DEFAULT_DB_PATH
        except Exception:  # stale or partial default database: build a small one
            pass
    from db.build import build_database
    from roombots.planning.milestones import NeighbourSettings

    out = tmp / "viewer-test.sqlite"
    build_database(out, connections=["SRS"], workers=1, limit=1, chunk_size=8,
                   neighbours=NeighbourSettings(max_end_displacement=0.08))
    return out


@contextmanager
def _serve(db: Path) -> Iterator[str]:
    """A supervisor on ``db`` in a thread of this process; yields its URL, stops it after."""
    pytest.importorskip("server.app", reason="the supervisor (server/app.py) is not there")
    import uvicorn

    from server.app import create_app
    from server.settings import ServerSettings

    port = free_port()
    app = create_app(ServerSettings(db=db, host="127.0.0.1", port=port))
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port,
                                           log_level="warning", lifespan="on"))
    thread = threading.Thread(target=server.run, name="test-supervisor", daemon=True)
    thread.start()
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60.0
    while not server.started:
        if time.monotonic() > deadline or not thread.is_alive():
            server.should_exit = True
            pytest.fail(f"the supervisor did not start on {url}")
        time.sleep(0.05)
    try:
        yield url
    finally:
        server.should_exit = True
        thread.join(timeout=10.0)


@pytest.fixture(scope="session")
def supervisor(tmp_path_factory: pytest.TempPathFactory) -> Iterator[RunningSupervisor]:
    db = _database(tmp_path_factory.mktemp("viewer-db"))
    with _serve(db) as url:
        yield _with_a_path(url, db)


@pytest.fixture(scope="session")
def walk_supervisor(tmp_path_factory: pytest.TempPathFactory) -> Iterator[RunningSupervisor]:
    """A supervisor on the full SRS database (built once per test process, shared with the
    walk tests of tests/roombots, tests/server and tests/cli)."""
    from tests.roombots.room.test_walk import full_srs_db

    db = full_srs_db(tmp_path_factory)
    with _serve(db) as url:
        yield _with_a_path(url, db)


@pytest.fixture
def viewer_factory() -> Iterator[Callable[..., ViewerHandle]]:
    """``make(supervisor, **settings)``: a viewer on that supervisor (its start and goal
    shapes the supervisor's pair unless ``settings`` say), connected; stopped after the
    test."""
    handles: list[ViewerHandle] = []

    def make(sup: RunningSupervisor, **settings: Any) -> ViewerHandle:
        options: dict[str, Any] = {"start_move": sup.start, "goal_move": sup.goal, **settings}
        handle = start_viewer(sup.url, port=free_port(), settings=ViewerSettings(**options))
        handles.append(handle)
        wait_for(lambda: handle.app.state.connected, 30.0, "the viewer to reach the supervisor")
        return handle

    try:
        yield make
    finally:
        for h in handles:
            h.stop()


@pytest.fixture
def viewer(supervisor: RunningSupervisor,
           viewer_factory: Callable[..., ViewerHandle]) -> ViewerHandle:
    """A viewer on ``supervisor``, connected."""
    return viewer_factory(supervisor)


class Browser:
    """A headless Chromium (Playwright, swiftshader WebGL) for viewer pages."""

    def __init__(self, browser: Any) -> None:
        self._browser = browser

    def open(self, handle: ViewerHandle | str, width: int = 1280, height: int = 800,
             ready_text: str | None = None) -> Any:
        """A page on a viewer (its handle: waits for the page's socket) or a URL; with
        ``ready_text`` waits until that text is in the page."""
        url = handle if isinstance(handle, str) else handle.url
        context = self._browser.new_context(viewport={"width": width, "height": height})
        page = context.new_page()
        page.goto(url)
        if ready_text is not None:
            page.get_by_text(ready_text).first.wait_for(timeout=60_000)
        if not isinstance(handle, str):
            wait_for(lambda: len(handle.server.get_clients()) >= 1, 30.0, "the page's socket")
        return page

    def screenshot(self, page: Any, path: Path | None = None, settle_ms: int = 1500) -> bytes:
        """The page as PNG bytes (notifications removed, ``settle_ms`` to render), written to
        ``path`` when given (and kept under ``ROOMBOTS_SCREENSHOT_DIR`` when set)."""
        page.evaluate("document.querySelectorAll('.mantine-Notification-root')"
                      ".forEach(e => e.remove())")
        page.wait_for_timeout(settle_ms)
        # straight from the DevTools protocol: under load Playwright's screenshot can wait
        # for web fonts longer than its timeout
        shot = page.context.new_cdp_session(page).send("Page.captureScreenshot",
                                                       {"format": "png"})
        png = base64.b64decode(shot["data"])
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(png)
            keep = os.environ.get("ROOMBOTS_SCREENSHOT_DIR")
            if keep:
                Path(keep).mkdir(parents=True, exist_ok=True)
                shutil.copyfile(path, Path(keep) / path.name)
        return png


@pytest.fixture
def browser() -> Iterator[Browser]:
    """A headless Chromium, closed after the test (skips without Chromium or Playwright)."""
    if not Path(CHROMIUM).exists():
        pytest.skip(f"Debian's chromium is not installed at {CHROMIUM}")
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            yield Browser(b)
        finally:
            b.close()


def screenshot(url: str, path: Path, width: int = 1280, height: int = 800,
               ready_text: str | None = None) -> bytes:
    """Open ``url`` in a fresh headless Chromium and write its screenshot to ``path``."""
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            br = Browser(b)
            return br.screenshot(br.open(url, width, height, ready_text), path)
        finally:
            b.close()


def rgb_of(png: bytes) -> np.ndarray:
    """The pixels (H, W, 3) uint8 of PNG bytes."""
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


def colour_fraction(rgb: np.ndarray, kind: str) -> float:
    """The fraction of pixels of a module's colour: ``blue`` (module 0) or ``orange``."""
    r, g, b = (rgb[..., i].astype(np.int32) for i in range(3))
    if kind == "blue":  # module 0
        mask = (b > 110) & (b > r + 50) & (b > g + 25)
    elif kind == "orange":  # module 1
        mask = (r > 140) & (r > g + 35) & (g > b + 15)
    else:
        raise ValueError(f"kind: expected 'blue' or 'orange', got {kind!r}")
    return float(mask.mean())


def _with_a_path(url: str, db: Path) -> RunningSupervisor:
    """The first milestone and the first other milestone a path reaches above the floor."""
    from viewer.client import GridInfo
    from viewer.obstacles import floor_boxes

    with httpx.Client(base_url=url, timeout=60.0) as c:
        info = c.get("/v1/info").json()
        grid = GridInfo(tuple(info["grid"]["lo"]), tuple(info["grid"]["shape"]))
        floor = floor_boxes(grid).tolist()
        connection = "SRS" if "SRS" in info["connections"] else info["connections"][0]
        ms = c.get("/v1/milestones", params={"connection": connection}).json()["milestones"]
        ids = {tuple(m["q_move"]): m["id"] for m in ms}
        pairs = []
        i_shape, u_shape = (0.0,) * 6, (0.0, 0.0, 1.0, 1.0, 0.0, 0.0)
        if i_shape in ids and u_shape in ids:  # the I shape to the U shape when the db has it
            pairs.append((i_shape, u_shape))
        pairs += [(tuple(ms[0]["q_move"]), tuple(m["q_move"])) for m in ms[1:40]]
        for start, goal in pairs:
            # a pair the roadmap itself joins (the viewer's own request, resolution auto,
            # then answers from the roadmap too, not from the time-bounded fine fallback)
            r = c.post("/v1/path", json={"connection": connection, "start": list(start),
                                         "goal": list(goal), "occupancy": {"boxes": floor},
                                         "resolution": "roadmap"})
            if r.status_code == 200 and r.json()["status"] == "found":
                return RunningSupervisor(url, db, connection, start, goal)
    raise AssertionError(f"no path above the floor from milestone {ms[0]['id']} to the first "
                         "40 milestones")
