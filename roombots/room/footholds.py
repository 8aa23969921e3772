"""Sites, footholds and where a held metamodule stands in the room.

ROOMBOTS_MODEL.md, "Room, sites and footholds":

- ``site i j k sx sy sz r`` is the target frame of ``reach i j k sx sy sz r`` counted in the
  room (:func:`site2world`, by :func:`roombots.model.ik.target_from_reach`);
- a :class:`Foothold` is (fixed connector, site): module 0's C0X or module 1's C3X locked on
  the site and held still;
- C0X fixed: the root frame is placed in the room by the rigid motion mapping the root-frame
  target ``0 0 0 0 0 -1 0`` (where C0X is in every root frame) onto the site frame
  (:func:`root2world`): a cube rotation and a whole-box shift (:class:`Placement`);
- C3X fixed: submodule poses in the room are ``site2world · inverse(C3X2root(q)) ·
  sub2root(q)`` (:func:`c3x_root2world`, :func:`submodule_poses_world`).

The stored clouds serve both ends (docs/room.md, "The backward chain"): with C3X held, the
metamodule is the forward chain of the reversed joint vector ``q[::-1]``, same connection,
in the frame :func:`cloud2world` places in the room (again a cube rotation and a whole-box
shift: the backward root frame of :mod:`roombots.model.backward` turned by RZ90). So for
either foothold a move ``q_a -> q_b`` sweeps ``cloud2world(f).apply(cloud(cloud_q(f, q_a) ->
cloud_q(f, q_b)).boxes)`` in the room.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from functools import lru_cache
from typing import Final

import numpy as np
import numpy.typing as npt

from roombots.model.backward import RZ90
from roombots.model.constants import BOX, Connection, FloatArray, IntArray
from roombots.model.ik import target_from_reach
from roombots.model.kinematics import as_joint_batch, forward_kinematics
from roombots.room.placement import Placement, rotation_index
from roombots.room.room import Room

Site = tuple[int, int, int, int, int, int, int]
"""A site with its roll: (i, j, k, sx, sy, sz, r), r in 0..3."""

ROOT_TARGET: Final = (0, 0, 0, 0, 0, -1, 0)
"""Where C0X is in every root frame (and C3X in the backward root frame), as reach args."""
_ROOT_TARGET2ROOT: Final = target_from_reach(ROOT_TARGET)
RZ90_PLACEMENT: Final = Placement(rotation_index(RZ90), (0, 0, 0))
"""The backward root frame from the frame of the reversed forward chain (+π/2 about z)."""


class Fixed(enum.StrEnum):
    """Which end of the metamodule is locked and held still."""

    C0X = "C0X"
    """Module 0's root connector: the forward chain."""
    C3X = "C3X"
    """Module 1's end connector: the backward chain."""

    @classmethod
    def parse(cls, value: object, name: str = "fixed") -> Fixed:
        """``Fixed`` from its name, with an error saying what was expected."""
        if isinstance(value, Fixed):
            return value
        try:
            return cls(str(value).upper())
        except ValueError:
            raise ValueError(
                f"{name}: expected one of {[f.value for f in cls]}, got {value!r}"
            ) from None

    @property
    def other(self) -> Fixed:
        """The other end."""
        return Fixed.C3X if self is Fixed.C0X else Fixed.C0X


def check_site(site: object, name: str = "site", roll: bool = True) -> tuple[int, ...]:
    """A site as a tuple of ints: (i, j, k, sx, sy, sz, r) with r reduced to 0..3, or
    (i, j, k, sx, sy, sz) with ``roll=False``; the side must be a unit axis. Else
    ``ValueError`` naming ``name``. Only the form is checked (see :func:`check_site_in`)."""
    n = 7 if roll else 6
    what = "[i, j, k, sx, sy, sz, r]" if roll else "[i, j, k, sx, sy, sz]"
    if not isinstance(site, list | tuple | np.ndarray) or len(site) != n:
        raise ValueError(f"{name}: expected {n} integers {what}, got {_show(site)}")
    vals = []
    for v in site:
        if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
            raise ValueError(f"{name}: expected {n} integers {what}, got {_show(site)}")
        if not float(v).is_integer():
            raise ValueError(f"{name}: expected {n} integers {what}, got {_show(site)}")
        vals.append(int(v))
    side = vals[3:6]
    if sorted(abs(v) for v in side) != [0, 0, 1]:
        raise ValueError(f"{name}: expected the side (sx, sy, sz) to be a unit axis such as "
                         f"(0, 0, -1), got {tuple(side)}")
    if roll:
        vals[6] %= 4
    return tuple(vals)


def _show(v: object) -> str:
    if isinstance(v, np.ndarray):
        return repr(v.tolist())
    return repr(v)


def check_site_in(room: Room, site: object, name: str = "site", roll: bool = True
                  ) -> tuple[int, ...]:
    """:func:`check_site`, and the site must be a site of ``room``: a free box of the room
    whose side (sx, sy, sz) faces a site-carrying solid box."""
    s = check_site(site, name, roll)
    box = np.array(s[:3])
    solid = box + np.array(s[3:6])
    if not room.contains(box)[0]:
        raise ValueError(f"{name}: box {list(s[:3])} is outside the room "
                         f"[0, 0, 0]..{[v - 1 for v in room.shape]}")
    if room.is_solid(box)[0]:
        raise ValueError(f"{name}: box {list(s[:3])} is solid; a site is on a free box")
    if not room.carries_sites(solid)[0]:
        what = "outside the room" if not room.contains(solid)[0] else (
            "solid without sites" if room.is_solid(solid)[0] else "free")
        raise ValueError(f"{name}: no site on side {list(s[3:6])} of box {list(s[:3])}: the "
                         f"box {solid.tolist()} it faces is {what}")
    return s


def site2world(site: object) -> FloatArray:
    """The site frame in the room, shape (4, 4): the target frame of ``reach`` with the
    same 7 arguments, counted in the room."""
    s = check_site(site)
    return target_from_reach(np.asarray(s, dtype=np.float64))


@dataclass(frozen=True)
class Foothold:
    """One end of the metamodule locked on a site and held still.

    Attributes:
        fixed: the held connector (module 0's C0X or module 1's C3X).
        site: (i, j, k, sx, sy, sz, r), r in 0..3.
    """

    fixed: Fixed
    site: Site

    def __post_init__(self) -> None:
        object.__setattr__(self, "fixed", Fixed.parse(self.fixed))
        object.__setattr__(self, "site", check_site(self.site))

    @classmethod
    def on(cls, room: Room, fixed: object, site: object) -> Foothold:
        """A foothold checked against ``room`` (the site must be one of its sites)."""
        return cls(Fixed.parse(fixed), check_site_in(room, site))  # type: ignore[arg-type]

    def site2world(self) -> FloatArray:
        """The site frame in the room, shape (4, 4)."""
        return site2world(self.site)


def site_placement(site: object) -> Placement:
    """The placement mapping the root-frame target ``0 0 0 0 0 -1 0`` onto the site frame:
    ``site2world · inverse(target2root)``, a cube rotation and the shift (i, j, k).

    It is ``root2world`` of a C0X foothold and ``bw2world`` (the backward root frame of
    :mod:`roombots.model.backward`) of a C3X foothold on that site."""
    return _site_placement(check_site(site))


@lru_cache(maxsize=1 << 16)
def _site_placement(site: tuple[int, ...]) -> Placement:
    # The rotation depends on the side and roll only; the shift is the site's box (the root
    # box is the site's free box): one reference placement per side and roll.
    return Placement(_site_rotation(site[3:]), (site[0], site[1], site[2]))


@lru_cache(maxsize=64)
def _site_rotation(side_roll: tuple[int, ...]) -> int:
    p = _site_placement_of_matrix((0, 0, 0, *side_roll))
    assert p.shift == (0, 0, 0)
    return p.rotation_index


def _site_placement_of_matrix(site: tuple[int, ...]) -> Placement:
    """The placement from its definition, ``site2world · inverse(target2root)``."""
    t = target_from_reach(np.asarray(site, dtype=np.float64)) @ np.linalg.inv(_ROOT_TARGET2ROOT)
    return Placement.from_matrix(t)


@lru_cache(maxsize=1 << 16)
def _cloud_placement(fixed: Fixed, site: tuple[int, ...]) -> Placement:
    p = _site_placement(site)
    return p if fixed is Fixed.C0X else p.compose(RZ90_PLACEMENT)


def root2world(foothold: Foothold) -> Placement:
    """Where a C0X foothold's root frame is in the room (box to box)."""
    if foothold.fixed is not Fixed.C0X:
        raise ValueError("foothold: root2world is a fixed placement only with C0X held; with "
                         "C3X held use c3x_root2world(q) or cloud2world")
    return site_placement(foothold.site)


def cloud2world(foothold: Foothold) -> Placement:
    """The frame of the stored clouds that serve this foothold, placed in the room.

    C0X: the root frame (``root2world``). C3X: the frame of the forward chain of the
    reversed joint vector, i.e. ``bw2world · RZ90`` (docs/room.md)."""
    return _cloud_placement(foothold.fixed, foothold.site)


def cloud_q(foothold: Foothold | Fixed, q: npt.ArrayLike) -> FloatArray:
    """The joint vectors (..., 6) whose stored (forward, root-frame) clouds serve ``q`` for
    this foothold: ``q`` itself with C0X held, ``q[..., ::-1]`` with C3X held."""
    fixed = foothold.fixed if isinstance(foothold, Foothold) else Fixed.parse(foothold)
    a = np.asarray(q, dtype=np.float64)
    return a.copy() if fixed is Fixed.C0X else a[..., ::-1].copy()


def c3x_root2world(site: object, q: npt.ArrayLike, connection: Connection | str
                   ) -> FloatArray:
    """With C3X held on ``site``: the transform placing the root frame of pose ``q`` in the
    room, ``site2world · inverse(C3X2root(q))``, shape (N, 4, 4) for q (N, 6) or (6,)."""
    fk = forward_kinematics(as_joint_batch(q), connection)
    return site2world(site)[None] @ np.linalg.inv(fk.end_transform())


def root2world_matrices(foothold: Foothold, q: npt.ArrayLike, connection: Connection | str
                        ) -> FloatArray:
    """The root frame of pose ``q`` in the room for either foothold, shape (N, 4, 4)."""
    if foothold.fixed is Fixed.C0X:
        n = len(as_joint_batch(q))
        return np.repeat(root2world(foothold).matrix()[None], n, axis=0)
    return c3x_root2world(foothold.site, q, connection)


def submodule_poses_world(foothold: Foothold, q: npt.ArrayLike, connection: Connection | str
                          ) -> tuple[FloatArray, FloatArray]:
    """Rotations (N, 8, 3, 3) and centres (N, 8, 3) of the 8 submodules in the room, for q
    (N, 6) or (6,) held at ``foothold`` (C3X: ``site2world · inverse(C3X2root(q)) ·
    sub2root(q)``)."""
    qb = as_joint_batch(q)
    fk = forward_kinematics(qb, connection)
    t = root2world_matrices(foothold, qb, connection)
    rot = t[:, None, :3, :3] @ fk.sub2root
    centre = np.einsum("nab,nkb->nka", t[:, :3, :3], fk.sub_centres_root) + t[:, None, :3, 3]
    return rot, centre


def element_centres_world(foothold: Foothold, q: npt.ArrayLike, connection: Connection | str
                          ) -> FloatArray:
    """Centres of the 4 elements in the room, in chain order, shape (N, 4, 3)."""
    _, centre = submodule_poses_world(foothold, q, connection)
    return centre[:, ::2]


def element_boxes_world(foothold: Foothold, q: npt.ArrayLike, connection: Connection | str
                        ) -> IntArray:
    """Room box of each element (nearest box centre), shape (N, 4, 3)."""
    return np.rint(element_centres_world(foothold, q, connection) / BOX).astype(np.int64)


def connector2world(foothold: Foothold, q: npt.ArrayLike, connection: Connection | str,
                    connector: int) -> FloatArray:
    """Pose of connector ``connector`` (0..19) in the room, shape (N, 4, 4)."""
    qb = as_joint_batch(q)
    fk = forward_kinematics(qb, connection)
    c = np.zeros((len(qb), 4, 4))
    c[:, :3, :3] = fk.connector2root[:, connector]
    c[:, :3, 3] = fk.connector_positions_root[:, connector]
    c[:, 3, 3] = 1.0
    return root2world_matrices(foothold, qb, connection) @ c
