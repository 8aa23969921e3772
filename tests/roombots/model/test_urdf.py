"""URDF export: pinocchio's forward kinematics equals ours; yourdfpy loads it with meshes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from roombots import model
from roombots.model.kinematics import forward_kinematics
from roombots.model.urdf import MESH_FILES, urdf_xml, write_urdf

pin = pytest.importorskip("pinocchio")


def _pin_config(pmodel: object, q: np.ndarray) -> np.ndarray:
    """Pinocchio configuration (cos, sin per continuous joint) of joint vector q (6,)."""
    qp = np.zeros(pmodel.nq)  # type: ignore[attr-defined]
    for j in range(1, pmodel.njoints):  # type: ignore[attr-defined]
        k = model.JOINT_NAMES.index(pmodel.names[j])  # type: ignore[attr-defined]
        i = pmodel.joints[j].idx_q  # type: ignore[attr-defined]
        qp[i], qp[i + 1] = np.cos(q[k]), np.sin(q[k])
    return qp


@pytest.mark.parametrize("connection", ["SRS", "PAR", "SRZ", "PER"])
def test_pinocchio_fk_equals_ours(connection: str) -> None:
    pmodel = pin.buildModelFromXML(urdf_xml(connection))
    data = pmodel.createData()
    assert pmodel.nv == 6
    assert [pmodel.names[j] for j in range(1, pmodel.njoints)] == list(model.JOINT_NAMES)
    frames = [pmodel.getFrameId(f"sub{k}") for k in range(8)]
    end = pmodel.getFrameId("end_connector")
    n = 1000 if connection == "SRS" else 200
    rng = np.random.default_rng(17)
    q = rng.uniform(-2 * np.pi, 2 * np.pi, (n, 6))
    fk = forward_kinematics(q, connection)
    rot = np.empty((n, 9, 3, 3))
    pos = np.empty((n, 9, 3))
    for i in range(n):
        pin.framesForwardKinematics(pmodel, data, _pin_config(pmodel, q[i]))
        for k, f in enumerate([*frames, end]):
            rot[i, k] = data.oMf[f].rotation
            pos[i, k] = data.oMf[f].translation
    np.testing.assert_allclose(rot[:, :8], fk.sub2root, atol=1e-9)
    np.testing.assert_allclose(pos[:, :8], fk.sub_centres_root, atol=1e-9)
    np.testing.assert_allclose(rot[:, 8], fk.end2root, atol=1e-9)
    np.testing.assert_allclose(pos[:, 8], fk.end_position_root, atol=1e-9)


def test_yourdfpy_loads_it_with_meshes(tmp_path: Path) -> None:
    yourdfpy = pytest.importorskip("yourdfpy")
    path = write_urdf(tmp_path / "metamodule.urdf", "SRS")
    assert sorted(p.name for p in (tmp_path / "meshes").iterdir()) == sorted(MESH_FILES.values())
    urdf = yourdfpy.URDF.load(str(path))
    assert urdf.validate()
    assert urdf.actuated_joint_names == list(model.JOINT_NAMES)
    assert len(urdf.scene.geometry) == 8
    q = np.array([0.3, -1.1, 2.0, 0.5, 0.9, -2.4])
    urdf.update_cfg(q)
    fk = forward_kinematics(q, "SRS")
    for k in range(8):
        t = urdf.get_transform(f"sub{k}", "root")
        np.testing.assert_allclose(t[:3, :3], fk.sub2root[0, k], atol=1e-9)
        np.testing.assert_allclose(t[:3, 3], fk.sub_centres_root[0, k], atol=1e-9)
    # the placed meshes are the submodule solids: their volume is the analytic one
    volumes = [g.volume for g in urdf.scene.dump()]
    np.testing.assert_allclose(volumes, model.SUBMODULE_VOLUME, rtol=0.005)


def test_write_urdf_rejects_escaping_mesh_dir(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="mesh_subdir"):
        write_urdf(tmp_path / "m.urdf", "SRS", mesh_subdir="../x")
