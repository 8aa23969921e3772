"""Pure ASGI middleware: bearer token and Prometheus metrics.

Pure ASGI (not ``BaseHTTPMiddleware``) so that they cost microseconds per request.
"""

from __future__ import annotations

import hmac
import json
import time
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any

from prometheus_client import CollectorRegistry, Counter, Histogram

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

OPEN_PATHS = frozenset({"/healthz"})
"""Paths that never need the token."""
SELF_CHECKED_PREFIX = "/v1/rooms/"
"""Routes that check their own tokens (per-robot tokens, admin operations needing
ROOMBOTS_TOKEN: server/routes/rooms.py)."""


async def _send_json(send: Send, status: int, body: dict[str, Any],
                     headers: list[tuple[bytes, bytes]] | None = None) -> None:
    raw = json.dumps(body).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"),
                            (b"content-length", str(len(raw)).encode()), *(headers or [])]})
    await send({"type": "http.response.body", "body": raw})


class GuardMiddleware:
    """Bearer token check (when ``token`` is set): 401 for every path but /healthz without
    ``Authorization: Bearer <token>``. (The body size limit is FastAPI's ``max_body_size``:
    413 for a longer body, by ``Content-Length`` or counted as it arrives.)"""

    def __init__(self, app: ASGIApp, token: str | None) -> None:
        self.app = app
        self.token = f"Bearer {token}".encode() if token else None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        path = scope.get("path") or ""
        if (self.token is not None and path not in OPEN_PATHS
                and not path.startswith(SELF_CHECKED_PREFIX)):
            given = b""
            for key, value in scope.get("headers") or ():
                if key == b"authorization":
                    given = value
                    break
            if not hmac.compare_digest(given, self.token):
                await _send_json(send, 401, {"detail": "authorization: expected the header "
                                             "'Authorization: Bearer <ROOMBOTS_TOKEN>'"},
                                 [(b"www-authenticate", b"Bearer")])
                return
        await self.app(scope, receive, send)


class Metrics:
    """Request counts and latencies by route template, in a registry of their own."""

    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        self.requests = Counter("roombots_requests", "HTTP requests by route and status",
                                ["method", "route", "status"], registry=self.registry)
        self.latency = Histogram(
            "roombots_request_seconds", "HTTP request latency by route", ["method", "route"],
            buckets=(0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 10),
            registry=self.registry,
        )
        self._children: dict[tuple[str, str, int], tuple[Any, Any]] = {}

    def record(self, method: str, route: str, status: int, seconds: float) -> None:
        """Count one request and observe its latency (the labelled children are looked up
        once per (method, route, status), not per request)."""
        key = (method, route, status)
        pair = self._children.get(key)
        if pair is None:
            pair = (self.requests.labels(method, route, str(status)),
                    self.latency.labels(method, route))
            self._children[key] = pair
        pair[0].inc()
        pair[1].observe(seconds)


class MetricsMiddleware:
    """Times every HTTP request and counts it under its route template (``/v1/cloud``)."""

    def __init__(self, app: ASGIApp, metrics: Metrics) -> None:
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        t0 = time.perf_counter()
        status = 500

        async def send_wrapper(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = int(message["status"])
            await send(message)

        try:
            await self.app(scope, receive, send_wrapper)
        finally:
            route = scope.get("route")
            name = getattr(route, "path", None) or "unmatched"
            self.metrics.record(str(scope.get("method", "")), name, status,
                                time.perf_counter() - t0)
