"""The occupancy grid: boxes centred on the root box, and bitsets over it.

Bit index of box (i, j, k): ``((k - kmin)*ny + (j - jmin))*nx + (i - imin)``,
least significant bit first (DESIGN.md, "Occupancy and cloud encoding").
Bitsets are numpy arrays of uint64 words (word w holds bits 64w .. 64w+63);
on the wire they are hex strings of the little-endian bytes... see
:meth:`Grid.hex_from_words`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import cast

import numpy as np
import numpy.typing as npt

from roombots.model.constants import IntArray

U64 = npt.NDArray[np.uint64]


@dataclass(frozen=True)
class Grid:
    """A grid of ``nx*ny*nz`` boxes from ``lo`` (inclusive), centred on the root box.

    Attributes:
        lo: lowest box (imin, jmin, kmin).
        shape: (nx, ny, nz).
    """

    lo: tuple[int, int, int]
    shape: tuple[int, int, int]

    @classmethod
    def centred(cls, half_extent: tuple[int, int, int]) -> Grid:
        """The grid from ``-h`` to ``+h`` boxes along each axis."""
        hx, hy, hz = (int(v) for v in half_extent)
        if min(hx, hy, hz) < 0:
            raise ValueError(f"half_extent: expected non-negative integers, got {half_extent}")
        return cls((-hx, -hy, -hz), (2 * hx + 1, 2 * hy + 1, 2 * hz + 1))

    @property
    def hi(self) -> tuple[int, int, int]:
        """Highest box (inclusive)."""
        return (self.lo[0] + self.shape[0] - 1, self.lo[1] + self.shape[1] - 1,
                self.lo[2] + self.shape[2] - 1)

    @property
    def n_bits(self) -> int:
        """Number of boxes."""
        return self.shape[0] * self.shape[1] * self.shape[2]

    @property
    def n_words(self) -> int:
        """Number of uint64 words of a bitset."""
        return (self.n_bits + 63) // 64

    @property
    def n_hex(self) -> int:
        """Number of hex digits of a bitset on the wire (whole bytes)."""
        return 2 * ((self.n_bits + 7) // 8)

    # Constant arrays of the grid, built once (numpy's per-call overhead dominates the small
    # arrays of a request; cached_property writes the instance dict, frozen or not).
    @cached_property
    def _lo_array(self) -> IntArray:
        return np.array(self.lo, dtype=np.int64)

    @cached_property
    def _shape_array(self) -> IntArray:
        return np.array(self.shape, dtype=np.int64)

    @cached_property
    def _strides(self) -> IntArray:
        """Bit index of a relative box (i, j, k): ``rel @ _strides``."""
        nx, ny, _ = self.shape
        return np.array([1, nx, nx * ny], dtype=np.int64)

    def _relative(self, boxes: npt.ArrayLike) -> tuple[IntArray, IntArray,
                                                        npt.NDArray[np.bool_]]:
        """(boxes (M, 3) int64, boxes - lo (M, 3), inside (M,))."""
        b = np.asarray(boxes, dtype=np.int64).reshape(-1, 3)
        rel = b - self._lo_array
        inside = cast(npt.NDArray[np.bool_], ((rel >= 0) & (rel < self._shape_array)).all(1))
        return b, rel, inside

    def contains(self, boxes: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """Whether each box (M, 3) lies in the grid, shape (M,)."""
        return self._relative(boxes)[2]

    def bit_index(self, boxes: npt.ArrayLike, name: str = "boxes") -> IntArray:
        """Bit index of each box, shape (M,); a box outside the grid is a ``ValueError``."""
        b, rel, inside = self._relative(boxes)
        if not inside.all():
            bad = b[~inside][0].tolist()
            raise ValueError(
                f"{name}: box {bad} is outside the grid {list(self.lo)}..{list(self.hi)}"
            )
        out: IntArray = rel @ self._strides
        return out

    def inside_index(self, boxes: npt.ArrayLike) -> tuple[IntArray, IntArray]:
        """The boxes (M, 3) that lie in the grid, shape (K, 3) (in their order), and their
        bit indices, shape (K,)."""
        b, rel, inside = self._relative(boxes)
        if not inside.all():
            b, rel = b[inside], rel[inside]
        idx: IntArray = rel @ self._strides
        return b, idx

    def boxes_from_index(self, idx: npt.ArrayLike) -> IntArray:
        """Boxes (M, 3) of bit indices (M,)."""
        i = np.asarray(idx, dtype=np.int64)
        nx, ny, _ = self.shape
        out = np.stack([i % nx, (i // nx) % ny, i // (nx * ny)], axis=1)
        return out + np.array(self.lo)

    def words_from_boxes(self, boxes: npt.ArrayLike, name: str = "boxes") -> U64:
        """Bitset (n_words,) uint64 of a set of boxes."""
        idx = self.bit_index(boxes, name)
        bits = np.zeros(self.n_words * 64, dtype=np.uint8)
        bits[idx] = 1
        return np.packbits(bits, bitorder="little").view(np.uint64).copy()

    def words_from_box_list(self, boxes: Sequence[Sequence[int]], name: str = "boxes") -> U64:
        """:meth:`words_from_boxes` of a list of ``[i, j, k]`` Python ints (a JSON body), in
        plain Python: for the tens of boxes of a request this is cheaper than numpy's
        per-call overhead. The same bitset and the same errors (anything but three ints per
        box inside the grid is handed to :meth:`words_from_boxes`)."""
        lo_i, lo_j, lo_k = self.lo
        nx, ny, nz = self.shape
        acc = 0
        try:
            for box in boxes:
                i, j, k = box
                ri, rj, rk = i - lo_i, j - lo_j, k - lo_k
                if not (0 <= ri < nx and 0 <= rj < ny and 0 <= rk < nz):
                    return self.words_from_boxes(boxes, name)  # the error naming the box
                acc |= 1 << ((rk * ny + rj) * nx + ri)  # TypeError unless ints
        except (TypeError, ValueError):
            return self.words_from_boxes(boxes, name)
        raw = bytearray(acc.to_bytes(self.n_words * 8, "little"))
        return np.frombuffer(raw, dtype=np.uint64)

    def boxes_from_words(self, words: npt.ArrayLike) -> IntArray:
        """Boxes (M, 3) of a bitset, in bit order."""
        w = np.ascontiguousarray(words, dtype=np.uint64)
        bits = np.unpackbits(w.view(np.uint8), bitorder="little")[: self.n_bits]
        return self.boxes_from_index(np.nonzero(bits)[0])

    def hex_from_words(self, words: npt.ArrayLike) -> str:
        """Hex string of a bitset: bytes in bit order (byte 0 holds bits 0..7), each as 2 digits.

        Bit b is bit (b % 8) of byte b // 8, so the string is the little-endian
        integer ``sum(2**b)`` written byte by byte from the lowest.
        """
        w = np.ascontiguousarray(words, dtype=np.uint64)
        return w.view(np.uint8)[: self.n_hex // 2].tobytes().hex()

    def words_from_hex(self, text: str, name: str = "bits") -> U64:
        """Bitset from its hex string; a wrong length, a non-hex digit or a bit past the grid
        is a ``ValueError`` naming ``name``."""
        raw = self._hex_bytes(text, name)
        buf = bytearray(raw)
        buf += bytes(self.n_words * 8 - len(raw))
        return np.frombuffer(buf, dtype=np.uint64)

    # --- bitsets as one Python int (bit b of the int is bit b of the bitset) ----------------
    # A bitset of a few dozen words is one Python int: an AND is one operation, without
    # numpy's per-call overhead (the hot path of POST /v1/check).

    def mask_from_hex(self, text: str, name: str = "bits") -> int:
        """:meth:`words_from_hex` as one Python int (the same errors)."""
        return int.from_bytes(self._hex_bytes(text, name), "little")

    def mask_from_box_list(self, boxes: Sequence[Sequence[int]], name: str = "boxes") -> int:
        """:meth:`words_from_box_list` as one Python int (the same errors)."""
        lo_i, lo_j, lo_k = self.lo
        hi_i, hi_j, hi_k = self.hi
        nx, ny, _ = self.shape
        nxy = nx * ny
        offset = (lo_k * ny + lo_j) * nx + lo_i  # bit of (i, j, k): k*nxy + j*nx + i - offset
        acc = 0
        try:
            for i, j, k in boxes:
                if not (lo_i <= i <= hi_i and lo_j <= j <= hi_j and lo_k <= k <= hi_k):
                    return self.mask_from_words(self.words_from_boxes(boxes, name))
                acc |= 1 << (k * nxy + j * nx + i - offset)  # TypeError unless ints
        except (TypeError, ValueError):
            return self.mask_from_words(self.words_from_boxes(boxes, name))
        return acc

    @staticmethod
    def mask_from_words(words: npt.ArrayLike) -> int:
        """A bitset (n_words,) uint64 as one Python int."""
        return int.from_bytes(np.ascontiguousarray(words, dtype=np.uint64).tobytes(), "little")

    def words_from_mask(self, mask: int) -> U64:
        """The bitset (n_words,) uint64 of a Python int of at most ``n_words * 64`` bits."""
        raw = bytearray(mask.to_bytes(self.n_words * 8, "little"))
        return np.frombuffer(raw, dtype=np.uint64)

    def box_list_from_mask(self, mask: int) -> list[list[int]]:
        """Boxes ``[i, j, k]`` of the set bits of a Python int, in bit order (plain Python:
        for the few boxes of a collision)."""
        lo_i, lo_j, lo_k = self.lo
        nx, ny, _ = self.shape
        out = []
        while mask:
            low = mask & -mask
            b = low.bit_length() - 1
            mask ^= low
            r, i = divmod(b, nx)
            k, j = divmod(r, ny)
            out.append([i + lo_i, j + lo_j, k + lo_k])
        return out

    def _hex_bytes(self, text: str, name: str) -> bytes:
        """The bytes of a bitset's hex string, checked (see :meth:`words_from_hex`)."""
        if not isinstance(text, str):
            raise ValueError(f"{name}: expected a hex string, got {type(text).__name__}")
        if len(text) != self.n_hex:
            raise ValueError(
                f"{name}: expected {self.n_hex} hex digits for a grid of {self.n_bits} boxes, "
                f"got {len(text)}"
            )
        try:
            raw = bytes.fromhex(text)
        except ValueError:
            raise ValueError(f"{name}: expected only hex digits 0-9a-f, got {text!r}") from None
        # Only the last byte can hold bits past the grid (the string has whole bytes).
        spare = self.n_bits % 8
        if spare and raw and raw[-1] >> spare:
            raise ValueError(f"{name}: bits set past the last box {self.n_bits - 1} of the grid")
        return raw
