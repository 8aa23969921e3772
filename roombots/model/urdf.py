"""URDF export of a metamodule: one link per submodule, 6 continuous joints.

Links: ``root`` (the root frame), ``sub0`` … ``sub7`` (each submodule's local
frame, origin at its element's centre, as in :mod:`roombots.model.kinematics`) and
``end_connector`` (module 1's C3X frame). Joints: ``root_fixed`` (fixed, root ->
sub0, rotation ``ROOT_ELEMENT2ROOT``), the six continuous joints in the order of
:data:`roombots.model.constants.JOINT_NAMES` (S joints about the diagonal ``n``, M joints
about X with the element step ``BOX`` along X in their origin), ``connection``
(fixed, sub3 -> sub4: step ``BOX`` along X and the connection roll about X) and
``end`` (fixed, sub7 -> end_connector, ``HALF_CUBE`` along X).

Inertia: every submodule link has an ``<inertial>``: its mass, centre of mass and inertia
tensor are those of its mesh (:func:`link_inertials`) at a uniform density chosen so that a
module (four submodules) weighs ``module_mass`` (default :data:`MODULE_MASS_KG`, 1.4 kg: the
report gives no mass). At 1.4 kg the density is about 698 kg/m³ (a hollow shell with motors,
not a solid). ``root`` and ``end_connector`` are frames without mass.

Geometry: the two submodule meshes (``submodule_lower.stl``,
``submodule_upper.stl``, local frame) written by :func:`write_meshes`; the URDF
names them by ``mesh_prefix`` + file name (a directory relative to the URDF
file, an absolute path or a ``package://`` URI). Pure apart from
:func:`write_meshes` / :func:`write_urdf`, which write files.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
from scipy.spatial.transform import Rotation

from roombots import model
from roombots.model.constants import BOX, HALF_CUBE, Connection
from roombots.model.solids import DEFAULT_MESH, MeshSettings, submodule_mesh

MESH_FILES = {False: "submodule_lower.stl", True: "submodule_upper.stl"}
"""Mesh file name of the lower (``n·p < 0``) and upper half."""

_COLOURS = ("0.15 0.35 0.75 1", "0.90 0.50 0.10 1")  # module 0 blue, module 1 orange

MODULE_MASS_KG = 1.4
"""Default mass of one module (two elements, four submodules), kg. The report states no mass;
1.4 kg is that of a Roombots module of the published hardware, about."""


@dataclass(frozen=True)
class Inertial:
    """Mass properties of one submodule link, in its local frame (origin at the element centre).

    Attributes:
        mass: kg.
        centre_of_mass: shape (3,), m.
        inertia: inertia tensor about the centre of mass, axes of the link frame, shape (3, 3),
            kg·m².
    """

    mass: float
    centre_of_mass: tuple[float, float, float]
    inertia: tuple[tuple[float, float, float], ...]


def link_inertials(
    module_mass: float = MODULE_MASS_KG, settings: MeshSettings = DEFAULT_MESH
) -> dict[bool, Inertial]:
    """Mass properties of the lower (``False``) and upper (``True``) submodule, from their
    meshes at the uniform density that makes a module (two lower and two upper submodules)
    weigh ``module_mass`` (kg); so the metamodule weighs ``2 * module_mass``."""
    if not (isinstance(module_mass, (int, float)) and math.isfinite(module_mass)
            and module_mass > 0):
        raise ValueError(f"module_mass: expected a positive number of kg, got {module_mass!r}")
    meshes = {upper: submodule_mesh(upper, settings) for upper in (False, True)}
    density = float(module_mass) / (2.0 * float(meshes[False].volume + meshes[True].volume))
    out = {}
    for upper, mesh in meshes.items():
        # trimesh: mass properties at density 1 (volume, centre of mass, inertia about it)
        props = mesh.mass_properties
        com = np.asarray(props["center_mass"], dtype=np.float64)
        inertia = density * np.asarray(props["inertia"], dtype=np.float64)
        inertia = 0.5 * (inertia + inertia.T)
        out[upper] = Inertial(
            mass=density * float(props["volume"]),
            centre_of_mass=(float(com[0]), float(com[1]), float(com[2])),
            inertia=tuple((float(r[0]), float(r[1]), float(r[2])) for r in inertia),
        )
    return out


def _inertial_xml(inertial: Inertial) -> str:
    i = inertial.inertia
    return (f"<inertial>{_origin(xyz=inertial.centre_of_mass)}"
            f'<mass value="{inertial.mass!r}"/>'
            f'<inertia ixx="{i[0][0]!r}" ixy="{i[0][1]!r}" ixz="{i[0][2]!r}" '
            f'iyy="{i[1][1]!r}" iyz="{i[1][2]!r}" izz="{i[2][2]!r}"/></inertial>')


def _fmt(values: object) -> str:
    return " ".join(repr(float(v)) for v in np.asarray(values, dtype=np.float64).ravel())


def _origin(xyz: object = (0.0, 0.0, 0.0), rpy: object = (0.0, 0.0, 0.0)) -> str:
    return f'<origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>'


def urdf_xml(
    connection: Connection | str = model.DEFAULT_CONNECTION,
    mesh_prefix: str = "meshes/",
    name: str | None = None,
    module_mass: float = MODULE_MASS_KG,
    settings: MeshSettings = DEFAULT_MESH,
) -> str:
    """The URDF document (a string) of a metamodule with this connection type.

    ``mesh_prefix`` is put in front of the mesh file names (include the
    trailing ``/``). ``module_mass`` (kg, > 0) sets the links' masses (see
    :func:`link_inertials`, computed from the meshes of ``settings``).
    """
    conn = Connection.parse(connection)
    inertials = link_inertials(module_mass, settings)
    robot = name or f"roombots_metamodule_{conn.value}"
    n = _fmt(model.DIAGONAL)
    with warnings.catch_warnings():  # ROOT_ELEMENT2ROOT is at the gimbal lock; the angles are exact
        warnings.simplefilter("ignore", UserWarning)
        root_rpy = Rotation.from_matrix(model.ROOT_ELEMENT2ROOT).as_euler("xyz")
    lines = [
        '<?xml version="1.0"?>',
        f"<robot name={quoteattr(robot)}>",
        *(f'  <material name="module{m}"><color rgba="{c}"/></material>'
          for m, c in enumerate(_COLOURS)),
        '  <link name="root"/>',
    ]
    for k in range(model.N_SUBMODULES):
        upper = bool(model.SUBMODULE_IS_UPPER[k])
        mesh = quoteattr(mesh_prefix + MESH_FILES[upper])
        geometry = f"<geometry><mesh filename={mesh}/></geometry>"
        lines += [
            f'  <link name="sub{k}">',
            f"    {_inertial_xml(inertials[upper])}",
            f'    <visual>{_origin()}{geometry}<material name="module{k // 4}"/></visual>',
            f"    <collision>{_origin()}{geometry}</collision>",
            "  </link>",
        ]
    lines += [
        '  <link name="end_connector"/>',
        '  <joint name="root_fixed" type="fixed"><parent link="root"/><child link="sub0"/>'
        f"{_origin(rpy=root_rpy)}</joint>",
    ]
    for m in range(2):
        s1, mm, s2 = model.JOINT_NAMES[3 * m: 3 * m + 3]
        k = 4 * m
        lines += [
            f'  <joint name="{s1}" type="continuous"><parent link="sub{k}"/>'
            f'<child link="sub{k + 1}"/>{_origin()}<axis xyz="{n}"/></joint>',
            f'  <joint name="{mm}" type="continuous"><parent link="sub{k + 1}"/>'
            f'<child link="sub{k + 2}"/>{_origin(xyz=(BOX, 0, 0))}<axis xyz="1 0 0"/></joint>',
            f'  <joint name="{s2}" type="continuous"><parent link="sub{k + 2}"/>'
            f'<child link="sub{k + 3}"/>{_origin()}<axis xyz="{n}"/></joint>',
        ]
        if m == 0:
            lines.append(
                '  <joint name="connection" type="fixed"><parent link="sub3"/>'
                f'<child link="sub4"/>{_origin(xyz=(BOX, 0, 0), rpy=(conn.roll, 0, 0))}</joint>'
            )
    lines += [
        '  <joint name="end" type="fixed"><parent link="sub7"/><child link="end_connector"/>'
        f"{_origin(xyz=(HALF_CUBE, 0, 0))}</joint>",
        "</robot>",
        "",
    ]
    return "\n".join(lines)


def write_meshes(directory: str | Path, settings: MeshSettings = DEFAULT_MESH) -> list[Path]:
    """Write the two submodule meshes (binary STL) into ``directory``; returns their paths."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for upper, filename in MESH_FILES.items():
        path = out / filename
        submodule_mesh(upper, settings).export(path, file_type="stl")
        paths.append(path)
    return paths


def write_urdf(
    path: str | Path,
    connection: Connection | str = model.DEFAULT_CONNECTION,
    mesh_subdir: str = "meshes",
    settings: MeshSettings = DEFAULT_MESH,
    module_mass: float = MODULE_MASS_KG,
) -> Path:
    """Write ``path`` and its meshes in ``mesh_subdir`` next to it (relative references)."""
    p = Path(path)
    if mesh_subdir.startswith("/") or ".." in Path(mesh_subdir).parts:
        raise ValueError(f"mesh_subdir: expected a relative sub-directory, got {mesh_subdir!r}")
    prefix = f"{mesh_subdir.rstrip('/')}/" if mesh_subdir else ""
    text = urdf_xml(connection, prefix, module_mass=module_mass, settings=settings)
    write_meshes(p.parent / mesh_subdir, settings)
    p.write_text(text)
    return p
