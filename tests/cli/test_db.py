"""The ``roombots build-db`` and ``roombots db-info`` commands."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cli import main
from db.build import BuildResult
from tests.db.conftest import SMALL_ARGS, content


def test_build_db_json_and_info(
    small_db: tuple[Path, BuildResult], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "cli.sqlite"
    assert main(["build-db", "--out", str(out), *SMALL_ARGS, "--chunk-size", "8",
                 "--workers", "1", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["edges"] == small_db[1].edges
    assert summary["checksum"] == small_db[1].checksum
    assert content(out) == content(small_db[0])
    assert main(["db-info", str(out), "--verify"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["counts"]["SRS"]["edges"] == small_db[1].edges["SRS"]


def test_build_db_with_progress_bar(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "bar.sqlite"
    args = ["build-db", "--out", str(out), "--connection", "SRS", "--limit", "1",
            "--max-end-displacement", "0.08", "--workers", "1"]
    assert main(args) == 0
    captured = capsys.readouterr()
    assert "moves" in captured.out + captured.err
    assert f"wrote {out}" in captured.err


def test_bad_input_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["db-info", str(tmp_path / "missing.sqlite")]) == 2
    assert "roombots build-db" in capsys.readouterr().err
    assert main(["build-db", "--out", str(tmp_path / "x.sqlite"), "--connection", "SRS",
                 "--limit", "0", "--no-progress"]) == 2
    assert "limit" in capsys.readouterr().err
