"""Every route's real responses (successes and errors, over real HTTP) match the response
schema the app's OpenAPI document declares for that route and status code."""

from __future__ import annotations

from typing import Any

import httpx
import jsonschema
import pytest

Request = tuple[str, str, dict[str, Any]]

# (method, path, httpx keyword arguments), successes and errors of every route.
REQUESTS: list[Request] = [
    ("GET", "/healthz", {}),
    ("GET", "/v1/info", {}),
    ("GET", "/v1/milestones", {}),
    ("GET", "/v1/milestones", {"params": {"connection": "PAR"}}),
    ("GET", "/v1/milestones", {"params": {"connection": "XYZ"}}),
    ("GET", "/v1/cloud", {"params": {"from_id": 0, "to_id": 1}}),
    ("GET", "/v1/cloud", {"params": {"from": "0,0,0,0,0,0", "to": "0,0,1,1,0,0"}}),
    ("GET", "/v1/cloud", {"params": {"from": "0,0,0,0,0,0", "to": "0,0.5,0,0,0,0"}}),
    ("GET", "/v1/cloud", {"params": {"from": "0,0,0", "to": "0,0,1,1,0,0"}}),
    ("GET", "/v1/cloud", {"params": {"from_id": 10**6, "to_id": 1}}),
    ("POST", "/v1/check", {"json": {"from": [0] * 6, "to": [0, 0, 1, 1, 0, 0],
                                    "occupancy": {"boxes": [[1, 0, 2]]}}}),
    ("POST", "/v1/check", {"json": {"path": [[0] * 6, [0, 0, 1, 0, 0, 0], [0] * 6],
                                    "occupancy": {"boxes": []}}}),
    ("POST", "/v1/check", {"json": {"from": [0] * 6, "occupancy": {"boxes": []}}}),
    ("POST", "/v1/check", {"json": {"from": [0] * 6, "to": [0] * 6,
                                    "occupancy": {"boxes": [[99, 0, 0]]}}}),
    ("POST", "/v1/check", {"content": b"{not json", "headers": {"content-type":
                                                                "application/json"}}),
    ("POST", "/v1/path", {"json": {"start": 0, "goal": 1, "occupancy": {"boxes": []}}}),
    ("POST", "/v1/path", {"json": {"start": [0] * 6, "goal": [0, 0, 1, 1, 0, 0],
                                   "occupancy": {"boxes": [[0, 0, 1]]}}}),
    ("POST", "/v1/path", {"json": {"start": 0, "goal": 1, "algorithm": "report",
                                   "occupancy": {"boxes": []}}}),
    ("POST", "/v1/path", {"json": {"start": "nowhere", "goal": 1,
                                   "occupancy": {"boxes": []}}}),
    ("POST", "/v1/path", {"json": {"start": 0, "goal": 1, "cost": "fast",
                                   "occupancy": {"boxes": []}}}),
    ("POST", "/v1/fk", {"json": {"q": [0, 0, 1, 1, 0, 0]}}),
    ("POST", "/v1/fk", {"json": {"q": [0, 0, 1]}}),
    ("POST", "/v1/ik", {"json": {"target": {"reach": [1, 0, 0, 0, 0, -1, 0]}}}),
    ("POST", "/v1/ik", {"json": {"target": {"reach": [0, 0, 7, 0, 0, 1, 0]}, "units": "rad"}}),
    ("POST", "/v1/ik", {"json": {"target": {"position": [0, 0, 0.3],
                                            "rotation": [[2, 0, 0], [0, 1, 0], [0, 0, 1]]}}}),
    ("POST", "/v1/programs", {"json": {"text": "lock 0 C0X\nmove 0 0 1 1 0 0\nstep 10\n"}}),
    ("POST", "/v1/programs", {"json": {"text": "fly 0 0\n"}}),
    ("POST", "/v1/lifts", {"json": {
        "room": {"shape": [13, 7, 6], "solid": [[i, j, 0] for i in range(13) for j in range(7)],
                 "sites": [[i, j, 0] for i in range(13) for j in range(7)]},
        "plate": {"at": [6.0, 3, 1]}, "clouds": False, "target": {"lift": 0.6},
        "robots": [{"site": [3, 3, 1, 0, 0, -1, 1]}, {"site": [9, 3, 1, 0, 0, -1, 3]}]}}),
    ("POST", "/v1/lifts", {"json": {"room": {"shape": [2, 2, 2]}, "plate": {"at": [0, 0, 1]},
                                    "robots": [], "target": {"lift": 0.1}}}),
    ("POST", "/v1/walk", {"json": {
        "room": {"shape": [4, 3, 5], "solid": [[i, j, 0] for i in range(4) for j in range(3)],
                 "sites": [[i, j, 0] for i in range(4) for j in range(3)]},
        "start": {"site": [0, 1, 1, 0, 0, -1, 0], "q": [0, 0, 1, 1, 0, 0]},
        "goal": {"site": [3, 1, 1, 0, 0, -1]}}}),
    ("POST", "/v1/walk", {"json": {"room": {"shape": [4, 3, 5], "solid": []},
                                   "start": {"site": [0, 1, 1, 0, 0, -1, 0], "q": [0] * 6},
                                   "goal": {"site": [3, 1, 1, 0, 0, -1]}}}),
    # /v1/rooms (issue 15): the world database beside the tiny database, no token set
    ("PUT", "/v1/rooms/{room}", {"json": {"shape": [4, 4, 3], "solid": [[i, j, 0] for i in
                                                                         range(4) for j in
                                                                         range(4)],
                                          "sites": [[i, j, 0] for i in range(4)
                                                    for j in range(4)]}}),
    ("PUT", "/v1/rooms/{room}", {"json": {"shape": [999, 1, 1], "solid": []}}),
    ("GET", "/v1/rooms/{room}", {}),
    ("GET", "/v1/rooms/{room}/events", {"params": {"format": "json"}}),
    ("POST", "/v1/rooms/{room}/robots", {"json": {"name": "r", "site": [9, 9, 9, 0, 0, -1, 0]}}),
    ("POST", "/v1/rooms/{room}/robots/{robot}/walk", {"json": {"goal": {"site": [1] * 6}}}),
    ("POST", "/v1/rooms/{room}/robots/{robot}/progress", {"json": {"step": 0,
                                                                   "status": "done"}}),
    ("POST", "/v1/rooms/{room}/robots/{robot}/clear", {}),
    ("POST", "/v1/rooms/{room}/robots/{robot}/heartbeat", {}),
    ("POST", "/v1/rooms/{room}/plates", {"json": {"name": "p", "boxes": [[1, 1, 1]]}}),
    ("POST", "/v1/rooms/{room}/tasks/relay", {"json": {"plate": 999, "to": {"at": [1, 1, 1]}}}),
    ("POST", "/v1/rooms/{room}/tasks/relay", {"json": {"plate": 1, "to": {"at": [1, 1]}}}),
    ("POST", "/v1/rooms/{room}/tasks/relay/{task}/advance", {}),
    ("POST", "/v1/rooms/{room}/tasks/relay/{task}/cancel", {}),
    ("DELETE", "/v1/rooms/{room}/tasks/relay/{task}", {}),
    ("GET", "/v1/rooms/{room}/tasks/relay/{task}", {}),
]


@pytest.fixture(scope="module")
def openapi(live) -> dict[str, Any]:  # type: ignore[no-untyped-def]
    with httpx.Client(base_url=live.url, timeout=60) as c:
        return c.get("/openapi.json").json()  # type: ignore[no-any-return]


def declared_schema(doc: dict[str, Any], method: str, path: str, status: int) -> dict[str, Any]:
    op = doc["paths"][path][method.lower()]
    responses = op["responses"]
    assert str(status) in responses, f"{method} {path}: status {status} is not documented"
    content = responses[str(status)].get("content", {})
    assert "application/json" in content, f"{method} {path} {status}: no JSON schema"
    return content["application/json"]["schema"]  # type: ignore[no-any-return]


def test_every_route_is_exercised(openapi: dict[str, Any]) -> None:
    routes = {(m.upper(), p) for p, ops in openapi["paths"].items() for m in ops}
    routes.discard(("GET", "/metrics"))  # Prometheus text, checked below
    assert routes <= {(m, p) for m, p, _ in REQUESTS}


def test_every_route_declares_a_response_model(openapi: dict[str, Any]) -> None:
    for path, ops in openapi["paths"].items():
        for method, op in ops.items():
            ok = op["responses"]["200"]["content"]
            if path == "/metrics":
                assert "text/plain" in ok
                continue
            schema = ok["application/json"]["schema"]
            assert "$ref" in schema, f"{method.upper()} {path}: no response model ({schema})"


@pytest.mark.parametrize(("method", "path", "kwargs"), REQUESTS,
                         ids=[f"{m} {p} {i}" for i, (m, p, _) in enumerate(REQUESTS)])
def test_real_response_matches_openapi(client: httpx.Client, openapi: dict[str, Any],
                                       method: str, path: str, kwargs: dict[str, Any]) -> None:
    url = path.replace("{room}", "openapi").replace("{robot}", "1").replace("{task}", "1")
    r = client.request(method, url, **kwargs)
    assert r.status_code < 500, r.text
    schema = declared_schema(openapi, method, path, r.status_code)
    jsonschema.validate(r.json(), {**schema, "components": openapi["components"]},
                        cls=jsonschema.Draft202012Validator)


def test_a_wrong_body_fails_the_check(openapi: dict[str, Any]) -> None:
    """The schemas are strict enough to catch a wrong body (the test above can fail)."""
    schema = {**declared_schema(openapi, "POST", "/v1/path", 200),
              "components": openapi["components"]}
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({"status": "found"}, schema, cls=jsonschema.Draft202012Validator)


def test_metrics_is_text(client: httpx.Client) -> None:
    r = client.get("/metrics")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/plain")
