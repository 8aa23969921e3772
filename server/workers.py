"""Several uvicorn worker processes, each with its own listening socket (``SO_REUSEPORT``).

uvicorn's own ``--workers`` shares one listening socket between the processes, and whichever
process is awake accepts: with 32 keep-alive clients we measured 32/0, 27/5 and 16/16
splits between two workers in three runs, and a worker that holds every connection serves
alone (half the throughput, twice the latency). With a socket per worker in one
``SO_REUSEPORT`` group the kernel spreads new connections over the workers by a hash of the
connection, so the load is shared whatever the timing.

:class:`WorkerPool` starts the workers (``multiprocessing`` spawn: a fresh interpreter each),
restarts one that dies, and stops them all on SIGINT/SIGTERM. Where the platform has no
``SO_REUSEPORT`` (:func:`reuse_port_available`), ``roombots serve`` falls back to uvicorn's
``workers``.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
import socket
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import FrameType
from typing import Any


def reuse_port_available() -> bool:
    """Whether sockets can share a port with kernel load balancing (Linux >= 3.9)."""
    return sys.platform.startswith("linux") and hasattr(socket, "SO_REUSEPORT")


def reuse_port_socket(host: str, port: int, backlog: int = 2048,
                      listen: bool = True) -> socket.socket:
    """A TCP socket bound to (host, port) in the port's ``SO_REUSEPORT`` group, listening
    unless ``listen`` is false (bound only: it reserves nothing and receives nothing)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
        sock.bind((host, port))
        if listen:
            sock.listen(backlog)
    except OSError:
        sock.close()
        raise
    return sock


def _worker_main(host: str, port: int, access_log: bool) -> None:  # pragma: no cover
    """One worker (a spawned process): its own socket, the app from the environment."""
    import uvicorn

    sock = reuse_port_socket(host, port)
    from server.fasthttp import LeanHttpProtocol  # hot requests answered in the parser

    config = uvicorn.Config("server.app:app_from_env", factory=True, log_level="info",
                            access_log=access_log, http=LeanHttpProtocol)
    # uvicorn re-raises the stop signal after its clean shutdown: note it (a KeyboardInterrupt
    # in the closing loop would print a traceback for a requested stop)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: None)
    uvicorn.Server(config).run(sockets=[sock])


@dataclass(frozen=True)
class PoolSettings:
    """Defaults of :class:`WorkerPool`."""

    poll_s: float = 0.5
    """How often the supervisor looks at its workers."""
    stop_timeout_s: float = 20.0
    """Time a worker has to finish after SIGTERM before it is killed."""
    max_restarts_per_minute: int = 10
    """A worker dying more often than this stops the pool (a start-up error, not a crash)."""


class WorkerPool:
    """``n`` workers serving ``server.app:app_from_env`` on (host, port)."""

    def __init__(self, host: str, port: int, n: int, access_log: bool = False,
                 settings: PoolSettings = PoolSettings(),
                 on_ready: Callable[[], None] | None = None) -> None:
        """``on_ready`` is called once, when the port first accepts a connection."""
        if n < 1:
            raise ValueError(f"workers: expected >= 1, got {n}")
        self.host, self.port, self.n = host, port, n
        self.access_log = access_log
        self.on_ready = on_ready
        self.settings = settings
        self._ctx = mp.get_context("spawn")
        self._procs: list[Any] = []
        self._stopping = False
        self._restarts: list[float] = []

    def _spawn(self) -> Any:
        p = self._ctx.Process(target=_worker_main, name="roombots-worker",
                              args=(self.host, self.port, self.access_log))
        p.start()
        return p

    def _stop(self, signum: int, frame: FrameType | None) -> None:
        self._stopping = True

    def run(self) -> int:
        """Serve until SIGINT/SIGTERM (0) or until workers keep dying (1)."""
        # Bind once here first (without listening, so that no connection is queued on it):
        # a port that is taken is an error now, in this process, with the OS's message.
        probe = reuse_port_socket(self.host, self.port, listen=False)
        old = {s: signal.signal(s, self._stop) for s in (signal.SIGINT, signal.SIGTERM)}
        code = 0
        try:
            self._procs = [self._spawn() for _ in range(self.n)]
            ready = self.on_ready is None
            while not self._stopping:
                time.sleep(0.05 if not ready else self.settings.poll_s)
                if not ready and self._accepts():
                    ready = True
                    assert self.on_ready is not None
                    self.on_ready()
                for i, p in enumerate(self._procs):
                    if p.is_alive() or self._stopping:
                        continue
                    now = time.monotonic()
                    self._restarts = [t for t in self._restarts if now - t < 60] + [now]
                    if len(self._restarts) > self.settings.max_restarts_per_minute:
                        print(f"roombots serve: workers keep exiting (last code {p.exitcode})"
                              "; stopping", file=sys.stderr)
                        self._stopping = True
                        code = 1
                        break
                    print(f"roombots serve: worker {p.pid} exited with {p.exitcode}; "
                          "restarting it", file=sys.stderr)
                    self._procs[i] = self._spawn()
        finally:
            probe.close()
            self._shutdown()
            for s, handler in old.items():
                signal.signal(s, handler)
        return code

    def _accepts(self) -> bool:
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else (
            "::1" if self.host == "::" else self.host)
        try:
            with socket.create_connection((host, self.port), timeout=0.2):
                return True
        except OSError:
            return False

    def _shutdown(self) -> None:
        for p in self._procs:
            if p.is_alive():
                p.terminate()  # SIGTERM: uvicorn finishes what is in flight
        deadline = time.monotonic() + self.settings.stop_timeout_s
        for p in self._procs:
            p.join(max(0.0, deadline - time.monotonic()))
            if p.is_alive():
                p.kill()
                p.join(5)

    @property
    def pids(self) -> list[int]:
        """Process ids of the current workers."""
        return [int(p.pid) for p in self._procs if p.pid is not None]
