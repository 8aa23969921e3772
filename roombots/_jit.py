"""numba options shared by the compiled kernels."""

from __future__ import annotations

from typing import Any

NO_NRT: dict[str, Any] = {"_nrt": False}
"""``numba.njit(**NO_NRT)``: compile without numba's reference counting, for kernels that
allocate nothing. With it on, every array argument and every view (``a[t, b]``) costs an
atomic increment and decrement; in the cloud kernel that was 45 % of the time (measured with
``perf``). Such a kernel cannot create arrays (an overlapping slice copy allocates too: copy
with loops)."""
