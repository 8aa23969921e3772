"""URDF export: pinocchio's forward kinematics equals ours; its dynamics are sound (masses and
inertias from the solids); yourdfpy loads it with meshes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from roombots import model
from roombots.model.kinematics import forward_kinematics
from roombots.model.urdf import MESH_FILES, MODULE_MASS_KG, link_inertials, urdf_xml, write_urdf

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


def _random_configs(pmodel: object, rng: np.random.Generator, n: int,
                    free_flyer: bool) -> list[np.ndarray]:
    """``n`` random pinocchio configurations (a random base pose first with a free flyer)."""
    out = []
    for _ in range(n):
        q = _pin_config_any(pmodel, rng.uniform(-np.pi, np.pi, 6), free_flyer)
        if free_flyer:
            quat = rng.normal(size=4)
            q[:3] = rng.uniform(-1, 1, 3)
            q[3:7] = quat / np.linalg.norm(quat)
        out.append(q)
    return out


def _pin_config_any(pmodel: object, q: np.ndarray, free_flyer: bool) -> np.ndarray:
    """Like :func:`_pin_config`, with the base at the identity when there is a free flyer."""
    qp = np.zeros(pmodel.nq)  # type: ignore[attr-defined]
    first = 1
    if free_flyer:
        qp[6] = 1.0  # quaternion (x, y, z, w) = identity
        first = 2
    for j in range(first, pmodel.njoints):  # type: ignore[attr-defined]
        k = model.JOINT_NAMES.index(pmodel.names[j])  # type: ignore[attr-defined]
        i = pmodel.joints[j].idx_q  # type: ignore[attr-defined]
        qp[i], qp[i + 1] = np.cos(q[k]), np.sin(q[k])
    return qp


@pytest.mark.parametrize("module_mass", [MODULE_MASS_KG, 0.8])
@pytest.mark.parametrize("connection", ["SRS", "PER"])
def test_pinocchio_dynamics_are_sound(connection: str, module_mass: float) -> None:
    """Fixed root: the mass matrix is symmetric positive definite at random configurations
    and forward dynamics are finite. Pinocchio lumps the root submodule (``sub0``, fixed to
    ``root``) into the universe, so its total mass leaves that one out."""
    pmodel = pin.buildModelFromXML(urdf_xml(connection, module_mass=module_mass))
    data = pmodel.createData()
    sub_mass = link_inertials(module_mass)
    assert all(np.isfinite(pmodel.inertias[j].mass) for j in range(pmodel.njoints))
    total_all = sum(pmodel.inertias[j].mass for j in range(pmodel.njoints))
    assert total_all == pytest.approx(2 * module_mass, rel=1e-12)
    sub0 = sub_mass[bool(model.SUBMODULE_IS_UPPER[0])].mass
    assert pin.computeTotalMass(pmodel) == pytest.approx(2 * module_mass - sub0, rel=1e-12)
    rng = np.random.default_rng(5)
    for qp in _random_configs(pmodel, rng, 50, free_flyer=False):
        m = np.array(pin.crba(pmodel, data, qp))
        assert np.isfinite(m).all()
        np.testing.assert_allclose(m, m.T, atol=1e-15)
        assert np.linalg.eigvalsh(m).min() > 1e-7
        # the same matrix column by column from inverse dynamics (another algorithm)
        g = pin.rnea(pmodel, data, qp, np.zeros(pmodel.nv), np.zeros(pmodel.nv))
        cols = [pin.rnea(pmodel, data, qp, np.zeros(pmodel.nv), e) - g
                for e in np.eye(pmodel.nv)]
        np.testing.assert_allclose(np.array(cols).T, m, atol=1e-12)
        v = rng.normal(size=pmodel.nv)
        tau = rng.normal(size=pmodel.nv)
        acc = pin.aba(pmodel, data, qp, v, tau)
        assert np.isfinite(acc).all()
        # aba is the inverse of rnea: the accelerations are the real ones
        np.testing.assert_allclose(pin.rnea(pmodel, data, qp, v, acc), tau, atol=1e-8)


@pytest.mark.parametrize("connection", ["SRS", "PAR", "SRZ", "PER"])
def test_pinocchio_free_flyer_mass_and_centre_of_mass(connection: str) -> None:
    """With a free-flying root every link counts: the total mass is two modules; in the zero
    pose (the I shape, four elements stacked on the root's Z axis) the centre of mass is on
    that axis at the middle of the four element centres, as the symmetric solids say."""
    pmodel = pin.buildModelFromXML(urdf_xml(connection), pin.JointModelFreeFlyer())
    data = pmodel.createData()
    assert pin.computeTotalMass(pmodel) == pytest.approx(2 * MODULE_MASS_KG, rel=1e-12)
    zero = _pin_config_any(pmodel, np.zeros(6), free_flyer=True)
    com = pin.centerOfMass(pmodel, data, zero)
    centres = forward_kinematics(np.zeros(6), connection).element_centres_root[0]
    np.testing.assert_allclose(centres[:, :2], 0.0, atol=1e-15)
    np.testing.assert_allclose(com, centres.mean(axis=0), atol=1e-6)
    np.testing.assert_allclose(com, [0.0, 0.0, 1.5 * model.BOX], atol=1e-6)
    # elsewhere: the centre of mass is the mass-weighted mean of the links' own centres
    q = np.array([0.3, -1.1, 2.0, 0.5, 0.9, -2.4])
    fk = forward_kinematics(q, connection)
    inert = link_inertials()
    expect = np.zeros(3)
    for k in range(8):
        link = inert[bool(model.SUBMODULE_IS_UPPER[k])]
        expect += link.mass * (fk.sub_centres_root[0, k]
                               + fk.sub2root[0, k] @ np.array(link.centre_of_mass))
    com = pin.centerOfMass(pmodel, data, _pin_config_any(pmodel, q, free_flyer=True))
    np.testing.assert_allclose(com, expect / (2 * MODULE_MASS_KG), atol=1e-12)
    rng = np.random.default_rng(9)
    for qp in _random_configs(pmodel, rng, 20, free_flyer=True):
        m = np.array(pin.crba(pmodel, data, qp))
        np.testing.assert_allclose(m, m.T, atol=1e-15)
        assert np.linalg.eigvalsh(m).min() > 1e-7
        acc = pin.aba(pmodel, data, qp, rng.normal(size=pmodel.nv), rng.normal(size=pmodel.nv))
        assert np.isfinite(acc).all()


def test_link_inertials_are_the_solids() -> None:
    """Mass from the mesh volume at one density; the inertia tensor of each half is a proper
    one (positive, triangle inequality) and, the solids being symmetric about the diagonal,
    invariant under a cyclic permutation of the axes."""
    inert = link_inertials(1.4)
    for upper, link in inert.items():
        assert link.mass == pytest.approx(1.4 / 4, rel=1e-6)
        # the centre of mass lies on the diagonal, on the submodule's side of the cut
        com = np.array(link.centre_of_mass)
        np.testing.assert_allclose(com, com.mean(), atol=1e-9)
        assert (com @ model.DIAGONAL > 0.01) == upper
        i = np.array(link.inertia)
        np.testing.assert_allclose(i, i.T, atol=0)
        ev = np.linalg.eigvalsh(i)
        assert ev.min() > 0 and ev[0] + ev[1] >= ev[2] * (1 - 1e-9)
        perm = [1, 2, 0]
        np.testing.assert_allclose(i[np.ix_(perm, perm)], i, rtol=1e-6)
    # scaled mass, same density ratio
    half = link_inertials(0.7)
    assert half[True].mass == pytest.approx(inert[True].mass / 2, rel=1e-12)
    np.testing.assert_allclose(np.array(half[False].inertia), np.array(inert[False].inertia) / 2,
                               rtol=1e-12)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_module_mass_must_be_positive(bad: float) -> None:
    with pytest.raises(ValueError, match="module_mass: expected a positive number of kg"):
        urdf_xml("SRS", module_mass=bad)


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
