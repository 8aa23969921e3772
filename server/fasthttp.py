"""uvicorn's httptools protocol with each response sent in one write (one syscall, one TCP
segment) instead of two.

uvicorn writes a response's head when the app sends ``http.response.start`` and the body
when it sends ``http.response.body``; uvloop sends each write at once, so every response
cost two ``write`` syscalls and two loopback segments, and woke the client twice (strace of
a worker under the /v1/check load: 1729 writes for 868 reads). :class:`OneWriteTransport`
holds a response head until the next write and sends both joined. A head that no write
follows in the same loop iteration (``100 Continue``, a streaming response that waits) is
sent by a ``call_soon`` callback, so nothing waits longer than one turn of the loop.

:class:`LeanHttpProtocol` (what ``roombots serve`` passes to uvicorn, ``http=``) adds a lean
lane on top: a hot request the front door takes (:class:`server.hotpath.FrontDoor`) is
answered in the parser's callback, without the ASGI cycle, task and middleware stack; the
bytes on the wire are those uvicorn would send (the tests compare them).
"""

from __future__ import annotations

import asyncio
import time
from typing import Any

from fastapi import FastAPI
from starlette.responses import Response
from uvicorn.middleware.proxy_headers import ProxyHeadersMiddleware
from uvicorn.protocols.http.httptools_impl import STATUS_LINE, HttpToolsProtocol

from server.hotpath import DECLINED, FrontDoor, HotRoute, front_door


class OneWriteTransport:
    """A transport that joins a response head (a write that starts with ``HTTP/`` and ends
    with the blank line) to the write after it; every other call goes to ``transport``."""

    __slots__ = ("_held", "_loop", "_transport")

    def __init__(self, transport: asyncio.Transport, loop: asyncio.AbstractEventLoop) -> None:
        self._transport = transport
        self._loop = loop
        self._held: bytes | None = None

    def write(self, data: bytes | bytearray | memoryview) -> None:
        held = self._held
        if held is not None:
            self._held = None
            self._transport.write(held + bytes(data))
            return
        if isinstance(data, bytes) and data.startswith(b"HTTP/") and data.endswith(b"\r\n\r\n"):
            self._held = data
            self._loop.call_soon(self.flush)
            return
        self._transport.write(data)

    def flush(self) -> None:
        """Send a held head now."""
        held = self._held
        if held is not None:
            self._held = None
            self._transport.write(held)

    def close(self) -> None:
        self.flush()
        self._transport.close()

    def abort(self) -> None:
        self._held = None
        self._transport.abort()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._transport, name)


class OneWriteHttpToolsProtocol(HttpToolsProtocol):
    """``HttpToolsProtocol`` writing through a :class:`OneWriteTransport`."""

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self.transport = OneWriteTransport(transport, self.loop)  # type: ignore[assignment]


def _plain_head(response: Any) -> bytes | None:
    """The header lines of ``response`` when the lean protocol may send it itself (a
    Starlette ``Response`` with its whole body, a ``Content-Length`` that matches it, no
    background task, no ``Connection`` or ``Transfer-Encoding``), else ``None``."""
    if not isinstance(response, Response) or response.background is not None:
        return None
    if response.status_code not in STATUS_LINE:
        return None
    lines = []
    length = None
    for name, value in response.raw_headers:
        if name == b"content-length":
            length = value
        elif name in (b"connection", b"transfer-encoding"):
            return None
        lines.append(b"%s: %s\r\n" % (name, value))
    if length is None or length != b"%d" % len(response.body):
        return None
    return b"".join(lines)


class LeanHttpProtocol(OneWriteHttpToolsProtocol):
    """:class:`OneWriteHttpToolsProtocol` that answers a hot request (a route of
    :class:`server.hotpath.FrontDoor`) in the parser's own callback, without the ASGI
    machinery: no scope task, no request/response cycle, no middleware stack, one write.

    Per request uvicorn otherwise builds a ``RequestResponseCycle`` (an ``asyncio.Event``),
    starts a task for it (one more turn of the event loop), passes the scope through its
    proxy-headers wrapper, FastAPI's error, telemetry and three body-limit layers, sends two
    ASGI messages through as many wrappers, and checks every response header with two
    regular expressions. Here, when the request line and headers are complete
    (:meth:`on_headers_complete`) and the front door takes the request
    (:meth:`FrontDoor.admit`), the body is kept, and on the end of the message the endpoint
    is run at once (:meth:`FrontDoor.start`, ``coro.send(None)``: the hot endpoints return
    without waiting for anything) and its response written as uvicorn would write it
    (status line, uvicorn's default ``date``/``server`` headers, the response's headers,
    the body), then the keep-alive timer is armed as uvicorn does.

    Everything else takes uvicorn's way, exactly as before: another route; HTTP/1.0,
    ``Connection: close``, an upgrade, ``Expect: 100-continue``, a request behind one still
    in flight (pipelining); a server with a root path, a concurrency limit or the access
    log. And when the front door declines (a body the fast decoder refuses, no database
    open, the endpoint raises or returns something else), the request gets the cycle and
    task uvicorn would have given it, with its body, and is marked
    (:data:`server.hotpath.DECLINED`) so that FastAPI answers without the front door trying
    again. An endpoint that does wait for something (a move not in the database, its cloud
    computed in anyio's thread pool, which needs a task) is handed to FastAPI the same way
    and run again there (the routes are pure but for their caches).
    """

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._wire = transport  # the socket's transport (a lean response is one write)
        self._lean: tuple[HotRoute, str, bytes, list[bytes]] | None = None
        self._head_of: tuple[list[tuple[bytes, bytes]], bytes] = ([], b"")
        self._door: FrontDoor | None = None
        app: Any = self.app
        if isinstance(app, ProxyHeadersMiddleware):
            app = app.app
        if (isinstance(app, FastAPI) and not self.root_path and not self.access_log
                and self.limit_concurrency is None):
            self._door = front_door(app)

    def on_headers_complete(self) -> None:
        door = self._door
        if (door is not None and not self.pipeline and not self.expect_100_continue
                and (self.cycle is None or self.cycle.response_complete)):
            parser = self.parser
            url = self.url
            if (url[:1] == b"/" and url.isascii() and b"%" not in url and b"#" not in url
                    and parser.get_http_version() == "1.1" and parser.should_keep_alive()
                    and not parser.should_upgrade() and time.monotonic() < self.deadline):
                path, _, query = url.partition(b"?")
                method = parser.get_method().decode("ascii")
                hot = door.route(method, path.decode("ascii"))
                if hot is not None and door.admit(hot, self.headers):
                    self._lean = (hot, method, query, [])
                    return
        super().on_headers_complete()

    def on_body(self, body: bytes) -> None:
        if self._lean is not None:
            self._lean[3].append(body)
            return
        super().on_body(body)

    def on_message_complete(self) -> None:
        lean = self._lean
        if lean is None:
            super().on_message_complete()
            return
        self._lean = None
        self._serve(*lean)

    def _serve(self, hot: HotRoute, method: str, query: bytes, chunks: list[bytes]) -> None:
        """Answer a request the front door admitted, or give it to uvicorn's way."""
        assert self._door is not None
        t0 = time.perf_counter()
        door = self._door
        body = b"".join(chunks)
        try:
            coro = door.start(hot, query, body)
        except Exception:  # never an exception out of the parser's callback: FastAPI decides
            coro = None
        if coro is None:
            self._to_asgi(body)
            return
        try:
            coro.send(None)
        except StopIteration as done:  # the endpoint returned
            response = done.value
        except Exception:  # FastAPI answers (with the error handlers)
            self._to_asgi(body)
            return
        else:
            # The endpoint waits for something (a cloud computed in a thread: anyio's
            # thread pool wants a task, so in fact it raises above). The routes are pure
            # but for their caches: FastAPI runs it again, in a task.
            coro.close()
            self._to_asgi(body)
            return
        head = _plain_head(response)
        if head is None:
            self._to_asgi(body)
            return
        self._wire.write(b"".join((STATUS_LINE[response.status_code], self._default_head(),
                                   head, b"\r\n", response.body)))
        door.record(method, hot, response.status_code, t0)
        door.served_in_parser += 1
        self._lean_response_complete()

    def _default_head(self) -> bytes:
        """uvicorn's default header lines (``date``, ``server``: a new list every second)."""
        headers = self.server_state.default_headers
        if self._head_of[0] is not headers:
            self._head_of = (headers, b"".join(b"%s: %s\r\n" % (name.lower(), value)
                                               for name, value in headers))
        return self._head_of[1]

    def _lean_response_complete(self) -> None:
        """What uvicorn does when a response is complete (the request is counted, the
        keep-alive timer armed); nothing was paused or queued behind a lean request."""
        self.server_state.total_requests += 1
        self._unset_keepalive_if_required()
        self.timeout_keep_alive_task = self.loop.call_later(
            self.timeout_keep_alive, self.timeout_keep_alive_handler)

    def _to_asgi(self, body: bytes) -> None:
        """The request's cycle and task as uvicorn makes them, after the fact (the body is
        already in), marked so that the front door does not try it again: FastAPI answers."""
        super().on_headers_complete()  # the parser still holds this request's line
        cycle = self.cycle
        cycle.scope[DECLINED] = True  # type: ignore[literal-required]
        cycle.body += body
        cycle.more_body = False
        cycle.message_event.set()
