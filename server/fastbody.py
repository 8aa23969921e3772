"""Fast validated decoding of the hot request bodies (``CheckIn``, ``PathIn``) with msgspec.

The pydantic models of :mod:`server.schemas` stay the contract (the OpenAPI schema, the
validation errors, every other route). The msgspec ``Struct`` below mirror them field by
field, with the same bounds, and are used only to decide fast that a body is valid: a body
that a mirror accepts is one the pydantic model accepts, with the same values (the tests
check both on valid and invalid bodies). :func:`decode` returns the pydantic model built
from the decoded values, or ``None`` for anything else (malformed JSON, a bound broken, an
unknown or duplicated field, a value pydantic would coerce such as ``"1.5"`` for a float):
the request then goes through FastAPI, which gives the exact error or result as before.
So a mirror may be stricter than its model, never looser.

Why: for a /v1/check body, pydantic's ``model_validate_json`` costs ~50 µs on this machine
and ``json.loads`` + ``model_validate`` (what FastAPI does) ~80 µs; ``msgspec`` decodes and
checks it in ~11 µs (``benchmarks/server.py``, docs/results/server.md).

A mirror whose fields differ from its model's (a field added to ``CheckIn`` but not here)
is refused by :func:`mirrors_match`, and :data:`DECODERS` then leaves that model out (its
route takes the FastAPI path): a change of the schema cannot silently bypass validation.
"""

from __future__ import annotations

from collections.abc import Callable
from enum import Enum
from typing import Annotated, Any, Literal, TypeVar

import msgspec
from msgspec import UNSET, Meta, UnsetType
from pydantic import BaseModel

from roombots.model.constants import Connection
from server.schemas import CheckIn, Occupancy, PathIn

M = TypeVar("M", bound=BaseModel)

JointValue = Annotated[float, Meta(ge=-1.0e4, le=1.0e4)]
"""As ``schemas.JointValue`` (JSON has no NaN or infinity; 1e999 is inf and fails ``le``)."""
JointVector = Annotated[list[JointValue], Meta(min_length=6, max_length=6)]
Coordinate = Annotated[int, Meta(ge=-(2**31), le=2**31)]
Box = Annotated[list[Coordinate], Meta(min_length=3, max_length=3)]


class _Strict(msgspec.Struct, forbid_unknown_fields=True):
    """Unknown fields are an error (``extra="forbid"``); an absent field stays ``UNSET``
    so that the model is built with the same ``model_fields_set``."""


class OccupancyBody(_Strict):
    boxes: Annotated[list[Box], Meta(max_length=100_000)] | UnsetType | None = UNSET
    bits: Annotated[str, Meta(max_length=100_000)] | UnsetType | None = UNSET


class CheckBody(_Strict):
    occupancy: OccupancyBody
    connection: Connection | UnsetType = UNSET
    units: Literal["move", "rad"] | UnsetType = UNSET
    from_: JointVector | UnsetType | None = msgspec.field(default=UNSET, name="from")
    to: JointVector | UnsetType | None = UNSET
    path: Annotated[list[JointVector], Meta(min_length=2, max_length=1024)] | UnsetType | \
        None = UNSET


class PathBody(_Strict):
    occupancy: OccupancyBody
    start: JointVector
    goal: JointVector
    connection: Connection | UnsetType = UNSET
    units: Literal["move", "rad"] | UnsetType = UNSET
    cost: Literal["time", "volume", "hops"] | UnsetType = UNSET
    algorithm: Literal["astar", "report"] | UnsetType = UNSET
    resolution: Literal["roadmap", "fine", "auto"] | UnsetType = UNSET


def _given(struct: msgspec.Struct) -> dict[str, Any]:
    """The fields of ``struct`` that the body gave (python names)."""
    return {f: v for f in struct.__struct_fields__
            if (v := getattr(struct, f)) is not UNSET}


_IMMUTABLE = (type(None), bool, int, float, str, Enum)


def _defaults(model: type[BaseModel]) -> dict[str, Any]:
    """The defaults of ``model``'s optional fields (all immutable: shared, not copied)."""
    out = {name: f.get_default() for name, f in model.model_fields.items()
           if not f.is_required()}
    assert all(isinstance(v, _IMMUTABLE) for v in out.values()), model
    return out


_DEFAULTS: dict[type[BaseModel], dict[str, Any]] = {
    m: _defaults(m) for m in (Occupancy, CheckIn, PathIn)}


def _construct(model: type[M], given: dict[str, Any]) -> M:
    """``model`` from values already validated, with the defaults of the fields not given
    (``model_construct`` with every value passed: it then skips resolving defaults)."""
    return model.model_construct(_fields_set=set(given), **{**_DEFAULTS[model], **given})


def _occupancy(o: OccupancyBody) -> Occupancy | None:
    # Occupancy's model validator: exactly one of boxes or bits.
    if (o.boxes is None or o.boxes is UNSET) == (o.bits is None or o.bits is UNSET):
        return None
    return _construct(Occupancy, _given(o))


def _check(c: CheckBody) -> CheckIn | None:
    occ = _occupancy(c.occupancy)
    if occ is None:
        return None
    fields = _given(c)
    # CheckIn's model validator: 'from' and 'to', or 'path', not both.
    move = fields.get("from_") is not None or fields.get("to") is not None
    path = fields.get("path")
    if (move and path is not None) or (
            path is None and (fields.get("from_") is None or fields.get("to") is None)):
        return None
    fields["occupancy"] = occ
    return _construct(CheckIn, fields)


def _path(p: PathBody) -> PathIn | None:
    occ = _occupancy(p.occupancy)
    if occ is None:
        return None
    fields = _given(p)
    fields["occupancy"] = occ
    return _construct(PathIn, fields)


def _wire_names(struct: type[msgspec.Struct]) -> set[str]:
    return set(struct.__struct_encode_fields__)


def _model_names(model: type[BaseModel]) -> set[str]:
    return {f.alias or name for name, f in model.model_fields.items()}


def mirrors_match(model: type[BaseModel], struct: type[msgspec.Struct]) -> bool:
    """Whether ``struct`` has exactly the JSON field names of ``model`` (and, for the nested
    occupancy, of :class:`Occupancy`)."""
    return (_wire_names(struct) == _model_names(model)
            and _wire_names(OccupancyBody) == _model_names(Occupancy))


class Decoder:
    """``decoder(body bytes) -> model or None`` for one hot request model."""

    def __init__(self, struct: type[msgspec.Struct],
                 build: Callable[[Any], BaseModel | None]) -> None:
        self._decoder = msgspec.json.Decoder(struct)
        self._build = build

    def __call__(self, body: bytes) -> BaseModel | None:
        try:
            decoded = self._decoder.decode(body)
        except msgspec.DecodeError:  # also ValidationError (a subclass)
            return None
        return self._build(decoded)


DECODERS: dict[type[BaseModel], Decoder] = {
    model: Decoder(struct, build)
    for model, struct, build in ((CheckIn, CheckBody, _check), (PathIn, PathBody, _path))
    if mirrors_match(model, struct)
}
"""Fast decoders by request model; a model whose mirror no longer matches is left out."""


def decode(model: type[BaseModel], body: bytes) -> BaseModel | None:
    """``body`` as ``model`` if the fast decoder accepts it, else ``None`` (see above)."""
    dec = DECODERS.get(model)
    return None if dec is None else dec(body)
