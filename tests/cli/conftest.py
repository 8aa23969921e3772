"""Fixtures the command-line tests share with the layers they drive: the small database builds
of ``tests/db`` and the served test database of ``tests/server``."""

from tests.db.conftest import small_db
from tests.server.conftest import db_path

__all__ = ["db_path", "small_db"]
