"""Helpers shared by the subcommands: units, connection and JSON output."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import numpy as np

from roombots import model


def add_connection(parser: argparse.ArgumentParser) -> None:
    """``--connection`` with the model's default."""
    parser.add_argument(
        "--connection",
        default=model.DEFAULT_CONNECTION.value,
        type=str.upper,
        choices=[c.value for c in model.Connection],
        help="connection type between the two modules (default %(default)s)",
    )


def add_units(parser: argparse.ArgumentParser) -> None:
    """``--units move|rad``."""
    parser.add_argument(
        "--units",
        default="move",
        choices=["move", "rad"],
        help="joint units: move (S in 2π/3, M in π/2) or rad (default %(default)s)",
    )


def joints_rad(values: list[float], units: str, name: str = "joints") -> np.ndarray:
    """Joint vector (6,) in radians from the command line values."""
    if len(values) != 6:
        raise ValueError(f"{name}: expected 6 joint values, got {len(values)}")
    q = np.asarray(values, dtype=np.float64)
    return model.rad_from_move(q) if units == "move" else q


def print_json(obj: Any) -> None:
    """One JSON object on standard output."""
    json.dump(obj, sys.stdout, default=_default)
    sys.stdout.write("\n")


def _default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o)}")


def rounded(a: np.ndarray, digits: int = 12) -> Any:
    """Array as nested lists with tiny noise (< 1e-12) removed."""
    r = np.round(np.asarray(a, dtype=np.float64), digits) + 0.0
    return r.tolist()
