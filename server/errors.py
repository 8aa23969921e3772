"""Error handling at the HTTP edge: every bad input is a 4xx naming the field.

- ``ValueError`` (the convention of the core packages) -> 422 with its message;
- ``DatabaseError`` (a missing, stale or corrupt database) -> 503 with its message;
- a body that is not JSON -> 400 (``body: not JSON: ...``, where it fails);
- request validation errors (JSON that does not validate) -> 422 whose ``detail`` names each
  field (``body.occupancy.bits: ...``), with the structured list under ``errors``.

400 for a body that cannot be parsed and 422 for one that parses but does not validate is the
common HTTP convention (and what ``docs/api.md`` promises).
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from db.errors import DatabaseError


class ServiceUnavailable(RuntimeError):
    """A part of the service is missing (e.g. a module that is not installed)."""


def _field(loc: tuple[Any, ...] | list[Any]) -> str:
    return ".".join(str(p) for p in loc) or "request"


def describe_validation(exc: RequestValidationError) -> tuple[str, list[dict[str, Any]]]:
    """One sentence per invalid field and the errors as JSON-able dicts."""
    parts: list[str] = []
    errors: list[dict[str, Any]] = []
    for e in exc.errors():
        loc = tuple(e.get("loc", ()))
        msg = str(e.get("msg", "invalid")).removeprefix("Value error, ")
        parts.append(f"{_field(loc)}: {msg}")
        errors.append({"loc": [str(p) for p in loc], "msg": msg, "type": str(e.get("type", ""))})
    return "; ".join(parts) or "invalid request", errors


async def _validation_handler(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
    bad_json = [e for e in exc.errors() if e.get("type") == "json_invalid"]
    if bad_json:
        e = bad_json[0]
        where = f" at character {e['loc'][1]}" if len(e.get("loc", ())) > 1 else ""
        reason = e.get("ctx", {}).get("error", "")
        return JSONResponse(
            {"detail": f"body: not JSON{where}" + (f" ({reason})" if reason else "")},
            status_code=400)
    detail, errors = describe_validation(exc)
    return JSONResponse({"detail": detail, "errors": errors}, status_code=422)


async def _value_handler(request: Request, exc: Exception) -> JSONResponse:
    return JSONResponse({"detail": str(exc)}, status_code=422)


async def _database_handler(request: Request, exc: Exception) -> JSONResponse:
    return JSONResponse({"detail": f"database: {exc}"}, status_code=503)


async def _unavailable_handler(request: Request, exc: Exception) -> JSONResponse:
    return JSONResponse({"detail": str(exc)}, status_code=503)


def install_error_handlers(app: FastAPI) -> None:
    """Register the handlers above on ``app``."""
    app.add_exception_handler(RequestValidationError, _validation_handler)
    app.add_exception_handler(DatabaseError, _database_handler)
    app.add_exception_handler(ServiceUnavailable, _unavailable_handler)
    app.add_exception_handler(ValueError, _value_handler)
