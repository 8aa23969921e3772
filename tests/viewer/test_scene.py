"""The scene without a browser: node counts, poses equal to forward kinematics, boxes."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
import viser

from roombots import model
from roombots.model.kinematics import forward_kinematics
from viewer.client import GridInfo
from viewer.meshes import box_mesh, disc_mesh, submodule_mesh
from viewer.scene import RobotScene, SceneSettings, matrix_from_wxyz, wxyz_from_matrix

GRID = GridInfo((-4, -4, -1), (9, 9, 6))


@pytest.mark.parametrize("upper", [False, True])
def test_submodule_mesh_is_the_half_element(upper: bool) -> None:
    m = submodule_mesh(upper)
    t = trimesh.Trimesh(m.vertices, m.faces, process=False)
    assert t.is_watertight and t.is_winding_consistent
    # Tessellation only loses volume, by a little.
    assert 0.97 * model.SUBMODULE_VOLUME < m.volume <= model.SUBMODULE_VOLUME
    v = m.vertices.astype(np.float64)
    side = v @ model.DIAGONAL
    assert (side >= -1e-6).all() if upper else (side <= 1e-6).all()
    assert np.abs(v).max() <= model.HALF_CUBE + 1e-6
    assert np.linalg.norm(v, axis=1).max() <= model.BALL_RADIUS + 1e-6


def test_helper_meshes_are_closed() -> None:
    for m, volume in ((box_mesh((0.5, 1.0, 1.5)), 6.0),
                      (disc_mesh(0.02, 0.003, 64), np.pi * 0.02**2 * 0.003)):
        t = trimesh.Trimesh(m.vertices, m.faces, process=False)
        assert t.is_watertight and t.is_winding_consistent
        assert m.volume == pytest.approx(volume, rel=0.01)


def test_quaternion_round_trip() -> None:
    rng = np.random.default_rng(1)
    fk = forward_kinematics(rng.uniform(-4, 4, (20, 6)), "SRS")
    r = fk.sub2root.reshape(-1, 3, 3)
    np.testing.assert_allclose(matrix_from_wxyz(wxyz_from_matrix(r)), r, atol=1e-12)


def _world_pose(scene: RobotScene, robot: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    rb = scene.robots[robot]
    h = rb.subs[k]
    rot_p, pos_p = matrix_from_wxyz(rb.frame.wxyz), np.asarray(rb.frame.position)
    return rot_p @ matrix_from_wxyz(h.wxyz), rot_p @ np.asarray(h.position) + pos_p


def test_metamodule_nodes_follow_forward_kinematics(viser_server: viser.ViserServer) -> None:
    scene = RobotScene(viser_server, GRID)
    rng = np.random.default_rng(7)
    r = scene.add_metamodule("SRZ")
    names = [f"/robots/{r}/sub{k}" for k in range(8)] + [f"/robots/{r}/sub7/end"]
    assert all(viser_server.scene.get_handle_by_name(n) is not None for n in names)
    assert len(scene.robots[r].subs) == 8
    for q in rng.uniform(-2 * np.pi, 2 * np.pi, (5, 6)):
        scene.set_pose(r, q)
        fk = forward_kinematics(q, "SRZ")
        for k in range(8):
            rot, pos = _world_pose(scene, r, k)
            np.testing.assert_allclose(rot, fk.sub2root[0, k], atol=1e-6)
            np.testing.assert_allclose(pos, fk.sub_centres_root[0, k], atol=1e-6)
        # The end marker is a child of sub7 on its +X face: the end connector's origin.
        rot7, pos7 = _world_pose(scene, r, 7)
        marker = rot7 @ np.asarray(scene.robots[r].end_marker.position) + pos7
        np.testing.assert_allclose(marker, fk.end_position_root[0], atol=0.003)


def test_second_metamodule_has_its_own_root_pose(viser_server: viser.ViserServer) -> None:
    scene = RobotScene(viser_server, GRID)
    scene.add_metamodule("SRS")
    turn = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    r = scene.add_metamodule("PAR", model.rad_from_move([0, 1, 0, 0, 0, 0]), turn, [0.44, 0, 0])
    fk = forward_kinematics(model.rad_from_move([0, 1, 0, 0, 0, 0]), "PAR")
    for k in range(8):
        rot, pos = _world_pose(scene, r, k)
        np.testing.assert_allclose(rot, turn @ fk.sub2root[0, k], atol=1e-6)
        np.testing.assert_allclose(pos, turn @ fk.sub_centres_root[0, k] + [0.44, 0, 0],
                                   atol=1e-6)
    assert len(scene.robots) == 2


def test_module_colours_and_halves_differ() -> None:
    (a0, a1), (b0, b1) = SceneSettings().module_colours
    assert len({a0, a1, b0, b1, SceneSettings().end_connector_colour}) == 5


def test_obstacles_are_one_batched_mesh(viser_server: viser.ViserServer) -> None:
    scene = RobotScene(viser_server, GRID)
    rng = np.random.default_rng(3)
    boxes = np.unique(rng.integers(-4, 5, (300, 3)), axis=0)
    boxes[:, 2] = np.clip(boxes[:, 2], -1, 4)
    boxes = np.unique(boxes, axis=0)
    scene.set_obstacles(boxes)
    h = viser_server.scene.get_handle_by_name("/obstacles")
    assert h is not None
    drawn = np.rint(np.asarray(h.batched_positions) / model.BOX).astype(np.int64)
    np.testing.assert_array_equal(drawn, boxes)
    floor = boxes[:, 2] == -1
    colours = np.asarray(h.batched_colors)
    assert (colours[floor] == scene.settings.floor_colour).all()
    assert (colours[~floor] == scene.settings.obstacle_colour).all()
    scene.set_obstacles([])
    assert viser_server.scene.get_handle_by_name("/obstacles") is None


def test_cloud_is_red_where_it_meets_obstacles(viser_server: viser.ViserServer) -> None:
    scene = RobotScene(viser_server, GRID)
    cloud = np.array([[0, 0, 0], [0, 0, 1], [1, 0, 1], [1, 0, 0]])
    scene.set_obstacles([[1, 0, 0], [3, 3, 3]])
    scene.set_cloud(cloud)
    h = viser_server.scene.get_handle_by_name("/cloud")
    assert h is not None
    drawn = np.rint(np.asarray(h.batched_positions) / model.BOX).astype(np.int64)
    order = np.lexsort(cloud.T[::-1])
    np.testing.assert_array_equal(drawn, cloud[order])
    hit = (drawn == [1, 0, 0]).all(axis=1)
    assert scene.cloud_colliding.tolist() == hit.tolist()
    colours = np.asarray(h.batched_colors)
    assert (colours[hit] == scene.settings.cloud_hit_colour).all()
    assert (colours[~hit] == scene.settings.cloud_colour).all()
    # New obstacles recolour the cloud drawn.
    scene.set_obstacles([])
    assert not scene.cloud_colliding.any()


def test_step_clouds_appear_in_order(viser_server: viser.ViserServer) -> None:
    scene = RobotScene(viser_server, GRID)
    scene.set_step_clouds([np.array([[0, 0, 0]]), np.array([[0, 0, 1]]), np.array([[1, 0, 1]])])
    assert scene.visible_steps() == []
    scene.show_step(1)
    assert scene.visible_steps() == [0, 1]
    assert scene.step_handles[1].opacity > scene.step_handles[0].opacity
    scene.show_step(2)
    assert scene.visible_steps() == [0, 1, 2]


def test_carried_plate_follows_its_connector(viser_server: viser.ViserServer) -> None:
    from roombots.programs.plates import held_plate_pose, plate_on_floor

    scene = RobotScene(viser_server, GRID)
    r = scene.add_metamodule("SRS")
    lying = plate_on_floor([1, 0, 0])
    plate = scene.add_plate("p", lying)
    # Drawn as the slab -t <= x <= 0 of the plate frame: its centre half a thickness below.
    np.testing.assert_allclose(plate.handle.position,
                               lying[:3, 3] - lying[:3, 0] * model.PLATE_SIZE[2] / 2)
    scene.attach_plate("p", r, model.END_CONNECTOR_INDEX)
    for q_move in ([0, 0, 1, 1, 0, 0], [0, 1, 0, 0, -1, 0]):
        q = model.rad_from_move(q_move)
        scene.set_pose(r, q)
        expected = held_plate_pose(q, "SRS", model.END_CONNECTOR_INDEX)
        np.testing.assert_allclose(plate.plate2world, expected, atol=1e-9)
        np.testing.assert_allclose(matrix_from_wxyz(plate.handle.wxyz), expected[:3, :3],
                                   atol=1e-6)
        # Face to face: the plate's normal is opposite the end connector's.
        fk = forward_kinematics(q, "SRS")
        np.testing.assert_allclose(expected[:3, 0], -fk.end_normal_root[0], atol=1e-9)
    scene.detach_plate("p")
    left = plate.plate2world.copy()
    scene.set_pose(r, np.zeros(6))
    np.testing.assert_allclose(plate.plate2world, left)
    assert viser_server.scene.get_handle_by_name("/plates/p") is not None


def test_backward_root_and_root_pose(viser_server: viser.ViserServer) -> None:
    from roombots.model.backward import backward_kinematics

    scene = RobotScene(viser_server, GRID)
    r = scene.add_metamodule("SRS")
    q = model.rad_from_move([0, 1, 0, 1, -1, 0])
    root2world = np.eye(4)
    root2world[:3, 3] = [0.33, 0.0, 0.0]
    scene.set_pose(r, q, backward=True, root2world=root2world)
    bk = backward_kinematics(q, "SRS")
    for k in range(8):
        rot, pos = _world_pose(scene, r, k)
        np.testing.assert_allclose(rot, bk.sub2root[0, k], atol=1e-6)
        np.testing.assert_allclose(pos, bk.sub_centres_root[0, k] + [0.33, 0, 0], atol=1e-6)
    scene.set_pose(r, q)  # stays backward until told otherwise
    assert scene.robots[r].backward
