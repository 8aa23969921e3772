"""The relay's legs (:mod:`roombots.room.relay`): a :class:`LegVariant` (the hand-over a
standing metamodule can do, plate from a ``pick`` spot to a ``put`` spot in its root frame)
and its :class:`LegTemplate`: the hand-over program of report 2.5 synthesised once (IK, cloud
kernel), run by the program runner against the floor, its moves with their exact clouds
(metamodule and held plate), the grab and the release, all in the root frame; the default
templates are stored (:mod:`roombots.room.relay_templates`) and checked against their
synthesis by a test. Pure: no I/O."""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from roombots import model
from roombots.clouds.api import DEFAULT_CLOUD, Attachment, compute_clouds
from roombots.model.constants import Connection, FloatArray, IntArray
from roombots.programs.handover import HandoverSettings, handover_program
from roombots.programs.instructions import parse_program
from roombots.programs.plates import PLATE_SIDE, PLATE_THICKNESS, plate_boxes, plate_on_floor
from roombots.programs.runner import ProgramSettings, run_program

Spot = tuple[float, float, float]
"""Where a plate lies: the box under which it lies on the floor (box units, halves allowed)."""


@dataclass(frozen=True)
class LegVariant:
    """A hand-over a standing metamodule can do: the plate from ``pick`` to ``put`` (box units
    of its root frame; z = 0: on the floor its root stands on)."""

    pick: Spot
    put: Spot


DEFAULT_VARIANTS: tuple[LegVariant, ...] = (
    LegVariant((2.0, 0.0, 0.0), (0.0, 2.5, 0.0)),
    LegVariant((2.5, 0.0, 0.0), (0.0, 2.5, 0.0)),
)
"""The hand-overs found feasible by the synthesiser (pick on a whole box -> put on a half
box, and half -> half). Many other pairs were tried and are not (docs/fleet.md)."""




@dataclass(frozen=True)
class TemplateStep:
    """One step of a leg in the root frame: a move (``q_from`` -> ``q_to``, rad, its cloud
    (M, 3), metamodule and held plate), or a ``grab`` / ``release`` (no motion)."""

    kind: str
    line: int
    instruction: str
    phase: str
    q_from: FloatArray
    q_to: FloatArray
    duration_s: float
    cloud: IntArray
    """Boxes swept (root frame), shape (M, 3); empty for a grab or a release."""
    after: IntArray
    """Boxes of the robot after the step (its static cloud there, a held plate included),
    shape (A, 3), root frame."""
    holding: bool
    """Whether the robot holds the plate after the step."""


@dataclass(frozen=True)
class LegTemplate:
    variant: LegVariant
    connection: Connection
    program: str
    steps: tuple[TemplateStep, ...]
    pick_boxes: IntArray
    """The boxes of the plate lying at ``pick`` (root frame), (P, 3)."""
    put_boxes: IntArray
    duration_s: float


def _static_boxes(q: FloatArray, conn: Connection, holding: bool) -> IntArray:
    t = PLATE_THICKNESS
    plate = (Attachment(model.END_CONNECTOR_INDEX, (t / 2, PLATE_SIDE / 2, PLATE_SIDE / 2),
                        (t / 2, 0.0, 0.0)),)
    (c,) = compute_clouds(q[None], q[None], conn, attachments=plate if holding else ())
    return np.asarray(c.boxes, dtype=np.int64).reshape(-1, 3)


def _handover_settings(variant: LegVariant, conn: Connection, plate_method: str
                       ) -> HandoverSettings:
    return HandoverSettings(pick_box=variant.pick, put_boxes=(variant.put,), connection=conn,
                            method=plate_method)


def template_key(variant: LegVariant, connection: Connection | str = Connection.SRS,
                 plate_method: str = "vc") -> str:
    """The key of a stored leg template: a hash of every input of its synthesis (the model's
    constants, the default cloud settings, the hand-over's and the runner's settings), so a
    change of any of them misses the store and synthesises again."""
    conn = Connection.parse(connection)
    blob = "|".join((model.model_hash(), repr(DEFAULT_CLOUD),
                     repr(_handover_settings(variant, conn, plate_method)),
                     repr(ProgramSettings(plate_method=plate_method))))  # type: ignore[arg-type]
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def template_to_json(tpl: LegTemplate) -> dict[str, Any]:
    """A leg template as plain data (exact: floats round-trip, boxes as int lists)."""
    return {"pick": list(tpl.variant.pick), "put": list(tpl.variant.put),
            "connection": tpl.connection.value, "program": tpl.program,
            "duration_s": float(tpl.duration_s),
            "pick_boxes": tpl.pick_boxes.tolist(), "put_boxes": tpl.put_boxes.tolist(),
            "steps": [{"kind": st.kind, "line": st.line, "instruction": st.instruction,
                       "phase": st.phase, "q_from": st.q_from.tolist(),
                       "q_to": st.q_to.tolist(), "duration_s": float(st.duration_s),
                       "cloud": st.cloud.tolist(), "after": st.after.tolist(),
                       "holding": st.holding} for st in tpl.steps]}


def _boxes(v: Any) -> IntArray:
    return np.asarray(v, dtype=np.int64).reshape(-1, 3)


def template_from_json(data: Mapping[str, Any]) -> LegTemplate:
    """The inverse of :func:`template_to_json`."""
    steps = tuple(TemplateStep(st["kind"], int(st["line"]), st["instruction"], st["phase"],
                               np.asarray(st["q_from"], dtype=np.float64),
                               np.asarray(st["q_to"], dtype=np.float64),
                               float(st["duration_s"]), _boxes(st["cloud"]),
                               _boxes(st["after"]), bool(st["holding"]))
                  for st in data["steps"])
    variant = LegVariant(tuple(float(x) for x in data["pick"]),  # type: ignore[arg-type]
                         tuple(float(x) for x in data["put"]))  # type: ignore[arg-type]
    return LegTemplate(variant, Connection.parse(data["connection"]), data["program"], steps,
                       _boxes(data["pick_boxes"]), _boxes(data["put_boxes"]),
                       float(data["duration_s"]))


def template_store_source(templates: Sequence[LegTemplate], plate_method: str = "vc") -> str:
    """The text of ``roombots/room/relay_templates.py`` holding ``templates`` (each under its
    :func:`template_key`). The package does no I/O; regenerate the file with::

        python -c "from roombots.room.relay_legs import *; print(template_store_source(
            [synthesise_leg_template(v) for v in DEFAULT_VARIANTS]), end='')" \\
            > roombots/room/relay_templates.py
    """
    body = {template_key(t.variant, t.connection, plate_method): template_to_json(t)
            for t in templates}
    return ('"""The default relay leg templates, synthesised once (``roombots.room.relay.'
            'synthesise_leg_template``)\nand stored as data: the first relay of a process '
            'needs no synthesis. Generated by\n``template_store_source``; '
            '``tests/roombots/room/test_relay_templates.py`` recomputes and compares."""\n'
            "# ruff: noqa: E501\n\nfrom typing import Any, Final\n\nTEMPLATES: Final[dict[str, "
            f"dict[str, Any]]] = {body!r}\n")


def _stored_template(variant: LegVariant, conn: Connection, plate_method: str
                     ) -> LegTemplate | None:
    from roombots.room.relay_templates import TEMPLATES  # data only: no import circle

    data = TEMPLATES.get(template_key(variant, conn, plate_method))
    if data is None:
        return None
    tpl = template_from_json(data)
    return tpl if tpl.variant == variant and tpl.connection == conn else None


@lru_cache(maxsize=16)
def leg_template(variant: LegVariant, connection: Connection | str = Connection.SRS,
                 plate_method: str = "vc") -> LegTemplate:
    """The leg of ``variant`` in the root frame: the stored one (``relay_templates``, when
    its :func:`template_key` matches) or :func:`synthesise_leg_template`; cached per
    process."""
    conn = Connection.parse(connection)
    stored = _stored_template(variant, conn, plate_method)
    return stored if stored is not None else synthesise_leg_template(variant, conn,
                                                                     plate_method)


def synthesise_leg_template(variant: LegVariant, connection: Connection | str = Connection.SRS,
                            plate_method: str = "vc") -> LegTemplate:
    """The leg of ``variant`` in the root frame: the hand-over program synthesised for it,
    run by the program runner (which must find it clean), as steps. ``ValueError`` when the
    variant is not feasible. Slow (about 5 s a variant): :func:`leg_template` reads the
    stored ones."""
    conn = Connection.parse(connection)
    h = handover_program(_handover_settings(variant, conn, plate_method))
    if h.issues:
        raise ValueError(f"variant: the hand-over {variant} is not clean: {h.issues[0]}")
    run = run_program(parse_program(h.program), conn,
                      ProgramSettings(plate_method=plate_method))  # type: ignore[arg-type]
    if run.issues:
        raise ValueError(f"variant: the runner finds {run.issues[0].kind} in the hand-over "
                         f"{variant}: {run.issues[0].message}")
    items: list[tuple[float, int, Any]] = []
    for m in run.moves:
        items.append((round(m.t_start, 9), 1, m))
    for e in run.plate_events:
        if e.action in ("grab", "release"):
            items.append((round(e.time_s, 9), 0, e))
    items.sort(key=lambda x: (x[0], x[1]))
    steps: list[TemplateStep] = []
    holding = False
    q = np.zeros(6)
    none = np.zeros((0, 3), dtype=np.int64)
    for _, _, it in items:
        if hasattr(it, "action"):
            holding = it.action == "grab"
            steps.append(TemplateStep(it.action, it.line, it.action, "", q, q, 0.0, none,
                                      _static_boxes(q, conn, holding), holding))
            continue
        assert it.cloud is not None
        q = np.asarray(it.q_to, dtype=np.float64)
        steps.append(TemplateStep("move", it.line, it.instruction, it.phase,
                                  np.asarray(it.q_from, dtype=np.float64), q,
                                  float(it.duration_s),
                                  np.asarray(it.cloud.boxes, dtype=np.int64).reshape(-1, 3),
                                  _static_boxes(q, conn, holding), holding))
    if holding or np.abs(q).max() > 1e-9:
        raise ValueError(f"variant: the hand-over {variant} does not end at home, released")
    return LegTemplate(variant, conn, h.program, tuple(steps),
                       plate_boxes(plate_on_floor(variant.pick)),
                       plate_boxes(plate_on_floor(variant.put)), run.duration_s)
