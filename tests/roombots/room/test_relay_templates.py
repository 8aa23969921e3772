"""The stored relay leg templates (``roombots/room/relay_templates.py``) are what the
synthesis computes now: each default variant is synthesised again and compared exactly (its
program, every step's joints, durations and clouds); ``leg_template`` serves the stored one,
and a key that does not match (another plate method) is not served from the store."""

from __future__ import annotations

from roombots.model.constants import Connection
from roombots.room.relay_legs import (
    DEFAULT_VARIANTS,
    LegVariant,
    _stored_template,
    leg_template,
    synthesise_leg_template,
    template_from_json,
    template_key,
    template_store_source,
    template_to_json,
)
from roombots.room.relay_templates import TEMPLATES


def test_stored_templates_match_a_fresh_synthesis() -> None:
    fresh = [synthesise_leg_template(v) for v in DEFAULT_VARIANTS]
    assert set(TEMPLATES) == {template_key(v) for v in DEFAULT_VARIANTS}
    for v, tpl in zip(DEFAULT_VARIANTS, fresh, strict=True):
        assert TEMPLATES[template_key(v)] == template_to_json(tpl), (
            f"{v}: the stored template is stale; regenerate roombots/room/relay_templates.py "
            "(template_store_source's docstring says how)")
        assert template_to_json(leg_template(v)) == template_to_json(tpl)
        assert template_to_json(template_from_json(template_to_json(tpl))) == \
            template_to_json(tpl)
    # The file is exactly what the generator writes.
    import roombots.room.relay_templates as mod

    with open(mod.__file__, encoding="utf-8") as f:
        assert f.read() == template_store_source(fresh)


def test_store_is_keyed_by_its_inputs() -> None:
    v = DEFAULT_VARIANTS[0]
    assert _stored_template(v, Connection.SRS, "vc") is not None
    assert template_key(v, "SRS", "vc") != template_key(v, "SRS", "line")
    assert _stored_template(v, Connection.SRS, "line") is None
    other = LegVariant((3.0, 0.0, 0.0), (0.0, 2.5, 0.0))
    assert _stored_template(other, Connection.SRS, "vc") is None
    tpl = _stored_template(v, Connection.SRS, "vc")
    assert tpl is not None and tpl.variant == v and tpl.steps[0].cloud.shape[1] == 3
