"""``roombots view``: starts the viewer against a supervisor URL, prints where, stops."""

from __future__ import annotations

import threading
import time

import httpx
import pytest

from cli import build_parser
from cli.viewer_cmds import run_view
from tests.viewer.conftest import free_port


def test_view_serves_the_page_and_stops(capsys: pytest.CaptureFixture[str]) -> None:
    port = free_port()
    args = build_parser().parse_args(
        ["view", "--server", f"http://127.0.0.1:{free_port()}", "--port", str(port)]
    )
    assert args.handler is run_view
    stop = threading.Event()
    result: list[int] = []
    thread = threading.Thread(target=lambda: result.append(run_view(args, stop)), daemon=True)
    thread.start()
    try:
        deadline = time.monotonic() + 30.0
        while True:
            try:
                page = httpx.get(f"http://127.0.0.1:{port}/", timeout=2.0)
                break
            except httpx.HTTPError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
        assert page.status_code == 200
        assert "<html" in page.text.lower()
    finally:
        stop.set()
        thread.join(timeout=15.0)
    assert result == [0]
    assert f"http://127.0.0.1:{port}" in capsys.readouterr().out


def test_view_refuses_a_bad_port() -> None:
    args = build_parser().parse_args(["view", "--port", "0"])
    with pytest.raises(ValueError, match="--port"):
        run_view(args, threading.Event())


def test_viewer_shows_that_the_supervisor_is_unreachable() -> None:
    from viewer.app import ViewerSettings, start_viewer

    dead = f"http://127.0.0.1:{free_port()}"
    handle = start_viewer(dead, port=free_port(),
                          settings=ViewerSettings(connect_retries=2, connect_interval_s=0.1))
    try:
        deadline = time.monotonic() + 20.0
        while handle.app.state.last_error is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert handle.app.state.last_error is not None
        assert "cannot reach the supervisor" in handle.app.state.last_error
        assert handle.app.state.last_error in handle.app.result_md.content
        assert not handle.app.state.connected
        handle.app._run(handle.app.find_path)  # no scene yet: the request fails, shown
        assert dead in (handle.app.state.last_error or "")
    finally:
        handle.stop()
