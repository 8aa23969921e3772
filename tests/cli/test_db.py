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


@pytest.mark.parametrize(("option", "value", "says"), [
    ("--accuracy", "0.5", "--accuracy: expected 0.0002..0.02 m, got 0.5"),
    ("--tolerance", "-0.001", "--tolerance: expected >= 0 m"),
    ("--contact-margin", "0.01", "--contact-margin: expected 1e-6..accuracy/2 = 0.001 m, got 0.01"),
    ("--accuracy", "nan", "--accuracy: expected a number of metres, got nan"),
])
def test_bad_cloud_settings_are_clear_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], option: str, value: str, says: str
) -> None:
    out = tmp_path / "x.sqlite"
    assert main(["build-db", "--out", str(out), *SMALL_ARGS, option, value,
                 "--no-progress"]) == 2
    assert says in capsys.readouterr().err
    assert not out.exists()


def test_build_db_with_cloud_settings_and_progress_lines(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The cloud settings given are the database's; on a stream that is not a terminal the
    progress is plain lines (one at the start, more as it goes, one at 100 %)."""
    from db.store import open_store
    from roombots.clouds.api import CloudSettings

    out = tmp_path / "other.sqlite"
    assert main(["build-db", "--out", str(out), *SMALL_ARGS, "--workers", "1",
                 "--chunk-size", "8", "--accuracy", "0.004", "--contact-margin", "0.0005"]) == 0
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("build-db: ")]
    assert len(lines) >= 3, err
    assert lines[0].startswith("build-db: 0/") and "(0 %)" in lines[0]
    assert "(100 %)" in lines[-1]
    with open_store(out) as store:
        assert store.cloud_settings == CloudSettings(accuracy=0.004, contact_margin=0.0005)


def test_progress_lines_every_step_or_ten_seconds() -> None:
    import io

    from cli.db_cmds import ProgressLines

    now = [0.0]
    buf = io.StringIO()
    p = ProgressLines(buf, step=0.25, every_s=10.0, clock=lambda: now[0])
    for done, t in [(0, 0), (10, 1), (20, 2), (30, 3), (31, 14), (32, 15), (99, 16),
                    (100, 17), (100, 18)]:
        now[0] = float(t)
        p(done, 100)
    got = [ln.split(": ", 1)[1].split(" moves")[0] for ln in buf.getvalue().splitlines()]
    # 0 (start), 30 (+25 %), 31 (10 s later), 99 (+25 %... 68 points), 100 (the end, once).
    assert got == ["0/100", "30/100", "31/100", "99/100", "100/100"]
