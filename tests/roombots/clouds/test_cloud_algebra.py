"""Cloud algebra on bitsets against Python sets."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from roombots.clouds import algebra as ca
from roombots.model.grid import Grid

GRID = Grid.centred((4, 4, 3))


def _random_boxes(rng: np.random.Generator, n: int) -> np.ndarray:
    lo, hi = np.array(GRID.lo), np.array(GRID.hi)
    return np.unique(rng.integers(lo, hi + 1, size=(n, 3)), axis=0)


def _set(boxes: np.ndarray) -> set[tuple[int, ...]]:
    return {tuple(int(v) for v in b) for b in boxes}


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 80), st.integers(1, 80))
def test_set_operations_match_python_sets(seed: int, na: int, nb: int) -> None:
    rng = np.random.default_rng(seed)
    a, b = _random_boxes(rng, na), _random_boxes(rng, nb)
    wa, wb = GRID.words_from_boxes(a), GRID.words_from_boxes(b)
    sa, sb = _set(a), _set(b)
    assert _set(GRID.boxes_from_words(ca.union(wa, wb))) == sa | sb
    assert _set(GRID.boxes_from_words(ca.intersection(wa, wb))) == sa & sb
    assert _set(GRID.boxes_from_words(ca.difference(wa, wb))) == sa - sb
    assert int(ca.size(wa)) == len(sa)
    assert bool(ca.collides(wa, wb)) == bool(sa & sb)
    assert _set(ca.colliding_boxes(wa, wb, GRID)) == sa & sb


def test_batched_operations() -> None:
    rng = np.random.default_rng(3)
    clouds = [_random_boxes(rng, int(n)) for n in rng.integers(1, 40, 50)]
    words = np.stack([GRID.words_from_boxes(c) for c in clouds])
    occ_boxes = _random_boxes(rng, 15)
    occ = GRID.words_from_boxes(occ_boxes)
    so = _set(occ_boxes)
    np.testing.assert_array_equal(ca.size(words), [len(_set(c)) for c in clouds])
    np.testing.assert_array_equal(ca.collides(words, occ), [bool(_set(c) & so) for c in clouds])
    assert ca.collides(words, occ).any() and not ca.collides(words, occ).all()
    u = set().union(*(_set(c) for c in clouds))
    assert _set(GRID.boxes_from_words(ca.union_all(words))) == u
    inter = set.intersection(*(_set(c) for c in clouds[:2]))
    assert _set(GRID.boxes_from_words(ca.intersection_all(words[:2]))) == inter
    batch_union = ca.union(words, occ)
    assert _set(GRID.boxes_from_words(batch_union[7])) == _set(clouds[7]) | so


def test_bad_input_says_what_was_expected() -> None:
    w = GRID.words_from_boxes([[0, 0, 0]])
    with pytest.raises(ValueError, match="same number of words"):
        ca.union(w, w[:-1])
    with pytest.raises(ValueError, match="uint64"):
        ca.collides(w.astype(np.int64), w)
    with pytest.raises(ValueError, match="at least one box"):
        ca.cloud_distance(np.zeros((0, 3)), [[0, 0, 0]])


def test_cloud_distance_of_report() -> None:
    a = np.array([[0, 0, 0], [0, 0, 1]])
    assert ca.cloud_distance(a, a) == 0.0
    assert ca.cloud_distance(a[:1], a) == 0.0  # A ⊆ B
    b = np.array([[3, 0, 0]])
    assert ca.cloud_distance(a, b) == pytest.approx((3 + np.sqrt(10)) / 2)
    # not symmetric
    c = np.array([[0, 0, 0], [5, 0, 0]])
    assert ca.cloud_distance(a[:1], c) == 0.0
    assert ca.cloud_distance(c, a[:1]) == pytest.approx(2.5)


def test_batched_cloud_distances_match_the_direct_formula() -> None:
    rng = np.random.default_rng(4)
    clouds = [_random_boxes(rng, int(n)) for n in rng.integers(1, 30, 20)]
    words = np.stack([GRID.words_from_boxes(c) for c in clouds])
    best = _random_boxes(rng, 10)
    got = ca.cloud_distances(words, GRID.words_from_boxes(best), GRID)
    expected = [ca.cloud_distance(c, best) for c in clouds]
    np.testing.assert_allclose(got, expected, rtol=1e-12)
