"""Forward kinematics against the independent test vectors of shared/vectors/fk.json."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from roombots.model.kinematics import forward_kinematics

CASES = json.loads((Path(__file__).parents[2] / "data" / "fk.json").read_text())["cases"]


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c['connection']}-{c['q'][:3]}")
def test_fk_matches_independent_vectors(case: dict) -> None:
    fk = forward_kinematics(np.array(case["q"]), case["connection"])
    np.testing.assert_allclose(fk.element_centres_root[0], case["element_centres"], atol=1e-9)
    end = case["end_connector"]
    np.testing.assert_allclose(fk.end_position_root[0], end["position"], atol=1e-9)
    np.testing.assert_allclose(fk.end_normal_root[0], end["normal"], atol=1e-9)
    np.testing.assert_allclose(fk.end2root[0], end["rotation"], atol=1e-9)


def test_vectors_cover_all_connections() -> None:
    assert {c["connection"] for c in CASES} == {"PAR", "SRZ", "PER", "SRS"}
    assert len(CASES) == 32
