"""The report's optimisers: brute force (with and without EETL), incremental, alternative."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roombots import model
from roombots.clouds.algebra import cloud_distance, size
from roombots.clouds.api import compute_cloud
from roombots.clouds.eetl import path_eetl
from roombots.clouds.optimisers import (
    SEARCH_GRID,
    AlternativeSettings,
    BruteForceSettings,
    IncrementalSettings,
    LegCache,
    SearchStatus,
    alternative,
    brute_force,
    direct,
    grid_positions,
    incremental,
    u_shape,
    unwrapped_path,
)
from roombots.model.shapes import shape_table

A = model.rad_from_move([0, 0, 0, 0, 0, 0])
B = model.rad_from_move([0, 0, 1, 1, 0, 0])


@pytest.fixture(scope="module")
def cache() -> LegCache:
    return LegCache("SRS")


def _set(boxes: np.ndarray) -> set[tuple[int, ...]]:
    return {tuple(int(v) for v in b) for b in boxes}


def test_grid_positions() -> None:
    pos = grid_positions(3, 0.7)
    assert pos.shape == (3**5, 6)
    assert (pos[:, 5] == 0.7).all()
    assert len(np.unique(pos[:, :5].round(9), axis=0)) == 3**5
    np.testing.assert_allclose(np.unique(pos[:, 0]), [0, 2 * math.pi / 3, 4 * math.pi / 3])


def test_unwrapped_path_turns_by_at_most_pi() -> None:
    w = np.array([[0.0] * 6, [3.0, -3.0, 6.0, 0.1, -6.2, 1.0], [-3.0] * 6])
    p = unwrapped_path(w)
    assert (np.abs(np.diff(p, axis=0)) <= math.pi + 1e-12).all()
    np.testing.assert_allclose(model.wrap_angle(p - w), 0, atol=1e-12)


def test_leg_cache_is_periodic_and_caches(cache: LegCache) -> None:
    w1 = cache.words(A[None], B[None])
    n = cache.clouds_computed
    w2 = cache.words((A + 2 * math.pi)[None], (B + 2 * math.pi)[None])
    assert cache.clouds_computed == n  # same leg modulo 2π: from the cache
    np.testing.assert_array_equal(w1, w2)
    np.testing.assert_array_equal(
        w1[0], compute_cloud(np.stack([A, B]), "SRS").words(SEARCH_GRID))


def test_direct(cache: LegCache) -> None:
    r = direct(A, B, cache)
    assert r.size == r.direct_size == compute_cloud(np.stack([A, B]), "SRS").size
    assert r.status is SearchStatus.DIRECT_BEST
    assert r.eetl_m == pytest.approx(path_eetl(np.stack([A, B]), "SRS"))


def test_brute_force_without_eetl_finds_the_smallest_candidate(cache: LegCache) -> None:
    r, cands = brute_force(A, B, cache, BruteForceSettings(n_angle=2, use_eetl=False,
                                                           keep_candidates=True))
    assert cands is not None and len(cands.words) == 2**5
    sizes = size(cands.words)
    assert r.size == sizes.min() and r.paths_evaluated == 32
    # the result's cloud is the product's cloud of the path it returns
    assert _set(r.boxes()) == _set(compute_cloud(r.path, "SRS").boxes)
    assert len(r.path) == 3 and np.allclose(r.path[0], A)
    np.testing.assert_allclose(model.wrap_angle(r.path[-1] - B), 0, atol=1e-12)
    # a candidate's stored cloud matches the product's cloud of its path
    k = 17
    path = unwrapped_path(np.stack([A, cands.inter[k, 0], B]))
    assert int(sizes[k]) == compute_cloud(path, "SRS").size


def test_brute_force_with_eetl_takes_the_shortest_trajectory(cache: LegCache) -> None:
    r, cands = brute_force(A, B, cache, BruteForceSettings(n_angle=2, use_eetl=True))
    assert cands is None
    pos = grid_positions(2, float(B[5]))
    lengths = [path_eetl(unwrapped_path(np.stack([A, p, B])), "SRS") for p in pos]
    assert r.eetl_m == pytest.approx(min(lengths), rel=1e-9)
    assert r.clouds_computed <= 2  # only the chosen path's legs


def test_brute_force_two_intermediates_with_eetl(cache: LegCache) -> None:
    r, _ = brute_force(A, B, cache, BruteForceSettings(n_inter=2, n_angle=2))
    assert len(r.path) == 4 and r.paths_evaluated == 32 * 32
    # no candidate path is shorter (check a sample)
    rng = np.random.default_rng(0)
    pos = grid_positions(2, float(B[5]))
    for i, j in rng.integers(0, 32, (20, 2)):
        assert path_eetl(unwrapped_path(np.stack([A, pos[i], pos[j], B])), "SRS") >= (
            r.eetl_m - 1e-9)


def test_incremental_never_grows_the_start_cloud(cache: LegCache) -> None:
    s = IncrementalSettings(n_angle=2, max_iteration=6)
    r = incremental(A, B, cache, s)
    u = u_shape("SRS", A, B)
    u[5] = B[5]
    start_size = compute_cloud(unwrapped_path(np.stack([A, u, B])), "SRS").size
    assert r.size <= start_size
    assert r.paths_evaluated == 2 * s.n_angle * s.max_iteration  # report's formula (6)
    assert _set(r.boxes()) == _set(compute_cloud(r.path, "SRS").boxes)
    assert r.status in (SearchStatus.IMPROVED, SearchStatus.DIRECT_BEST)
    assert (r.status is SearchStatus.IMPROVED) == (r.size < r.direct_size)


def test_u_shape_is_a_u() -> None:
    t = shape_table("SRS")
    u = u_shape("SRS", A, B)
    assert t.kinds[t.index_of(model.move_from_rad(u).round())] == "U"


def test_alternative_by_cloud_distance(cache: LegCache) -> None:
    best, alt = alternative(A, B, cache, n_angle=2)
    _, cands = brute_force(A, B, cache, BruteForceSettings(n_angle=2, use_eetl=False,
                                                           keep_candidates=True))
    assert cands is not None
    best_boxes = SEARCH_GRID.boxes_from_words(best.words)
    dists = [cloud_distance(SEARCH_GRID.boxes_from_words(w), best_boxes) for w in cands.words]
    assert alt.distance == pytest.approx(max(dists))
    assert alt.shared_boxes == len(_set(best_boxes) & _set(SEARCH_GRID.boxes_from_words(alt.words)))
    assert alt.distance > 0


def test_alternative_by_trajectory_distance(cache: LegCache) -> None:
    _best, alt = alternative(A, B, cache, n_angle=2,
                            settings=AlternativeSettings(by="trajectory", pool=5))
    assert alt.distance > 0
    assert alt.size == compute_cloud(alt.path, "SRS").size


def test_settings_are_checked() -> None:
    with pytest.raises(ValueError, match="n_inter"):
        BruteForceSettings(n_inter=3)
    with pytest.raises(ValueError, match="n_servo"):
        IncrementalSettings(n_servo=4)
    with pytest.raises(ValueError, match="by"):
        AlternativeSettings(by="nope")
    with pytest.raises(ValueError, match="expected shape"):
        direct(np.zeros(5), B, LegCache("SRS"))
