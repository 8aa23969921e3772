"""The product's clouds against the independent reference (``reference_cloud.py`` beside it).

Moves (>= 500): every single-joint ±1 step from 20 seeded shape positions (spread
over the four connection types), plus random moves between random joint vectors.
Conservative: the product contains every box that a sampled point of the real solid
enters by more than 1 mm. Tight: the product has no box the solid does not come
within accuracy + sampling error of. The false-positive rate against the ideal cloud
is written to benchmarks/out/cloud_reference.json.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from roombots import model
from roombots.clouds.api import Cloud, compute_clouds
from roombots.model.shapes import shape_table
from tests.roombots.clouds.reference_cloud import ReferenceCloud, reference_clouds

ROOT = Path(__file__).resolve().parents[3]
VECTORS = ROOT / "tests" / "data" / "clouds.json"
OUT = ROOT / "benchmarks" / "out" / "cloud_reference.json"

N_SHAPES = 20
N_RANDOM_NEAR = 240
N_RANDOM_FAR = 30


def _set(boxes: np.ndarray) -> set[tuple[int, int, int]]:
    return {(int(a), int(b), int(c)) for a, b, c in np.asarray(boxes).reshape(-1, 3)}


@dataclass
class Comparison:
    labels: list[str]
    product: list[Cloud]
    reference: list[ReferenceCloud]
    product_s: float
    reference_s: float


def _moves() -> list[tuple[str, str, np.ndarray, np.ndarray]]:
    """(label, connection, q_from, q_to) of every compared move (rad)."""
    rng = np.random.default_rng(20240603)
    conns = list(model.Connection)
    moves = []
    picks = rng.choice(1296, N_SHAPES, replace=False)
    for n, idx in enumerate(picks):
        conn = conns[n % 4]
        q0 = shape_table(conn).q_rad[idx]
        for j in range(6):
            for sign in (-1, 1):
                q1 = q0.copy()
                q1[j] += sign * model.MOVE_UNIT[j]
                moves.append((f"shape {idx} {conn} joint {j} {sign:+d}", conn.value, q0, q1))
    for n in range(N_RANDOM_NEAR):
        q0 = rng.uniform(-np.pi, np.pi, 6)
        q1 = q0 + rng.uniform(-1.0, 1.0, 6)
        moves.append((f"random near {n}", conns[n % 4].value, q0, q1))
    for n in range(N_RANDOM_FAR):
        q0 = rng.uniform(-np.pi, np.pi, 6)
        q1 = q0 + model.wrap_angle(rng.uniform(-np.pi, np.pi, 6) - q0)
        moves.append((f"random far {n}", conns[n % 4].value, q0, q1))
    return moves


@pytest.fixture(scope="module")
def comparison() -> Comparison:
    moves = _moves()
    labels = [m[0] for m in moves]
    product: list[Cloud | None] = [None] * len(moves)
    reference: list[ReferenceCloud | None] = [None] * len(moves)
    t_prod = t_ref = 0.0
    for conn in model.Connection:
        idx = [i for i, m in enumerate(moves) if m[1] == conn.value]
        a = np.array([moves[i][2] for i in idx])
        b = np.array([moves[i][3] for i in idx])
        t0 = time.perf_counter()
        clouds = compute_clouds(a, b, conn)
        t1 = time.perf_counter()
        refs = reference_clouds(a, b, conn)
        t2 = time.perf_counter()
        t_prod += t1 - t0
        t_ref += t2 - t1
        for k, i in enumerate(idx):
            product[i] = clouds[k]
            reference[i] = refs[k]
    assert all(p is not None for p in product) and all(r is not None for r in reference)
    return Comparison(labels, product, reference, t_prod, t_ref)  # type: ignore[arg-type]


@pytest.mark.slow
def test_at_least_500_moves(comparison: Comparison) -> None:
    assert len(comparison.labels) >= 500
    assert sum(lb.startswith("shape") for lb in comparison.labels) == N_SHAPES * 12


@pytest.mark.slow
def test_product_is_conservative(comparison: Comparison) -> None:
    missing = []
    for label, prod, ref in zip(comparison.labels, comparison.product, comparison.reference,
                                strict=True):
        lost = _set(ref.surely) - _set(prod.boxes)
        if lost:
            missing.append((label, sorted(lost)))
    assert not missing, f"{len(missing)} moves miss boxes, e.g. {missing[:3]}"


@pytest.mark.slow
def test_product_is_tight(comparison: Comparison) -> None:
    extra = []
    for label, prod, ref in zip(comparison.labels, comparison.product, comparison.reference,
                                strict=True):
        over = _set(prod.boxes) - _set(ref.maybe)
        if over:
            extra.append((label, sorted(over)))
    assert not extra, f"{len(extra)} moves have boxes beyond the accuracy band, e.g. {extra[:3]}"


@pytest.mark.slow
def test_false_positive_rate_is_measured(comparison: Comparison) -> None:
    n_prod = n_fp = n_fp_band = n_ideal = 0
    shallow_missing = []
    for label, prod, ref in zip(comparison.labels, comparison.product, comparison.reference,
                                strict=True):
        p, ideal = _set(prod.boxes), _set(ref.entered)
        n_prod += len(p)
        n_ideal += len(ideal)
        n_fp += len(p - ideal)
        n_fp_band += len(p - _set(ref.maybe))
        for box, depth in zip(ref.entered.tolist(), ref.entered_depth.tolist(), strict=True):
            if tuple(box) not in p:
                shallow_missing.append({"move": label, "box": box, "depth_m": depth})
    rate = n_fp / n_prod
    report = {
        "moves": len(comparison.labels),
        "product_boxes": n_prod,
        "ideal_boxes": n_ideal,
        "false_positives": n_fp,
        "false_positive_rate": rate,
        "beyond_accuracy_band": n_fp_band,
        "ideal_boxes_not_in_product": shallow_missing,
        "sampling_error_m": comparison.reference[0].error,
        "product_s": comparison.product_s,
        "reference_s": comparison.reference_s,
        "ideal": "boxes whose interior a sampled surface point (4 mm spacing, <= 2 mm motion "
                 "between time sub-samples) is in: the exact cloud at tolerance 0, up to sampling",
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(report, indent=1) + "\n")
    print(f"\nfalse-positive rate {100 * rate:.1f}% ({n_fp} of {n_prod} boxes, "
          f"{n_fp_band} beyond the accuracy band) over {len(comparison.labels)} moves")
    assert n_ideal > 0
    assert rate < 0.5, "more than half of the product's boxes are not touched"


def _vector_moves() -> list[dict[str, object]]:
    return json.loads(VECTORS.read_text())["moves"]  # type: ignore[no-any-return]


@pytest.mark.parametrize("move", _vector_moves(), ids=lambda m: f"{m['connection']}-{m['to']}")
def test_product_against_the_vectors(move: dict[str, object]) -> None:
    a = model.rad_from_move(move["from"])
    b = model.rad_from_move(move["to"])
    cloud = compute_clouds(a[None], b[None], str(move["connection"]))[0]
    got = _set(cloud.boxes)
    must = _set(np.array(move["must_contain"]))
    may = _set(np.array(move["may_contain"]))
    assert must <= got, f"missing {sorted(must - got)}"
    assert got <= may, f"beyond may_contain: {sorted(got - may)}"


@pytest.mark.parametrize("move", _vector_moves(), ids=lambda m: f"{m['connection']}-{m['to']}")
def test_reference_against_the_vectors(move: dict[str, object]) -> None:
    # the reference itself agrees with the independent vectors
    a = model.rad_from_move(move["from"])
    b = model.rad_from_move(move["to"])
    ref = reference_clouds(a[None], b[None], str(move["connection"]))[0]
    must = _set(np.array(move["must_contain"]))
    may = _set(np.array(move["may_contain"]))
    assert _set(ref.surely) <= may
    assert must <= _set(ref.maybe)
    assert must <= _set(ref.entered)
    assert _set(ref.surely) <= _set(ref.entered) <= _set(ref.maybe)


def test_reference_static_move_is_the_shape_boxes() -> None:
    # no motion: the metamodule stays in its four element boxes; flat faces on box
    # faces do not enter the neighbours
    t = shape_table("SRS")
    for i in (0, 100, 777):
        q = t.q_rad[i]
        ref = reference_clouds(q[None], q[None], "SRS")[0]
        assert _set(ref.entered) == _set(t.element_boxes[i])
        assert _set(ref.surely) == _set(t.element_boxes[i])
