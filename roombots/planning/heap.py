"""A binary min-heap of (key, node) in two preallocated arrays, for the compiled searches
(the roadmap's A*, the walk's local Dijkstra and goal bound). No allocation: the caller owns
``keys`` (float64) and ``nodes`` (int64), long enough for every push of one search."""

from __future__ import annotations

import numba

from roombots._jit import NO_NRT
from roombots.model.constants import FloatArray, IntArray


@numba.njit(cache=True, nogil=True, **NO_NRT)
def heap_push(keys: FloatArray, nodes: IntArray, size: int, key: float, node: int) -> int:
    """Add (``key``, ``node``) to the heap of ``size`` items; returns the new size."""
    i = size
    keys[i] = key
    nodes[i] = node
    while i > 0:
        parent = (i - 1) >> 1
        if keys[parent] <= keys[i]:
            break
        keys[parent], keys[i] = keys[i], keys[parent]
        nodes[parent], nodes[i] = nodes[i], nodes[parent]
        i = parent
    return size + 1


@numba.njit(cache=True, nogil=True, **NO_NRT)
def heap_pop(keys: FloatArray, nodes: IntArray, size: int) -> int:
    """Move the last item to the root and sift it down; returns the new size (the popped
    item must be read from index 0 before the call)."""
    size -= 1
    keys[0] = keys[size]
    nodes[0] = nodes[size]
    i = 0
    while True:
        left = 2 * i + 1
        if left >= size:
            break
        child = left
        right = left + 1
        if right < size and keys[right] < keys[left]:
            child = right
        if keys[i] <= keys[child]:
            break
        keys[child], keys[i] = keys[i], keys[child]
        nodes[child], nodes[i] = nodes[i], nodes[child]
        i = child
    return size


__all__ = ["heap_pop", "heap_push"]
