"""A front door for the hot routes: a well-formed request to ``POST /v1/check`` or
``POST /v1/path`` skips FastAPI's per-request machinery; every other request, and every
request it is not sure about, goes through FastAPI exactly as before.

:class:`HotPathMiddleware` is the outermost of the app's own (pure ASGI) middleware. For a
hot route (:data:`HOT_ROUTES`) it serves the request itself when

- the bearer token, if one is set, is given right (else FastAPI answers the 401),
- the body is ``application/json`` with a ``Content-Length`` within ``max_body_bytes``
  (else FastAPI's body limit answers the 413, or FastAPI decides),
- the database is open, and :func:`server.fastbody.decode` accepts the body (else FastAPI
  validates it and answers the 422 naming the field);

it then calls the route's own endpoint function with the decoded request model and the
supervisor (what FastAPI would pass it), sends the ``Response`` the endpoint returns (the
route's bytes, built once) and records the request in :class:`server.middleware.Metrics`
under the route's template. An endpoint that raises (a ``ValueError`` for a bound, ...) or
returns something other than a ``Response`` is handed to FastAPI with the body replayed:
the routes are pure but for their caches, so FastAPI's run gives the same answer and the
error response of :mod:`server.errors`.

Which endpoints qualify is read from FastAPI's own description of each route (its
``Dependant``): one JSON body parameter whose model has a fast decoder and the supervisor
dependency, nothing else. A route that changes shape (a query parameter, another
dependency) silently leaves the front door and is served by FastAPI alone.

Cost (``benchmarks/server.py``): FastAPI's request handling (routing, the body limit
wrappers, dependency solving, ``json.loads`` + pydantic validation, the error and exit-stack
middleware) was ~60 % of the ASGI time of a /v1/check; see docs/results/server.md.
"""

from __future__ import annotations

import hmac
import inspect
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any

from fastapi import FastAPI
from fastapi.routing import APIRoute, iter_route_contexts
from pydantic import BaseModel
from starlette.responses import Response

from server.deps import get_supervisor
from server.fastbody import DECODERS
from server.middleware import ASGIApp, Message, Metrics, Receive, Scope, Send

HOT_ROUTES: frozenset[tuple[str, str]] = frozenset({("POST", "/v1/check"),
                                                    ("POST", "/v1/path")})
"""(method, path) of the routes the front door may serve."""

_JSON = b"application/json"


@dataclass(frozen=True)
class HotRoute:
    """One route the front door serves: its endpoint and how to call it."""

    template: str
    endpoint: Callable[..., Awaitable[Any]]
    model: type[BaseModel]
    body_name: str
    supervisor_name: str


def hot_route(route: APIRoute, path: str) -> HotRoute | None:
    """The front door's view of ``route`` (mounted at ``path``), or ``None`` if the route
    does not qualify (its endpoint takes anything but one JSON body with a fast decoder and
    the supervisor, or is not ``async``)."""
    d = route.dependant
    if d.path_params or d.query_params or d.header_params or d.cookie_params:
        return None
    if len(d.body_params) != 1 or len(d.dependencies) != 1:
        return None
    if (d.request_param_name or d.websocket_param_name or d.http_connection_param_name
            or d.response_param_name or d.background_tasks_param_name
            or d.security_scopes_param_name):
        return None
    body, dep = d.body_params[0], d.dependencies[0]
    model = body.field_info.annotation
    if not inspect.iscoroutinefunction(route.endpoint):
        return None  # FastAPI runs a plain function in its thread pool
    if model not in DECODERS or dep.call is not get_supervisor or dep.name is None:
        return None
    if getattr(body.field_info, "embed", False):
        return None
    return HotRoute(path, route.endpoint, model, body.name, dep.name)


class HotPathMiddleware:
    """The front door (see the module docstring): the outermost of the app's own middleware,
    so that a request it does not serve meets the token guard and the metrics as before."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app
        self._hot: dict[tuple[str, str], HotRoute] | None = None
        self.served = 0
        """Requests answered here (the others went through FastAPI)."""

    def hot_routes(self, app: FastAPI) -> dict[tuple[str, str], HotRoute]:
        """The hot routes found among ``app``'s routes (looked up once, on first use)."""
        if self._hot is None:
            found: dict[tuple[str, str], HotRoute] = {}
            for ctx in iter_route_contexts(app.router.routes):
                route = ctx.original_route
                if not isinstance(route, APIRoute) or ctx.path is None:
                    continue
                for method in ctx.methods or ():
                    key = (method, ctx.path)
                    if key in HOT_ROUTES and key not in found:
                        hot = hot_route(route, ctx.path)
                        if hot is not None:
                            found[key] = hot
            self._hot = found
        return self._hot

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http":
            hot = self.hot_routes(scope["app"]).get((scope["method"], scope["path"]))
            if hot is not None:
                replay = await self._serve(hot, scope, receive, send)
                if replay is None:
                    return
                receive = replay
        await self.app(scope, receive, send)

    async def _serve(self, hot: HotRoute, scope: Scope, receive: Receive,
                     send: Send) -> Receive | None:
        """Serve ``scope`` on the fast path: ``None`` when answered, else the ``receive``
        FastAPI must use (the original, or one replaying what was read)."""
        t0 = time.perf_counter()
        state = scope["app"].state
        settings = state.settings
        token = settings.token
        length = -1
        content_type = auth = None
        for key, value in scope["headers"]:
            # the first of each, as Starlette's Headers.get and the token guard read them
            if key == b"content-length":
                if length == -1:
                    length = int(value) if value.isdigit() else -2
            elif key == b"content-type":
                if content_type is None:
                    content_type = value
            elif key == b"authorization":
                if auth is None:
                    auth = value
            elif key == b"transfer-encoding":
                return receive
        if content_type != _JSON or length < 0 or length > settings.max_body_bytes:
            return receive
        if token is not None and (
                auth is None or not hmac.compare_digest(auth, f"Bearer {token}".encode())):
            return receive
        sup = state.supervisor
        if sup is None:
            return receive
        # The body (uvicorn has already framed it by Content-Length).
        messages: list[Message] = []
        chunks: list[bytes] = []
        while True:
            message = await receive()
            messages.append(message)
            if message["type"] != "http.request":
                return _replay(messages, receive)
            chunks.append(message.get("body", b""))
            if not message.get("more_body", False):
                break
        raw = chunks[0] if len(chunks) == 1 else b"".join(chunks)
        if len(raw) > settings.max_body_bytes:
            return _replay(messages, receive)
        model = DECODERS[hot.model](raw)
        if model is None:
            return _replay(messages, receive)
        try:
            response = await hot.endpoint(**{hot.body_name: model,
                                             hot.supervisor_name: sup})
        except Exception:  # FastAPI runs it again and answers with the error handlers
            return _replay(messages, receive)
        if not isinstance(response, Response):
            return _replay(messages, receive)
        await response(scope, receive, send)
        self.served += 1
        metrics: Metrics = state.metrics
        metrics.record(scope["method"], hot.template, response.status_code,
                       time.perf_counter() - t0)
        return None


def _replay(messages: list[Message], receive: Receive) -> Receive:
    """A ``receive`` that gives ``messages`` again, then the original's."""
    pending = list(messages)

    async def replay() -> Message:
        if pending:
            return pending.pop(0)
        return await receive()

    return replay
