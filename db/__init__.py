"""The cloud database: SQLite schema (``schema.sql``), the offline builder (``build.py``) and
the read-side store (``store.py``). Format: ``docs/database.md``."""

from __future__ import annotations

from pathlib import Path

SCHEMA_VERSION = 1
"""Version of ``schema.sql``; a database of another version is refused."""
SCHEMA_PATH = Path(__file__).with_name("schema.sql")
DEFAULT_DB_PATH = Path(__file__).with_name("roombots.sqlite")
"""The embedded default database the supervisor opens."""
