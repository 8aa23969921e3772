"""uvicorn's httptools protocol with each response sent in one write (one syscall, one TCP
segment) instead of two.

uvicorn writes a response's head when the app sends ``http.response.start`` and the body
when it sends ``http.response.body``; uvloop sends each write at once, so every response
cost two ``write`` syscalls and two loopback segments, and woke the client twice (strace of
a worker under the /v1/check load: 1729 writes for 868 reads). :class:`OneWriteTransport`
holds a response head until the next write and sends both joined. A head that no write
follows in the same loop iteration (``100 Continue``, a streaming response that waits) is
sent by a ``call_soon`` callback, so nothing waits longer than one turn of the loop.

``roombots serve`` passes :class:`OneWriteHttpToolsProtocol` to uvicorn (``http=``); the
bytes on the wire are the same, only their grouping into writes changes.
"""

from __future__ import annotations

import asyncio
from typing import Any

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol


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
