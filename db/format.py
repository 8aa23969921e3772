"""The database format shared by the builder and the store: schema version, model hash,
the checksum of the cloud blobs, the full verification, and reading back the build
parameters (the cloud settings) a database was made with. Format: ``docs/database.md``.

Both :mod:`db.build` and :mod:`db.store` use this module; it imports neither.
"""

from __future__ import annotations

import hashlib
import json
import sqlite3
from pathlib import Path
from typing import Any

from db import SCHEMA_VERSION
from db.errors import DatabaseError, rebuild_hint
from roombots import model
from roombots.clouds.api import DEFAULT_CLOUD, CloudSettings
from roombots.model.motion import MotionLaw, MotionSettings


def database_hash(cloud: CloudSettings = DEFAULT_CLOUD) -> str:
    """Hash of the model constants and of the cloud parameters a database was built with."""
    payload = {"model": model.model_hash(), "cloud": cloud.key()}
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:16]


def cloud_settings_from_key(key: Any, where: str = "cloud_settings") -> CloudSettings:
    """The :class:`CloudSettings` whose ``key()`` is ``key`` (meta ``cloud_settings``).

    A key of another cloud kernel version, a missing field or values that
    :class:`CloudSettings` refuses are a :class:`DatabaseError` saying which."""
    if not isinstance(key, dict):
        raise DatabaseError(f"{where}: expected an object of cloud parameters, got {key!r}")
    kernel, current = key.get("kernel"), DEFAULT_CLOUD.key()["kernel"]
    if kernel != current:
        raise DatabaseError(
            f"{where}: built with cloud kernel version {kernel}, this code computes clouds "
            f"with version {current}"
        )
    try:
        m = key["motion"]
        motion = MotionSettings(
            law=MotionLaw(m["law"]), p_gain=float(m["p_gain"]),
            acceleration=None if m["acceleration"] is None else float(m["acceleration"]),
            dt=float(m["dt"]), arrival_tolerance=float(m["arrival_tolerance"]),
        )
        settings = CloudSettings(
            tolerance=float(key["tolerance"]), accuracy=float(key["accuracy"]),
            motion=motion, self_collision=bool(key["self_collision"]),
            contact_margin=float(key["contact_margin"]),
        )
    except (KeyError, TypeError) as exc:
        raise DatabaseError(f"{where}: expected the fields of CloudSettings.key(), "
                            f"missing or malformed: {exc}") from None
    except ValueError as exc:
        raise DatabaseError(f"{where}: {exc}") from None
    if settings.key() != key:
        raise DatabaseError(f"{where}: expected CloudSettings.key() fields, got {key!r}")
    return settings


def read_cloud_settings(meta: dict[str, Any]) -> CloudSettings:
    """The cloud settings a database was built with (its meta ``cloud_settings``)."""
    return cloud_settings_from_key(meta.get("cloud_settings"))


def checksum(con: sqlite3.Connection) -> str:
    """SHA-256 over the cloud blobs: edges, then direct clouds, each by (connection, src, dst)."""
    h = hashlib.sha256()
    for table in ("edges", "direct_clouds"):
        for conn, blob in con.execute(
            f"SELECT connection, cloud FROM {table} ORDER BY connection, src, dst"
        ):
            h.update(conn.encode())
            h.update(blob)
    return h.hexdigest()


def verify_database(path: Path) -> dict[str, Any]:
    """Check a database file: integrity, row counts and checksum against its meta.

    Returns the meta as a dict; a failed check is a :class:`DatabaseError`.
    """
    hint = rebuild_hint(path)
    try:
        con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    except sqlite3.Error as exc:
        raise DatabaseError(f"database {path}: cannot open ({exc}); {hint}") from None
    try:
        status = con.execute("PRAGMA integrity_check").fetchone()[0]
        if status != "ok":
            first = " / ".join(str(status).splitlines()[:3])
            raise DatabaseError(f"database {path}: corrupt, integrity check failed: {first}; "
                                f"{hint}")
        meta = {k: json.loads(v) for k, v in con.execute("SELECT key, value FROM meta")}
        for conn, c in meta["counts"].items():
            for table, key in (("milestones", "milestones"), ("edges", "edges"),
                               ("direct_clouds", "direct_clouds")):
                n = con.execute(f"SELECT COUNT(*) FROM {table} WHERE connection = ?",
                                (conn,)).fetchone()[0]
                if n != c[key]:
                    raise DatabaseError(
                        f"database {path}: {table} of {conn}: expected {c[key]} rows, got {n}; "
                        f"{hint}"
                    )
        if checksum(con) != meta["checksum"]:
            raise DatabaseError(f"database {path}: the checksum of the cloud blobs differs; "
                                f"{hint}")
        return meta
    except sqlite3.DatabaseError as exc:
        raise DatabaseError(f"database {path}: corrupt or truncated ({exc}); {hint}") from None
    finally:
        con.close()


__all__ = [
    "SCHEMA_VERSION",
    "checksum",
    "cloud_settings_from_key",
    "database_hash",
    "read_cloud_settings",
    "verify_database",
]
