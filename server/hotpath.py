"""A front door for the hot routes: a well-formed request to ``POST /v1/check``,
``POST /v1/path`` or ``GET /v1/cloud`` skips FastAPI's per-request machinery; every other
request, and every request it is not sure about, goes through FastAPI exactly as before.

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
``Dependant``): the supervisor dependency and either one JSON body parameter whose model has
a fast decoder, or only query parameters of the simple kinds :func:`query_param` mirrors
(an enum or ``Literal`` of strings, a string with a maximum length, an integer from 0 to a
maximum), nothing else. A route that changes shape (another parameter, another dependency)
silently leaves the front door and is served by FastAPI alone.

A query (:func:`decode_query`) is served here only when every part is ``name=value`` with a
parameter's name, at most once each, and the value is made of letters, digits and ``_.,-``
(nothing percent- or plus-encoded) and valid for its parameter (an integer without sign or
leading zero); anything else (an unknown or repeated name, an empty value, an encoded
character) goes to FastAPI, which decides as before.

The decisions are the plain steps of :class:`FrontDoor` (one per app), which the lean
protocol of :mod:`server.fasthttp` also uses to answer the same requests in uvicorn's parser
callbacks, before any ASGI machinery (a request it hands on is marked :data:`DECLINED`, so
that the front door does not run its endpoint again).

Cost (``benchmarks/server.py``): FastAPI's request handling (routing, the body limit
wrappers, dependency solving, ``json.loads`` + pydantic validation, the error and exit-stack
middleware) was ~60 % of the ASGI time of a /v1/check; see docs/results/server.md.
"""

from __future__ import annotations

import hmac
import inspect
import time
import types
import typing
from collections.abc import Callable, Coroutine, Mapping
from dataclasses import dataclass
from enum import Enum
from typing import Any

from annotated_types import Ge, Le, MaxLen
from fastapi import FastAPI
from fastapi.routing import APIRoute, iter_route_contexts
from pydantic import BaseModel
from pydantic_core import PydanticUndefined
from starlette.responses import Response

from server.deps import get_supervisor
from server.fastbody import DECODERS
from server.middleware import ASGIApp, Message, Metrics, Receive, Scope, Send

HOT_ROUTES: frozenset[tuple[str, str]] = frozenset({("POST", "/v1/check"),
                                                    ("POST", "/v1/path"),
                                                    ("GET", "/v1/cloud")})
"""(method, path) of the routes the front door may serve."""

_JSON = b"application/json"


@dataclass(frozen=True)
class QueryParam:
    """How the front door reads one query parameter (exactly one of ``choices``,
    ``max_length``, ``int_max`` is set)."""

    name: str
    """The endpoint's argument."""
    default: Any
    """Its value when absent (``PydanticUndefined``: required, FastAPI answers)."""
    choices: Mapping[str, Any] | None = None
    """An enum or ``Literal``: text -> value."""
    max_length: int | None = None
    """A string of at most this many characters."""
    int_max: int | None = None
    """An integer from 0 to this."""


def _optional(annotation: Any) -> Any:
    """``X`` of ``X | None`` (or ``X`` itself)."""
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        return args[0] if len(args) == 1 else None
    return annotation


def query_param(field: Any) -> QueryParam | None:
    """The front door's reading of a FastAPI query parameter (``ModelField``), or ``None``
    when it is not one of the simple kinds the module docstring lists."""
    info = field.field_info
    ann, meta, default = info.annotation, list(info.metadata), info.default
    if isinstance(ann, type) and issubclass(ann, Enum) and not meta:
        if all(isinstance(m.value, str) for m in ann):
            return QueryParam(field.name, default, choices={m.value: m for m in ann})
        return None
    if typing.get_origin(ann) is typing.Literal and not meta:
        values = typing.get_args(ann)
        if all(isinstance(v, str) and v for v in values):
            return QueryParam(field.name, default, choices={v: v for v in values})
        return None
    base = _optional(ann)
    if base is str and len(meta) == 1 and isinstance(meta[0], MaxLen):
        return QueryParam(field.name, default, max_length=meta[0].max_length)
    if base is int and len(meta) == 2:
        ge = next((m.ge for m in meta if isinstance(m, Ge)), None)
        le = next((m.le for m in meta if isinstance(m, Le)), None)
        if ge == 0 and isinstance(le, int):
            return QueryParam(field.name, default, int_max=le)
    return None


_SAFE = frozenset(b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789_.,-")
"""Bytes a query value may have on the front door (none that URL decoding changes)."""


def decode_query(params: Mapping[bytes, QueryParam], query: bytes) -> dict[str, Any] | None:
    """The endpoint's arguments from a query string, or ``None`` for anything the front door
    leaves to FastAPI (see the module docstring)."""
    values: dict[str, Any] = {}
    if query:
        for part in query.split(b"&"):
            key, _, raw = part.partition(b"=")
            p = params.get(key)
            if p is None or not raw or p.name in values or not _SAFE.issuperset(raw):
                return None
            text = raw.decode("ascii")
            if p.choices is not None:
                value = p.choices.get(text)
                if value is None:
                    return None
            elif p.max_length is not None:
                if len(text) > p.max_length:
                    return None
                value = text
            else:
                assert p.int_max is not None
                if not text.isdigit() or (text[0] == "0" and len(text) > 1):
                    return None
                value = int(text)
                if value > p.int_max:
                    return None
            values[p.name] = value
    for p in params.values():
        if p.name not in values:
            if p.default is PydanticUndefined:
                return None
            values[p.name] = p.default
    return values


@dataclass(frozen=True)
class HotRoute:
    """One route the front door serves: its endpoint and how to call it (a JSON body
    ``model`` passed as ``body_name``, or the ``query`` parameters by name)."""

    template: str
    endpoint: Callable[..., Coroutine[Any, Any, Any]]
    supervisor_name: str
    model: type[BaseModel] | None = None
    body_name: str = ""
    query: Mapping[bytes, QueryParam] | None = None


def hot_route(route: APIRoute, path: str) -> HotRoute | None:
    """The front door's view of ``route`` (mounted at ``path``), or ``None`` if the route
    does not qualify (its endpoint takes anything but the supervisor and either one JSON
    body with a fast decoder or simple query parameters, or is not ``async``)."""
    d = route.dependant
    if d.path_params or d.header_params or d.cookie_params or len(d.dependencies) != 1:
        return None
    if (d.request_param_name or d.websocket_param_name or d.http_connection_param_name
            or d.response_param_name or d.background_tasks_param_name
            or d.security_scopes_param_name):
        return None
    dep = d.dependencies[0]
    if not inspect.iscoroutinefunction(route.endpoint):
        return None  # FastAPI runs a plain function in its thread pool
    if dep.call is not get_supervisor or dep.name is None:
        return None
    if d.query_params:
        if d.body_params:
            return None
        query = {p.alias.encode(): query_param(p) for p in d.query_params}
        if any(q is None for q in query.values()):
            return None
        return HotRoute(path, route.endpoint, dep.name,
                        query={k: q for k, q in query.items() if q is not None})
    if len(d.body_params) != 1:
        return None
    body = d.body_params[0]
    model = body.field_info.annotation
    if model not in DECODERS or getattr(body.field_info, "embed", False):
        return None
    return HotRoute(path, route.endpoint, dep.name, model, body.name)


DECLINED = "roombots.front_door_declined"
"""A scope key: set (by :mod:`server.fasthttp`'s lean protocol) on a request the front door
has already tried and handed to FastAPI, so that :class:`HotPathMiddleware` does not run
its endpoint a second time."""


class FrontDoor:
    """The front door's decisions for one FastAPI app, in plain (synchronous) steps shared by
    :class:`HotPathMiddleware` (inside the ASGI app) and the lean protocol of
    :mod:`server.fasthttp` (in uvicorn's parser callbacks): :meth:`route`, :meth:`admit`,
    :meth:`start` (the endpoint's coroutine), :meth:`record`. One per app
    (:func:`front_door`)."""

    def __init__(self, app: FastAPI) -> None:
        self.app = app
        self._hot: dict[tuple[str, str], HotRoute] | None = None
        self.served = 0
        """Requests answered by the front door (the others went through FastAPI)."""
        self.served_in_parser = 0
        """Of those, the ones :mod:`server.fasthttp`'s lean protocol answered itself."""

    def hot_routes(self) -> dict[tuple[str, str], HotRoute]:
        """The hot routes found among the app's routes (looked up once, on first use)."""
        if self._hot is None:
            found: dict[tuple[str, str], HotRoute] = {}
            for ctx in iter_route_contexts(self.app.router.routes):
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

    def route(self, method: str, path: str) -> HotRoute | None:
        """The hot route of (method, path), or ``None``."""
        return self.hot_routes().get((method, path))

    def admit(self, hot: HotRoute, headers: Any) -> bool:
        """Whether the request's headers (lower-case names, as in an ASGI scope) let the
        front door serve it: the token if one is set; for a body route an
        ``application/json`` body with a ``Content-Length`` within the limit, for a query
        route no body; no ``Transfer-Encoding``."""
        settings = self.app.state.settings
        length = -1
        content_type = auth = None
        for key, value in headers:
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
                return False
        token = settings.token
        if token is not None and (
                auth is None or not hmac.compare_digest(auth, f"Bearer {token}".encode())):
            return False
        if hot.query is not None:  # a query route: no body
            return length in (-1, 0)
        return content_type == _JSON and 0 <= length <= settings.max_body_bytes

    def start(self, hot: HotRoute, query: bytes,
              body: bytes) -> Coroutine[Any, Any, Any] | None:
        """The endpoint's coroutine (not started) for an admitted request with its query
        string and whole body, or ``None`` when FastAPI must answer (no database open, a
        query or body the front door does not take)."""
        state = self.app.state
        sup = state.supervisor
        if sup is None:
            return None
        if hot.query is not None:
            args = decode_query(hot.query, query)
            if args is None:
                return None
            args[hot.supervisor_name] = sup
            return hot.endpoint(**args)
        if len(body) > state.settings.max_body_bytes:
            return None
        assert hot.model is not None
        model = DECODERS[hot.model](body)
        if model is None:
            return None
        return hot.endpoint(**{hot.body_name: model, hot.supervisor_name: sup})

    def record(self, method: str, hot: HotRoute, status: int, t0: float) -> None:
        """Count an answered request (here and in the metrics, under the route's template)."""
        self.served += 1
        metrics: Metrics = self.app.state.metrics
        metrics.record(method, hot.template, status, time.perf_counter() - t0)


def front_door(app: FastAPI) -> FrontDoor:
    """The app's :class:`FrontDoor` (made on first use, kept in ``app.state``)."""
    door: FrontDoor | None = getattr(app.state, "front_door", None)
    if door is None:
        door = app.state.front_door = FrontDoor(app)
    return door


class HotPathMiddleware:
    """The front door (see the module docstring): the outermost of the app's own middleware,
    so that a request it does not serve meets the token guard and the metrics as before."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app
        self._door: FrontDoor | None = None

    @property
    def served(self) -> int:
        """Requests answered by the front door (the others went through FastAPI)."""
        return 0 if self._door is None else self._door.served

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http" and DECLINED not in scope:
            door = self._door
            if door is None:
                door = self._door = front_door(scope["app"])
            hot = door.route(scope["method"], scope["path"])
            if hot is not None:
                replay = await self._serve(door, hot, scope, receive, send)
                if replay is None:
                    return
                receive = replay
        await self.app(scope, receive, send)

    async def _serve(self, door: FrontDoor, hot: HotRoute, scope: Scope, receive: Receive,
                     send: Send) -> Receive | None:
        """Serve ``scope`` on the fast path: ``None`` when answered, else the ``receive``
        FastAPI must use (the original, or one replaying what was read)."""
        t0 = time.perf_counter()
        if not door.admit(hot, scope["headers"]):
            return receive
        messages: list[Message] = []
        raw = b""
        if hot.query is None:
            # The body (uvicorn has already framed it by Content-Length).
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
        coro = door.start(hot, scope["query_string"], raw)
        if coro is None:
            return _replay(messages, receive)
        try:
            response = await coro
        except Exception:  # FastAPI runs it again and answers with the error handlers
            return _replay(messages, receive)
        if not isinstance(response, Response):
            return _replay(messages, receive)
        await response(scope, receive, send)
        door.record(scope["method"], hot, response.status_code, t0)
        return None


def _replay(messages: list[Message], receive: Receive) -> Receive:
    """A ``receive`` that gives ``messages`` again, then the original's."""
    pending = list(messages)

    async def replay() -> Message:
        if pending:
            return pending.pop(0)
        return await receive()

    return replay
