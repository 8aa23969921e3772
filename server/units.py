"""Joint units at the HTTP edge: ``move`` (S in 2π/3, M in π/2) or ``rad``."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from roombots import model
from roombots.model.constants import FloatArray
from roombots.model.views import joints_view


def rad_from_units(values: Sequence[float] | Sequence[Sequence[float]], units: str,
                   name: str) -> FloatArray:
    """Joint vector(s) in radians, shape (6,) or (K, 6), from the request's units."""
    q = np.asarray(values, dtype=np.float64)
    if q.ndim == 0 or q.shape[-1] != 6:
        raise ValueError(f"{name}: expected 6 joint values, got shape {q.shape}")
    if not np.isfinite(q).all():
        raise ValueError(f"{name}: expected finite joint values")
    return model.rad_from_move(q) if units == "move" else q


def units_from_rad(q_rad: FloatArray, units: str, digits: int = 12) -> list[float]:
    """Joint vector (6,) or (K, 6) in the request's units as (nested) lists, rounding noise
    below 1e-12 removed."""
    if digits == 12:
        return joints_view(q_rad, units)  # type: ignore[no-any-return]
    q = model.move_from_rad(q_rad) if units == "move" else np.asarray(q_rad, dtype=np.float64)
    out: list[float] = (np.round(q, digits) + 0.0).tolist()
    return out


def parse_joint_list(text: str, name: str) -> list[float]:
    """``"0,0,1,1,0,0"`` -> six floats; anything else is a ``ValueError`` naming ``name``."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 6:
        raise ValueError(f"{name}: expected 6 comma-separated joint values, got {len(parts)}")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise ValueError(f"{name}: expected numbers, got {text!r}") from None
    if not all(np.isfinite(v) and abs(v) <= 1.0e4 for v in vals):
        raise ValueError(f"{name}: expected finite joint values of at most 1e4, got {text!r}")
    return vals
