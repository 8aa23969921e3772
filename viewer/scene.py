"""The viser scene: grid, floor, metamodules, obstacles, clouds and plates.

Metamodules are 8 submodule meshes each (the two halves of every element in two
shades, module 0 blue, module 1 orange) plus a red disc on the end connector
(module 1's C3X), placed by :func:`roombots.model.kinematics.forward_kinematics`. A new pose
only sets each node's ``wxyz``/``position`` (no mesh is re-uploaded). Obstacles and
clouds are one batched mesh each, so hundreds of boxes cost one message.

Names in the scene tree::

    /grid  /floor
    /robots/<r>            root pose of metamodule r (its root frame in the world)
    /robots/<r>/sub<k>     submodule k = 0..7 (sub2root from forward kinematics)
    /robots/<r>/sub7/end   end-connector marker, fixed in sub7's frame
    /obstacles             batched boxes of the occupancy
    /cloud                 batched translucent boxes of one cloud
    /steps/<s>             the cloud of step s of a path
    /plates/<name>         a plate
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import viser
from scipy.spatial.transform import Rotation

from roombots import model
from roombots.model.constants import BOX, FloatArray, IntArray
from roombots.model.kinematics import CONNECTOR_SUBMODULE, forward_kinematics
from viewer.client import GridInfo
from viewer.meshes import box_mesh, disc_mesh, submodule_mesh

Rgb = tuple[int, int, int]


@dataclass(frozen=True)
class SceneSettings:
    """Colours and sizes of the drawing."""

    module_colours: tuple[tuple[Rgb, Rgb], tuple[Rgb, Rgb]] = (
        ((40, 90, 200), (140, 185, 245)),   # module 0: lower half, upper half
        ((215, 100, 20), (250, 195, 120)),  # module 1
    )
    end_connector_colour: Rgb = (220, 20, 60)
    obstacle_colour: Rgb = (140, 95, 60)
    floor_colour: Rgb = (150, 150, 150)
    cloud_colour: Rgb = (60, 190, 110)
    cloud_hit_colour: Rgb = (230, 30, 30)
    cloud_opacity: float = 0.35
    past_step_opacity: float = 0.12
    plate_colour: Rgb = (235, 225, 120)
    obstacle_fill: float = 0.97
    """Drawn obstacle side as a fraction of BOX (so neighbours stay distinguishable)."""
    cloud_fill: float = 0.92
    floor_z: float = -0.5 * BOX
    """Top of the floor layer (row k = -1): z = -0.055."""


def wxyz_from_matrix(rot: npt.ArrayLike) -> FloatArray:
    """Quaternions (w, x, y, z) of rotation matrices, shape (..., 3, 3) -> (..., 4)."""
    r = np.asarray(rot, dtype=np.float64)
    flat = r.reshape(-1, 3, 3)
    q = Rotation.from_matrix(flat).as_quat(scalar_first=True)
    q = np.where(q[:, :1] < 0, -q, q)  # one sign, so equal rotations give equal quaternions
    return q.reshape((*r.shape[:-2], 4))


def matrix_from_wxyz(wxyz: npt.ArrayLike) -> FloatArray:
    """Rotation matrices of quaternions (w, x, y, z), shape (..., 4) -> (..., 3, 3)."""
    q = np.asarray(wxyz, dtype=np.float64)
    m = Rotation.from_quat(q.reshape(-1, 4), scalar_first=True).as_matrix()
    return m.reshape((*q.shape[:-1], 3, 3))


def transform(rotation: npt.ArrayLike, position: npt.ArrayLike) -> FloatArray:
    """Homogeneous transform (4, 4) of a rotation (3, 3) and a position (3,)."""
    t = np.eye(4)
    t[:3, :3] = np.asarray(rotation, dtype=np.float64)
    t[:3, 3] = np.asarray(position, dtype=np.float64)
    return t


@dataclass
class Metamodule:
    """The scene nodes of one metamodule and its last pose.

    Attributes:
        connection: its connection type.
        q: last joint vector drawn (rad), shape (6,).
        root2world: rotation (3, 3) and ``root_position`` (3,) of its root frame.
        subs: the 8 submodule mesh handles.
        end_marker: the end-connector disc.
    """

    connection: model.Connection
    q: FloatArray
    root2world: FloatArray
    root_position: FloatArray
    frame: Any
    subs: list[Any]
    end_marker: Any
    sub2root: FloatArray = field(default_factory=lambda: np.zeros((8, 3, 3)))
    sub_centres_root: FloatArray = field(default_factory=lambda: np.zeros((8, 3)))
    connector2root: FloatArray = field(default_factory=lambda: np.zeros((20, 3, 3)))
    connector_positions_root: FloatArray = field(default_factory=lambda: np.zeros((20, 3)))
    backward: bool = False
    """Whether the chain is rooted at module 1's C3X (``movebw``) rather than C0X."""

    def connector_pose_world(self, connector: int) -> tuple[FloatArray, FloatArray]:
        """Rotation (3, 3) and origin (3,) of connector ``connector`` (0..19) in the world."""
        rot = self.root2world @ self.connector2root[connector]
        pos = self.root2world @ self.connector_positions_root[connector] + self.root_position
        return rot, pos


@dataclass
class Plate:
    """A plate: its node and either a world pose or the connector that carries it.

    The plate frame is :mod:`roombots.programs.plates`': origin at the plate's connector (the
    centre of its top face), x = that connector's outward normal, the slab
    ``-t <= x <= 0``; a held plate's frame is its connector's frame composed with
    ``roombots.programs.plates.PLATE2CONNECTOR`` (face to face).

    Attributes:
        plate2world: its pose (4, 4) (updated while carried).
        carrier: ``(metamodule index, connector index 0..19)`` while carried, else ``None``.
    """

    name: str
    handle: Any
    plate2world: FloatArray
    carrier: tuple[int, int] | None = None
    thickness: float = model.PLATE_SIZE[2]
    """Slab thickness (m): the frame's origin is on the top face."""


class RobotScene:
    """Everything drawn in one viser server's scene (shared by all its browsers)."""

    def __init__(
        self, server: viser.ViserServer, grid: GridInfo | None = None,
        settings: SceneSettings = SceneSettings(),
    ) -> None:
        self.server = server
        self.settings = settings
        self.grid = grid or GridInfo((-4, -4, -1), (9, 9, 6))
        self.robots: list[Metamodule] = []
        self.plates: dict[str, Plate] = {}
        self.obstacle_boxes: IntArray = np.zeros((0, 3), dtype=np.int64)
        self.cloud_boxes: IntArray = np.zeros((0, 3), dtype=np.int64)
        self.cloud_colliding: npt.NDArray[np.bool_] = np.zeros(0, dtype=bool)
        self.step_clouds: list[IntArray] = []
        self.step_handles: list[Any] = []
        self.shown_step: int = -1
        self._obstacle_handle: Any = None
        self._cloud_handle: Any = None
        self._lock = threading.RLock()
        self._unit_box = box_mesh()
        server.scene.set_up_direction("+z")
        self._draw_ground()

    # --- ground -----------------------------------------------------------
    def _draw_ground(self) -> None:
        g = self.grid
        lo = np.asarray(g.lo, dtype=np.float64) - 0.5
        hi = np.asarray(g.hi, dtype=np.float64) + 0.5
        width = float(hi[0] - lo[0]) * BOX
        depth = float(hi[1] - lo[1]) * BOX
        centre = (lo + hi) / 2.0 * BOX
        z = self.settings.floor_z
        # Lines on box boundaries: the grid node's origin sits on a box corner.
        self.server.scene.add_grid(
            "/grid", width=width, height=depth, plane="xy", cell_size=BOX,
            section_size=BOX * 5, cell_color=(190, 190, 190), section_color=(150, 150, 150),
            position=(float(centre[0]), float(centre[1]), z + 1e-4),
        )
        self.server.scene.add_box(
            "/floor", color=(235, 235, 232), dimensions=(width, depth, 0.002),
            position=(float(centre[0]), float(centre[1]), z - 0.001),
            cast_shadow=False, receive_shadow=True,
        )

    # --- metamodules -----------------------------------------------------------
    def add_metamodule(
        self, connection: model.Connection | str, q: npt.ArrayLike | None = None,
        root2world: npt.ArrayLike | None = None, root_position: npt.ArrayLike | None = None,
        opacity: float | None = None,
    ) -> int:
        """Draw a metamodule at joint vector ``q`` (rad), shape (6,); returns its index.

        ``root2world`` (3, 3) and ``root_position`` (3,) place its root frame in the world;
        ``opacity`` < 1 draws a ghost (e.g. the goal).
        """
        conn = model.Connection.parse(connection)
        rot = np.eye(3) if root2world is None else np.asarray(root2world, dtype=np.float64)
        pos = np.zeros(3) if root_position is None else np.asarray(root_position, np.float64)
        if rot.shape != (3, 3) or pos.shape != (3,):
            raise ValueError(
                f"root pose: expected a (3, 3) rotation and a (3,) position, got "
                f"{rot.shape} and {pos.shape}"
            )
        with self._lock:
            r = len(self.robots)
            base = f"/robots/{r}"
            frame = self.server.scene.add_frame(
                base, show_axes=False, wxyz=wxyz_from_matrix(rot), position=pos
            )
            subs = []
            for k in range(model.N_SUBMODULES):
                upper = bool(model.SUBMODULE_IS_UPPER[k])
                mesh = submodule_mesh(upper)
                colour = self.settings.module_colours[k // 4][int(upper)]
                subs.append(self.server.scene.add_mesh_simple(
                    f"{base}/sub{k}", mesh.vertices, mesh.faces, color=colour,
                    flat_shading=False, opacity=opacity, cast_shadow=opacity is None,
                ))
            disc = disc_mesh(0.026, 0.004)
            sub_end = int(CONNECTOR_SUBMODULE[model.END_CONNECTOR_INDEX])
            marker = self.server.scene.add_mesh_simple(
                f"{base}/sub{sub_end}/end", disc.vertices, disc.faces,
                color=self.settings.end_connector_colour,
                position=(model.HALF_CUBE - 0.002, 0.0, 0.0), opacity=opacity,
            )
            robot = Metamodule(conn, np.zeros(6), rot, pos, frame, subs, marker)
            self.robots.append(robot)
        self.set_pose(r, np.zeros(6) if q is None else q)
        return r

    def set_pose(
        self, robot: int, q: npt.ArrayLike, connection: str | None = None,
        backward: bool | None = None, root2world: npt.ArrayLike | None = None,
    ) -> None:
        """Place metamodule ``robot`` at joint vector ``q`` (rad), shape (6,).

        ``backward`` roots the chain at module 1's C3X (:mod:`roombots.model.backward`) instead
        of module 0's C0X; ``root2world`` (4, 4) moves its root frame in the world. Either
        left ``None`` keeps the previous value.
        """
        rb = self.robots[robot]
        if connection is not None:
            rb.connection = model.Connection.parse(connection)
        if backward is not None:
            rb.backward = bool(backward)
        if rb.backward:
            from roombots.model.backward import backward_kinematics

            fk = backward_kinematics(q, rb.connection)
        else:
            fk = forward_kinematics(q, rb.connection)
        wxyz = wxyz_from_matrix(fk.sub2root[0])
        with self.server.atomic(), self._lock:
            if root2world is not None:
                t = np.asarray(root2world, dtype=np.float64)
                if t.shape != (4, 4):
                    raise ValueError(f"root2world: expected shape (4, 4), got {t.shape}")
                rb.root2world, rb.root_position = t[:3, :3].copy(), t[:3, 3].copy()
                rb.frame.wxyz = wxyz_from_matrix(rb.root2world)
                rb.frame.position = rb.root_position
            rb.q = fk.q[0].copy()
            rb.sub2root = fk.sub2root[0]
            rb.sub_centres_root = fk.sub_centres_root[0]
            rb.connector2root = fk.connector2root[0]
            rb.connector_positions_root = fk.connector_positions_root[0]
            for k, handle in enumerate(rb.subs):
                handle.wxyz = wxyz[k]
                handle.position = fk.sub_centres_root[0, k]
            self._update_carried_plates(robot)

    # --- obstacles -----------------------------------------------------------
    def set_obstacles(self, boxes: npt.ArrayLike) -> None:
        """Draw the occupancy: boxes (N, 3); the floor row k = -1 in the floor colour."""
        b = _unique_boxes(boxes)
        with self._lock:
            self.obstacle_boxes = b
            if self._obstacle_handle is not None:
                self._obstacle_handle.remove()
                self._obstacle_handle = None
            if len(b):
                colours = np.where(
                    (b[:, 2] < 0)[:, None], self.settings.floor_colour,
                    self.settings.obstacle_colour,
                ).astype(np.uint8)
                self._obstacle_handle = self._batched_boxes(
                    "/obstacles", b, self.settings.obstacle_fill, colours, cast_shadow=False,
                )
            self._recolour_cloud()

    # --- clouds -----------------------------------------------------------
    def set_cloud(self, boxes: npt.ArrayLike | None) -> None:
        """Draw one cloud, boxes (M, 3), translucent; red where it meets an obstacle."""
        with self._lock:
            self.cloud_boxes = _unique_boxes([] if boxes is None else boxes)
            self._recolour_cloud()

    def _recolour_cloud(self) -> None:
        b = self.cloud_boxes
        self.cloud_colliding = _rows_in(b, self.obstacle_boxes)
        if self._cloud_handle is not None:
            self._cloud_handle.remove()
            self._cloud_handle = None
        if len(b):
            self._cloud_handle = self._cloud_mesh("/cloud", b, self.settings.cloud_opacity)

    def _cloud_mesh(self, name: str, boxes: IntArray, opacity: float) -> Any:
        hit = _rows_in(boxes, self.obstacle_boxes)
        colours = np.where(
            hit[:, None], self.settings.cloud_hit_colour, self.settings.cloud_colour
        ).astype(np.uint8)
        return self._batched_boxes(
            name, boxes, self.settings.cloud_fill, colours, opacity=opacity,
            cast_shadow=False,
        )

    def set_step_clouds(self, clouds: list[IntArray]) -> None:
        """Prepare the clouds of a path's steps (hidden until :meth:`show_step`)."""
        with self._lock:
            for h in self.step_handles:
                h.remove()
            self.step_clouds = [_unique_boxes(c) for c in clouds]
            self.step_handles = []
            for s, c in enumerate(self.step_clouds):
                h = self._cloud_mesh(f"/steps/{s}", c, self.settings.cloud_opacity)
                h.visible = False
                self.step_handles.append(h)
            self.shown_step = -1

    def show_step(self, step: int) -> None:
        """Show the clouds of steps 0..step: the current one clear, the past ones faint."""
        with self.server.atomic(), self._lock:
            if step == self.shown_step:
                return
            for s, h in enumerate(self.step_handles):
                h.visible = s <= step
                h.opacity = (
                    self.settings.cloud_opacity if s == step else self.settings.past_step_opacity
                )
            self.shown_step = step

    def visible_steps(self) -> list[int]:
        """Indices of the step clouds now visible."""
        return [s for s, h in enumerate(self.step_handles) if h.visible]

    # --- plates -----------------------------------------------------------
    def add_plate(self, name: str, plate2world: npt.ArrayLike | None = None) -> Plate:
        """A plate (0.22 × 0.22 × 0.0016 m) at ``plate2world`` (4, 4) (default: the origin)."""
        pose = np.eye(4) if plate2world is None else np.asarray(plate2world, dtype=np.float64)
        if pose.shape != (4, 4):
            raise ValueError(f"plate2world: expected shape (4, 4), got {pose.shape}")
        side, _, thickness = model.PLATE_SIZE
        with self._lock:
            if name in self.plates:
                self.plates[name].handle.remove()
            handle = self.server.scene.add_box(
                f"/plates/{name}", color=self.settings.plate_colour,
                dimensions=(thickness, side, side),
            )
            plate = Plate(name, handle, pose)
            self.plates[name] = plate
            self._place_plate(plate, pose)
            return plate

    def add_large_plate(self, name: str, size: tuple[float, float, float],
                        plate2world: npt.ArrayLike) -> Plate:
        """A large plate (issue 16) ``size = (lx, ly, t)`` (m) at ``plate2world`` (4, 4): the
        frame of :mod:`roombots.room.lift_plate` (origin at the centre of the top face, x the
        top face's normal, y along ``lx``, z along ``ly``)."""
        pose = np.asarray(plate2world, dtype=np.float64)
        if pose.shape != (4, 4):
            raise ValueError(f"plate2world: expected shape (4, 4), got {pose.shape}")
        lx, ly, t = (float(v) for v in size)
        if not all(v > 0 and np.isfinite(v) for v in (lx, ly, t)):
            raise ValueError(f"size: expected 3 positive sizes (lx, ly, t), got {size}")
        with self._lock:
            if name in self.plates:
                self.plates[name].handle.remove()
            handle = self.server.scene.add_box(
                f"/plates/{name}", color=self.settings.plate_colour, dimensions=(t, lx, ly),
            )
            plate = Plate(name, handle, pose, thickness=t)
            self.plates[name] = plate
            self._place_plate(plate, pose)
            return plate

    def clear_plates(self) -> None:
        """Remove every plate."""
        with self._lock:
            for plate in self.plates.values():
                plate.handle.remove()
            self.plates.clear()

    def set_plate_pose(self, name: str, plate2world: npt.ArrayLike) -> None:
        """Put plate ``name`` down at ``plate2world`` (4, 4); it is no longer carried."""
        with self._lock:
            plate = self.plates[name]
            plate.carrier = None
            self._place_plate(plate, np.asarray(plate2world, dtype=np.float64))

    def attach_plate(self, name: str, robot: int, connector: int) -> None:
        """Carry plate ``name`` on connector ``connector`` (0..19) of metamodule ``robot``."""
        if not 0 <= connector < 20:
            raise ValueError(f"connector: expected 0..19, got {connector}")
        with self._lock:
            self.plates[name].carrier = (robot, connector)
            self._update_carried_plates(robot)

    def detach_plate(self, name: str) -> None:
        """Leave plate ``name`` where it is."""
        with self._lock:
            self.plates[name].carrier = None

    def _place_plate(self, plate: Plate, plate2world: FloatArray) -> None:
        plate.plate2world = plate2world
        rot = plate2world[:3, :3]
        centre = plate2world[:3, 3] - rot[:, 0] * (plate.thickness / 2.0)
        plate.handle.wxyz = wxyz_from_matrix(rot)
        plate.handle.position = centre

    def _update_carried_plates(self, robot: int) -> None:
        from roombots.programs.plates import PLATE2CONNECTOR

        for plate in self.plates.values():
            if plate.carrier is None or plate.carrier[0] != robot:
                continue
            rot_c, pos_c = self.robots[robot].connector_pose_world(plate.carrier[1])
            self._place_plate(plate, transform(rot_c, pos_c) @ PLATE2CONNECTOR)

    # --- camera -----------------------------------------------------------
    def frame_camera(self, centre: npt.ArrayLike = (0.05, 0.0, 0.16)) -> None:
        """Point the initial camera (new browsers) at ``centre`` from the front right."""
        c = np.asarray(centre, dtype=np.float64)
        cam = self.server.initial_camera
        cam.look_at = tuple(c)
        cam.position = tuple(c + np.array([0.42, -0.55, 0.36]))
        cam.up = (0.0, 0.0, 1.0)

    # --- helpers -----------------------------------------------------------
    def _batched_boxes(
        self, name: str, boxes: IntArray, fill: float, colours: npt.NDArray[np.uint8],
        opacity: float | None = None, cast_shadow: bool = True,
    ) -> Any:
        n = len(boxes)
        wxyzs = np.tile(np.array([1.0, 0.0, 0.0, 0.0]), (n, 1))
        return self.server.scene.add_batched_meshes_simple(
            name, self._unit_box.vertices, self._unit_box.faces,
            batched_wxyzs=wxyzs, batched_positions=boxes.astype(np.float64) * BOX,
            batched_scales=np.full(n, fill * BOX), batched_colors=colours,
            opacity=opacity, cast_shadow=cast_shadow, flat_shading=True,
            side="double" if opacity is not None else "front",
        )


def _unique_boxes(boxes: npt.ArrayLike) -> IntArray:
    b = np.asarray(boxes, dtype=np.int64)
    if b.size == 0:
        return np.zeros((0, 3), dtype=np.int64)
    if b.ndim != 2 or b.shape[1] != 3:
        raise ValueError(f"boxes: expected shape (N, 3), got {b.shape}")
    return np.unique(b, axis=0)


def _rows_in(a: IntArray, b: IntArray) -> npt.NDArray[np.bool_]:
    """Whether each row of ``a`` (N, 3) is a row of ``b`` (M, 3)."""
    if len(a) == 0 or len(b) == 0:
        return np.zeros(len(a), dtype=bool)
    keys = {tuple(r) for r in b.tolist()}
    return np.array([tuple(r) in keys for r in a.tolist()], dtype=bool)
