"""Viewer subcommand: ``roombots view --server URL [--port P]``."""

from __future__ import annotations

import argparse
import os
import threading


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``view``."""
    p = sub.add_parser(
        "view", help="start the browser viewer alone against a running supervisor",
        description="Start the viser viewer against a running supervisor and print its address; "
        "Ctrl-C stops it.",
    )
    p.add_argument("--server", default="http://127.0.0.1:8000",
                   help="base URL of the supervisor's HTTP API (default %(default)s)")
    p.add_argument("--port", type=int, default=8080, help="viewer port (default %(default)s)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address the viewer binds (default %(default)s)")
    p.add_argument("--token", default=os.environ.get("ROOMBOTS_TOKEN"),
                   help="bearer token of the supervisor (default $ROOMBOTS_TOKEN)")
    p.set_defaults(handler=run_view)


def run_view(args: argparse.Namespace, stop: threading.Event | None = None) -> int:
    """``roombots view``: runs until Ctrl-C (or until ``stop`` is set)."""
    from viewer.app import start_viewer

    if not 0 < args.port < 65536:
        raise ValueError(f"--port: expected 1..65535, got {args.port}")
    handle = start_viewer(args.server, port=args.port, host=args.host, token=args.token)
    print(f"viewer: {handle.url}  (supervisor {args.server}; Ctrl-C stops)", flush=True)
    waiter = stop or threading.Event()
    try:
        while not waiter.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        handle.stop()
    return 0
