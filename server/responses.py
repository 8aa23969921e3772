"""Pre-serialised JSON responses for the hot routes.

A route that returns :func:`json_response` builds its body once (plain dicts and lists,
serialised by pydantic-core's Rust encoder) instead of building pydantic models that FastAPI
then validates and serialises again through ``response_model``. The route keeps its
``response_model`` so that the OpenAPI schema (and schemathesis' response checks) still
describe the body.
"""

from __future__ import annotations

from typing import Any

from pydantic_core import to_json
from starlette.responses import Response


def json_response(content: Any, status_code: int = 200) -> Response:
    """``content`` (JSON-able dicts, lists, str, int, float, bool, None) as a JSON response."""
    return Response(to_json(content), status_code=status_code, media_type="application/json")
