"""A room in the viser scene (issue 14): solid boxes, site faces, room-frame metamodules and
box sets (step clouds, reservations).

The room is :class:`roombots.room.room.Room` (or its JSON, ``Room.from_json``): box (i, j, k)
has its centre at ``(i, j, k) * BOX`` in the room frame, drawn at ``origin`` (3,) metres in the
viewer's world (default: the world origin, so a floor at k = 0 rests on the viewer's floor
plane z = -BOX/2). Boxes are batched meshes (one scene node for all solid boxes, one for
all site faces): rooms up to 64 × 64 × 32 and more cost a few messages. Only solid boxes with
a free neighbour inside the room are drawn (the others cannot be seen).

A metamodule is drawn from its foothold (the held end ``C0X``/``C3X`` and its site [7]) and
its joints (rad, forward servo order) with
:func:`roombots.room.footholds.submodule_poses_world`, both ends the same way; a new pose only
moves the 8 submodule nodes and the two end-connector discs.

Names in the scene tree (``prefix`` default ``/room``)::

    /room                    the room frame (at ``origin``)
    /room/solid              batched solid boxes (grid plates grey, furniture brown)
    /room/sites              batched site faces (thin squares on the faces)
    /room/marks/<name>       a highlighted site (e.g. the walk's start and goal)
    /room/robots/<name>/sub<k>   submodule k (room frame)
    /room/robots/<name>/c0x, /c3x  the end connectors' discs (green when locked)
    /room/boxes/<name>       a box set of :meth:`RoomScene.show_boxes`

Usage::

    rs = RoomScene(server)
    handle = rs.show(room_json)                       # -> RoomHandle
    rs.set_robot("walker", "C0X", (1, 1, 1, 0, 0, -1, 0), q_rad)
    rs.show_boxes("step3", cloud_boxes, (60, 190, 110), 0.35)
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import viser

from roombots import model
from roombots.model.constants import BOX, FloatArray, IntArray
from roombots.model.kinematics import forward_kinematics
from roombots.room.footholds import Fixed, Foothold, check_site, root2world_matrices
from roombots.room.room import Room
from viewer.meshes import box_mesh, disc_mesh, submodule_mesh

Rgb = tuple[int, int, int]

_SIDES = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]],
                  dtype=np.int64)


@dataclass(frozen=True)
class RoomSceneSettings:
    """Colours and sizes of a drawn room."""

    plate_colour: Rgb = (168, 172, 178)
    """Solid boxes that carry sites (grid plates, grid walls)."""
    furniture_colour: Rgb = (150, 105, 65)
    """Solid boxes without sites (tables, ...)."""
    site_colour: Rgb = (70, 80, 95)
    start_colour: Rgb = (30, 170, 60)
    goal_colour: Rgb = (225, 40, 40)
    module_colours: tuple[tuple[Rgb, Rgb], tuple[Rgb, Rgb]] = (
        ((40, 90, 200), (140, 185, 245)),   # module 0: lower half, upper half
        ((215, 100, 20), (250, 195, 120)),  # module 1
    )
    free_end_colour: Rgb = (220, 20, 60)
    locked_end_colour: Rgb = (20, 200, 80)
    solid_fill: float = 0.98
    """Drawn solid box side as a fraction of BOX."""
    site_side: float = 0.7
    """Side of a drawn site face as a fraction of BOX."""
    site_thickness: float = 0.003
    """Thickness (m) of a drawn site face, standing out of the solid box's face."""
    mark_side: float = 0.9
    box_fill: float = 0.92


@dataclass(frozen=True)
class RoomHandle:
    """A room drawn by :meth:`RoomScene.show`.

    Attributes:
        room: the room.
        drawn_solid: the solid boxes drawn (those with a free neighbour), shape (N, 3).
        sites: every site (i, j, k, sx, sy, sz), shape (S, 6), each drawn as a face.
        solid_node, sites_node: the batched-mesh handles (``None`` when empty).
        origin: where room point (0, 0, 0) is in the viewer's world (m), shape (3,).
    """

    room: Room
    drawn_solid: IntArray
    sites: IntArray
    solid_node: Any
    sites_node: Any
    origin: FloatArray

    def site_centre(self, site: npt.ArrayLike) -> FloatArray:
        """The centre (3,) in the viewer's world of a site's face (6 or 7 numbers)."""
        s = np.asarray(site, dtype=np.float64).reshape(-1)[:6]
        return self.origin + (s[:3] + 0.5 * s[3:6]) * BOX


@dataclass
class RoomRobot:
    """A metamodule drawn in the room and its last pose (room frame).

    Attributes:
        foothold: the held end and its site.
        q: joints (rad), forward servo order, shape (6,).
        sub_rotations: the 8 submodule rotations, shape (8, 3, 3).
        sub_centres: the 8 submodule centres (m, room frame), shape (8, 3).
        connector_poses: C0X and C3X poses in the room, shape (2, 4, 4).
        locked: the ends drawn locked.
    """

    name: str
    connection: model.Connection
    foothold: Foothold
    q: FloatArray
    frame: Any
    subs: list[Any]
    ends: tuple[Any, Any]
    sub_rotations: FloatArray = field(default_factory=lambda: np.zeros((8, 3, 3)))
    sub_centres: FloatArray = field(default_factory=lambda: np.zeros((8, 3)))
    connector_poses: FloatArray = field(default_factory=lambda: np.zeros((2, 4, 4)))
    locked: frozenset[str] = frozenset()


def robot_pose(foothold: Foothold, q: npt.ArrayLike, connection: model.Connection | str
               ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The submodule rotations (8, 3, 3), centres (8, 3) and the C0X, C3X poses (2, 4, 4) in
    the room of a metamodule at joints ``q`` (rad), shape (6,), held at ``foothold``."""
    qb = np.asarray(q, dtype=np.float64).reshape(1, 6)
    fk = forward_kinematics(qb, connection)
    t = root2world_matrices(foothold, qb, connection)[0]
    rot = t[None, :3, :3] @ fk.sub2root[0]
    centre = fk.sub_centres_root[0] @ t[:3, :3].T + t[:3, 3]
    ends = np.zeros((2, 4, 4))
    for e, c in enumerate((model.ROOT_CONNECTOR_INDEX, model.END_CONNECTOR_INDEX)):
        ends[e, :3, :3] = fk.connector2root[0, c]
        ends[e, :3, 3] = fk.connector_positions_root[0, c]
        ends[e, 3, 3] = 1.0
    return rot, centre, t[None] @ ends


def wxyz_of(rot: npt.ArrayLike) -> FloatArray:
    """Quaternions (w, x, y, z) of rotations (..., 3, 3)."""
    from viewer.scene import wxyz_from_matrix

    return wxyz_from_matrix(rot)


def exposed_solid(room: Room) -> IntArray:
    """Solid boxes with at least one free 6-neighbour inside the room, shape (N, 3), in bit
    order (the others cannot be seen)."""
    solid = np.asarray(room.solid, dtype=bool)
    free = ~solid
    padded = np.zeros(tuple(n + 2 for n in solid.shape), dtype=bool)
    padded[1:-1, 1:-1, 1:-1] = free  # outside the room counts as not free
    near = np.zeros_like(solid)
    for s in _SIDES:
        sl = tuple(slice(1 + int(d), 1 + int(d) + n) for d, n in zip(s, solid.shape, strict=True))
        near |= padded[sl]
    mask = solid & near
    kk, jj, ii = np.nonzero(mask.transpose(2, 1, 0))  # sorted by k, j, i: bit order
    return np.stack([ii, jj, kk], axis=1).astype(np.int64)


def as_room(room: Room | dict[str, Any]) -> Room:
    """A :class:`Room` or its JSON (``Room.from_json``; ``ValueError`` naming the field)."""
    return room if isinstance(room, Room) else Room.from_json(room)


class RoomScene:
    """A room, its metamodules and box sets drawn under ``prefix`` of one viser server."""

    def __init__(self, server: viser.ViserServer, prefix: str = "/room",
                 origin: npt.ArrayLike = (0.0, 0.0, 0.0),
                 settings: RoomSceneSettings = RoomSceneSettings()) -> None:
        self.server = server
        self.prefix = prefix.rstrip("/")
        self.settings = settings
        self.origin = np.asarray(origin, dtype=np.float64).reshape(3)
        self.handle: RoomHandle | None = None
        self.robots: dict[str, RoomRobot] = {}
        self.box_sets: dict[str, tuple[IntArray, Any]] = {}
        self.marks: dict[str, tuple[tuple[int, ...], Any]] = {}
        self._lock = threading.RLock()
        self._unit_box = box_mesh()
        self._frame = server.scene.add_frame(self.prefix, show_axes=False,
                                             position=self.origin.copy())

    # --- the room -----------------------------------------------------------------------
    @property
    def room(self) -> Room | None:
        """The room shown, or ``None``."""
        return None if self.handle is None else self.handle.room

    @property
    def visible(self) -> bool:
        return bool(self._frame.visible)

    @visible.setter
    def visible(self, value: bool) -> None:
        self._frame.visible = bool(value)

    def show(self, room: Room | dict[str, Any]) -> RoomHandle:
        """Draw ``room`` (a :class:`Room` or its JSON), replacing the room shown, its marks,
        robots and box sets."""
        r = as_room(room)
        s = self.settings
        with self._lock:
            self.clear()
            solid = exposed_solid(r)
            solid_node = None
            if len(solid):
                colours = np.where(r.carries_sites(solid)[:, None], s.plate_colour,
                                   s.furniture_colour).astype(np.uint8)
                solid_node = self._batched(f"{self.prefix}/solid", solid.astype(np.float64) * BOX,
                                           np.full(len(solid), s.solid_fill * BOX), colours)
            sites = r.sites()
            sites_node = None
            if len(sites):
                centres, scales = self._site_faces(sites, s.site_side, s.site_thickness)
                sites_node = self._batched(
                    f"{self.prefix}/sites", centres, scales,
                    np.tile(np.array(s.site_colour, np.uint8), (len(sites), 1)))
            self.handle = RoomHandle(r, solid, sites, solid_node, sites_node, self.origin.copy())
            return self.handle

    def clear(self) -> None:
        """Remove the room, its marks, robots and box sets."""
        with self._lock:
            if self.handle is not None:
                for node in (self.handle.solid_node, self.handle.sites_node):
                    if node is not None:
                        node.remove()
                self.handle = None
            for name in list(self.robots):
                self.remove_robot(name)
            for name in list(self.box_sets):
                self.remove_boxes(name)
            for name in list(self.marks):
                self.unmark(name)

    def mark_site(self, name: str, site: npt.ArrayLike, colour: Rgb) -> Any:
        """Highlight a site (6 or 7 numbers) as a coloured face, replacing mark ``name``."""
        s = tuple(int(v) for v in np.asarray(site, dtype=np.int64).reshape(-1))
        if len(s) not in (6, 7):
            raise ValueError(f"{name}: expected a site of 6 or 7 integers, got {list(s)}")
        check_site(s, name, roll=len(s) == 7)
        with self._lock:
            centres, scales = self._site_faces(np.asarray([s[:6]]), self.settings.mark_side,
                                               2.0 * self.settings.site_thickness)
            node = self._batched(f"{self.prefix}/marks/{name}", centres, scales,
                                 np.array([colour], dtype=np.uint8))
            # a node of the same name replaces the old one in viser, and the entry is
            # swapped in one step: a reader of ``marks`` never sees the mark missing
            self.marks[name] = (s, node)
            return node

    def unmark(self, name: str) -> None:
        """Remove mark ``name`` (nothing when there is none)."""
        with self._lock:
            old = self.marks.pop(name, None)
            if old is not None:
                old[1].remove()

    # --- box sets -----------------------------------------------------------------------
    def show_boxes(self, name: str, boxes: npt.ArrayLike, color: Rgb,
                   opacity: float | None = None) -> Any:
        """Draw room boxes, shape (N, 3), as one batched mesh ``name`` (replacing it): a step
        cloud, a reservation, ...; ``opacity`` < 1 draws them translucent."""
        b = np.asarray(boxes, dtype=np.int64)
        b = np.zeros((0, 3), np.int64) if b.size == 0 else b
        if b.ndim != 2 or b.shape[1] != 3:
            raise ValueError(f"boxes: expected shape (N, 3), got {b.shape}")
        if opacity is not None and not 0.0 <= opacity <= 1.0:
            raise ValueError(f"opacity: expected 0..1, got {opacity}")
        with self._lock:
            self.remove_boxes(name)
            node = None
            if len(b):
                node = self._batched(
                    f"{self.prefix}/boxes/{name}", b.astype(np.float64) * BOX,
                    np.full(len(b), self.settings.box_fill * BOX),
                    np.tile(np.array(color, np.uint8), (len(b), 1)), opacity=opacity)
            self.box_sets[name] = (b, node)
            return node

    def remove_boxes(self, name: str) -> None:
        """Remove box set ``name`` (nothing when there is none)."""
        with self._lock:
            old = self.box_sets.pop(name, None)
            if old is not None and old[1] is not None:
                old[1].remove()

    # --- metamodules --------------------------------------------------------------------
    def set_robot(self, name: str, fixed: Fixed | str, site: npt.ArrayLike, q: npt.ArrayLike,
                  connection: model.Connection | str = model.DEFAULT_CONNECTION,
                  locked: tuple[str, ...] | None = None, opacity: float | None = None,
                  ) -> RoomRobot:
        """Draw (or move) metamodule ``name`` held at ``fixed`` on ``site`` [7] at joints ``q``
        (rad), shape (6,); ``locked`` names the ends drawn locked (default: the held one).
        The site need not be a site of the room (a robot may stand on another one)."""
        conn = model.Connection.parse(connection)
        foothold = Foothold(Fixed.parse(fixed), check_site(site, "site"))  # type: ignore[arg-type]
        qv = np.asarray(q, dtype=np.float64).reshape(-1)
        if qv.shape != (6,) or not np.all(np.isfinite(qv)):
            raise ValueError(f"q: expected 6 finite joint values (rad), got {qv.tolist()}")
        lock = frozenset((foothold.fixed.value,) if locked is None else locked)
        if not lock <= {"C0X", "C3X"}:
            raise ValueError(f"locked: expected C0X and/or C3X, got {sorted(lock)}")
        rot, centre, ends = robot_pose(foothold, qv, conn)
        wxyz = wxyz_of(rot)
        with self._lock:
            rb = self.robots.get(name)
            if rb is None:
                rb = self._add_robot(name, conn, foothold, qv, opacity)
            with self.server.atomic():
                for k, h in enumerate(rb.subs):
                    h.wxyz = wxyz[k]
                    h.position = centre[k]
                ewxyz = wxyz_of(ends[:, :3, :3])
                for e, h in enumerate(rb.ends):
                    # the disc sits on the connector face, its axis the outward normal
                    h.wxyz = ewxyz[e]
                    h.position = ends[e, :3, 3] - 0.002 * ends[e, :3, 0]
                    h.color = (self.settings.locked_end_colour if ("C0X", "C3X")[e] in lock
                               else self.settings.free_end_colour)
            rb.connection, rb.foothold, rb.q, rb.locked = conn, foothold, qv.copy(), lock
            rb.sub_rotations, rb.sub_centres, rb.connector_poses = rot, centre, ends
            return rb

    def _add_robot(self, name: str, conn: model.Connection, foothold: Foothold,
                   q: FloatArray, opacity: float | None) -> RoomRobot:
        base = f"{self.prefix}/robots/{name}"
        frame = self.server.scene.add_frame(base, show_axes=False)
        subs = []
        for k in range(model.N_SUBMODULES):
            upper = bool(model.SUBMODULE_IS_UPPER[k])
            mesh = submodule_mesh(upper)
            subs.append(self.server.scene.add_mesh_simple(
                f"{base}/sub{k}", mesh.vertices, mesh.faces,
                color=self.settings.module_colours[k // 4][int(upper)],
                flat_shading=False, opacity=opacity, cast_shadow=opacity is None))
        disc = disc_mesh(0.026, 0.004)
        ends = tuple(self.server.scene.add_mesh_simple(
            f"{base}/{e}", disc.vertices, disc.faces, color=self.settings.free_end_colour,
            opacity=opacity) for e in ("c0x", "c3x"))
        rb = RoomRobot(name, conn, foothold, q, frame, subs, (ends[0], ends[1]))
        self.robots[name] = rb
        return rb

    def remove_robot(self, name: str) -> None:
        """Remove metamodule ``name`` (nothing when there is none)."""
        with self._lock:
            rb = self.robots.pop(name, None)
            if rb is not None:
                rb.frame.remove()

    # --- picking ------------------------------------------------------------------------
    def pick_site(self, ray_origin: npt.ArrayLike, ray_direction: npt.ArrayLike,
                  max_distance: float = 50.0) -> tuple[int, ...] | None:
        """The site (i, j, k, sx, sy, sz) a click ray (viewer world) points at: the face of
        the first solid box of the room it enters from a free box, when that face carries a
        site; else ``None``."""
        if self.handle is None:
            return None
        r = self.handle.room
        o = np.asarray(ray_origin, dtype=np.float64).reshape(3) - self.origin
        d = np.asarray(ray_direction, dtype=np.float64).reshape(3)
        norm = float(np.linalg.norm(d))
        if not norm > 0 or not np.all(np.isfinite(o)) or not np.all(np.isfinite(d)):
            raise ValueError(f"ray: expected a finite origin and a non-zero direction, got "
                             f"{o.tolist()}, {d.tolist()}")
        d = np.where(np.abs(d / norm) < 1e-12, 0.0, d / norm)
        lo_m = -0.5 * BOX * np.ones(3)
        hi_m = (np.asarray(r.shape, dtype=np.float64) - 0.5) * BOX
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (lo_m - o) / d, (hi_m - o) / d
        t_near = np.where(d == 0, -np.inf, np.minimum(t1, t2))
        t_far = np.where(d == 0, np.inf, np.maximum(t1, t2))
        if np.any((d == 0) & ((o < lo_m) | (o > hi_m))):
            return None
        t_enter, t_exit = max(0.0, float(t_near.max())), min(max_distance, float(t_far.min()))
        if t_enter > t_exit:
            return None
        p = o + d * (t_enter + 1e-9)
        cell = [min(max(math.floor(p[a] / BOX + 0.5), 0), r.shape[a] - 1) for a in range(3)]
        step = [1 if d[a] > 0 else -1 for a in range(3)]
        t_max = [math.inf if d[a] == 0 else ((cell[a] + 0.5 * step[a]) * BOX - o[a]) / d[a]
                 for a in range(3)]
        t_delta = [math.inf if d[a] == 0 else BOX / abs(d[a]) for a in range(3)]
        solid = r.solid
        previous: tuple[int, int, int] | None = None
        while True:
            box = (cell[0], cell[1], cell[2])
            if solid[box]:
                if previous is None:
                    return None
                site = (*previous, *(b - a for a, b in zip(previous, box, strict=True)))
                return site if r.is_site(np.asarray(site)) else None
            previous = box
            a = int(np.argmin(t_max))
            if t_max[a] > t_exit:
                return None
            cell[a] += step[a]
            t_max[a] += t_delta[a]
            if not 0 <= cell[a] < r.shape[a]:
                return None

    # --- camera -------------------------------------------------------------------------
    def frame_camera(self, clients: bool = False) -> None:
        """Point the initial camera (new browsers; with ``clients`` the connected ones too) at
        the room from the front right."""
        if self.handle is None:
            return
        size = np.asarray(self.handle.room.shape, dtype=np.float64) * BOX
        centre = self.origin + 0.5 * size - 0.5 * BOX
        centre[2] = self.origin[2] + 0.25 * size[2]
        span = float(np.linalg.norm(size))
        position = centre + span * np.array([0.55, -0.9, 0.75])
        if clients:
            for client in self.server.get_clients().values():
                # position first: setting it moves look_at along (viser's CameraHandle)
                client.camera.up_direction = (0.0, 0.0, 1.0)
                client.camera.position = position
                client.camera.look_at = centre
        cam = self.server.initial_camera
        cam.look_at = tuple(centre)
        cam.position = tuple(position)
        cam.up = (0.0, 0.0, 1.0)

    # --- helpers ------------------------------------------------------------------------
    def _site_faces(self, sites: IntArray, side: float, thickness: float
                    ) -> tuple[FloatArray, FloatArray]:
        """Centres (S, 3) and per-axis sizes (S, 3) of thin squares on the site faces, standing
        ``thickness`` out of the solid box into the free box."""
        s = np.asarray(sites, dtype=np.float64).reshape(-1, 6)
        n = s[:, 3:6]
        centres = (s[:, :3] + 0.5 * n) * BOX - n * (0.5 * thickness)
        scales = np.where(n != 0, thickness, side * BOX)
        return centres, scales

    def _batched(self, name: str, positions: FloatArray, scales: FloatArray,
                 colours: npt.NDArray[np.uint8], opacity: float | None = None) -> Any:
        n = len(positions)
        return self.server.scene.add_batched_meshes_simple(
            name, self._unit_box.vertices, self._unit_box.faces,
            batched_wxyzs=np.tile(np.array([1.0, 0.0, 0.0, 0.0]), (n, 1)),
            batched_positions=positions, batched_scales=scales, batched_colors=colours,
            opacity=opacity, cast_shadow=False, flat_shading=True,
            side="double" if opacity is not None else "front")
