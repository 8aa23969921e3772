"""The model subcommands through a real process: fk, shapes, ik, urdf."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from roombots.model.kinematics import forward_kinematics

ROOT = Path(__file__).parents[2]


def _cmd() -> list[str]:
    exe = shutil.which("roombots")
    return [exe] if exe else [sys.executable, "-m", "cli"]


def run(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*_cmd(), *args], capture_output=True, text=True, timeout=120,
                          cwd=cwd, check=False)


def test_fk_json_is_one_object_with_the_contract_keys() -> None:
    out = run("fk", "--connection", "SRS", "--units", "move", "0", "0", "1", "1", "0", "0",
              "--json")
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["element_boxes"] == [[0, 0, 0], [0, 0, 1], [1, 0, 1], [1, 0, 0]]
    assert len(report["element_centres"]) == 4
    end = report["end_connector"]
    np.testing.assert_allclose(end["position"], [0.11, 0.0, -0.055], atol=1e-12)
    np.testing.assert_allclose(end["normal"], [0, 0, -1], atol=1e-12)
    assert np.asarray(end["rotation"]).shape == (3, 3)


def test_fk_radians_with_negative_numbers() -> None:
    q = [-0.5, 1.25, -2.0, 0.0, -1.5, 3.0]
    out = run("fk", "--units", "rad", "--connection", "PER", *map(str, q), "--json")
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    fk = forward_kinematics(np.array(q), "PER")
    np.testing.assert_allclose(report["element_centres"], fk.element_centres_root[0],
                               atol=1e-11)
    np.testing.assert_allclose(report["end_connector"]["rotation"], fk.end2root[0], atol=1e-11)


def test_fk_bad_input_is_an_error_message() -> None:
    out = run("fk", "--connection", "XYZ", "0", "0", "0", "0", "0", "0")
    assert out.returncode != 0 and "connection" in out.stderr


def test_ik_reach_json() -> None:
    out = run("ik", "--connection", "SRS", "--reach", "1", "0", "0", "0", "0", "-1", "0",
              "--json")
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["status"] == "reached" and report["from_shape"]
    fk = forward_kinematics(np.array(report["q_rad"]), "SRS")
    np.testing.assert_allclose(fk.end_position_root[0], [0.11, 0.0, -0.055], atol=1e-9)


def test_ik_position_rotation_with_seed_in_radians() -> None:
    q = np.array([0.3, -0.7, 1.1, -0.4, 0.9, -1.3])
    t = forward_kinematics(q, "SRZ").end_transform()[0]
    seed = q + 0.2
    def nums(a: np.ndarray) -> list[str]:
        return [repr(float(x)) for x in a.ravel()]

    out = run("ik", "--connection", "SRZ", "--units", "rad",
              "--position", *nums(t[:3, 3]), "--rotation", *nums(t[:3, :3]),
              "--seed", *nums(seed), "--position-tolerance", "1e-6",
              "--orientation-tolerance", "1e-6", "--json")
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["status"] == "reached" and report["position_error"] <= 1e-6


def test_ik_unreachable_exit_status() -> None:
    out = run("ik", "--reach", "0", "0", "7", "0", "0", "1", "0", "--json")
    assert out.returncode == 1
    assert json.loads(out.stdout)["status"] == "unreachable"
    bad = run("ik", "--position", "0", "0", "0.3")
    assert bad.returncode == 2 and "--rotation" in bad.stderr


def test_urdf_out_and_stdout(tmp_path: Path) -> None:
    out = run("urdf", "--connection", "PAR", "--out", str(tmp_path / "m.urdf"))
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "meshes" / "submodule_lower.stl").is_file()
    assert 'filename="meshes/submodule_upper.stl"' in (tmp_path / "m.urdf").read_text()
    out = run("urdf", "--mesh-dir", "mm", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("<?xml") and out.stdout.count("<link ") == 10
    assert f'filename="{(tmp_path / "mm").resolve()}/submodule_lower.stl"' in out.stdout
    assert (tmp_path / "mm" / "submodule_upper.stl").is_file()


def test_shapes_json() -> None:
    out = run("shapes", "--connection", "SRS", "--json")
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["count"] == 1296 == len(report["shapes"])
    assert not math.isnan(report["shapes"][0]["q_rad"][0])
