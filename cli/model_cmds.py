"""Model subcommands: ``fk``, ``shapes``, ``ik`` and ``urdf``."""

from __future__ import annotations

import argparse
from typing import Any

from cli.common import add_connection, add_units, joints_rad, print_json, rounded


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the model subcommands."""
    p = sub.add_parser("fk", help="forward kinematics of one joint vector")
    add_connection(p)
    add_units(p)
    p.add_argument("joints", nargs=6, type=float, metavar="Q", help="six joint values")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=run_fk)

    p = sub.add_parser("shapes", help="list the 1296 shape positions of a connection type")
    add_connection(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=run_shapes)

    p = sub.add_parser(
        "ik",
        help="inverse kinematics of the end connector (exit status 1 unless reached)",
        description="Joint vector that puts the end connector (module 1's C3X) on a target "
        "frame: a reach instruction (box i j k, side sx sy sz, roll r in π/2) or a position "
        "and a rotation (9 numbers, row by row, columns normal/reference/cross).",
    )
    add_connection(p)
    add_units(p)
    target = p.add_mutually_exclusive_group(required=True)
    target.add_argument("--reach", nargs=7, type=float, metavar="A",
                        help="reach arguments: i j k sx sy sz r")
    target.add_argument("--position", nargs=3, type=float, metavar="X",
                        help="target origin (m), with --rotation")
    p.add_argument("--rotation", nargs=9, type=float, metavar="R",
                   help="target rotation, 9 numbers row by row (with --position)")
    p.add_argument("--seed", nargs=6, type=float, metavar="Q",
                   help="current joint vector, in --units")
    p.add_argument("--position-tolerance", type=float, default=None, metavar="M",
                   help="position tolerance (m, default 0.005)")
    p.add_argument("--orientation-tolerance", type=float, default=None, metavar="RAD",
                   help="orientation tolerance (rad, default 0.01)")
    p.add_argument("--backward", action="store_true",
                   help="reachbw: C0X to the target, rooted at the locked C3X (backward frame)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=run_ik)

    p = sub.add_parser(
        "urdf",
        help="URDF of a metamodule (one link per submodule, 6 continuous joints)",
        description="Write the URDF of a metamodule. With --out, the meshes go to meshes/ next "
        "to it (relative references); otherwise the URDF goes to standard output and the "
        "meshes to --mesh-dir, referenced by absolute path.",
    )
    add_connection(p)
    p.add_argument("--out", type=str, default=None, metavar="PATH", help="URDF file to write")
    p.add_argument("--mesh-dir", type=str, default="meshes", metavar="DIR",
                   help="mesh directory in stdout mode (default %(default)s)")
    p.add_argument("--module-mass", type=float, default=None, metavar="KG",
                   help="mass of one module (kg), the links' density follows from it "
                   "(default 1.4, the report gives none)")
    p.set_defaults(handler=run_urdf)


def fk_report(q_rad: Any, connection: str) -> dict[str, Any]:
    """Forward kinematics of one joint vector: the FK view (what ``POST /v1/fk`` answers)."""
    from roombots.model.kinematics import forward_kinematics
    from roombots.model.views import fk_view

    return fk_view(forward_kinematics(q_rad, connection))


def run_fk(args: argparse.Namespace) -> int:
    """``roombots fk``."""
    report = fk_report(joints_rad(args.joints, args.units), args.connection)
    if args.json:
        print_json(report)
    else:
        print(f"connection {report['connection']}  q (move) {report['q_move']}")
        for i, (b, c) in enumerate(zip(report["element_boxes"], report["element_centres"],
                                       strict=True)):
            print(f"element {i}: box {tuple(b)}  centre {c}")
        e = report["end_connector"]
        print(f"end connector: position {e['position']}  normal {e['normal']}")
    return 0


def run_shapes(args: argparse.Namespace) -> int:
    """``roombots shapes``."""
    from roombots.model.shapes import shape_table

    t = shape_table(args.connection)
    rows = [
        {
            "index": i,
            "q_move": t.q_move[i].tolist(),
            "q_rad": rounded(t.q_rad[i]),
            "kind": t.kinds[i],
            "name": t.names[i],
            "element_boxes": t.element_boxes[i].tolist(),
            "overlapping": bool(t.overlapping[i]),
        }
        for i in range(len(t))
    ]
    if args.json:
        from collections import Counter

        print_json({"connection": t.connection.value, "count": len(rows),
                    "kinds": dict(Counter(t.kinds)), "shapes": rows})
    else:
        for r in rows:
            print(f"{r['index']:4d}  {' '.join(f'{v:2d}' for v in r['q_move'])}  {r['name']}")
    return 0


def ik_target(args: argparse.Namespace) -> Any:
    """Target frame (4, 4) from ``--reach`` or ``--position``/``--rotation``."""
    import numpy as np

    from roombots.model.ik import check_target, target_from_reach

    if args.reach is not None:
        if args.rotation is not None:
            raise ValueError("--rotation: expected only with --position, got it with --reach")
        return target_from_reach(args.reach)
    if args.rotation is None:
        raise ValueError("--rotation: expected 9 numbers with --position, got none")
    t = np.eye(4)
    t[:3, :3] = np.asarray(args.rotation, dtype=np.float64).reshape(3, 3)
    t[:3, 3] = args.position
    return check_target(t)


def ik_report(result: Any, target: Any, units: str = "move") -> dict[str, Any]:
    """An :class:`roombots.model.ik.IKResult`: the IK view (what ``POST /v1/ik`` answers),
    ``q`` in ``units``."""
    from roombots.model.views import ik_view

    return ik_view(result, units, target)


def run_ik(args: argparse.Namespace) -> int:
    """``roombots ik``."""
    from dataclasses import replace

    from roombots.model.backward import solve_ik_backward
    from roombots.model.ik import DEFAULT_IK, solve_ik

    target = ik_target(args)
    seed = None if args.seed is None else joints_rad(args.seed, args.units, "--seed")
    settings = DEFAULT_IK
    if args.position_tolerance is not None:
        settings = replace(settings, position_tolerance=args.position_tolerance)
    if args.orientation_tolerance is not None:
        settings = replace(settings, orientation_tolerance=args.orientation_tolerance)
    solve = solve_ik_backward if args.backward else solve_ik
    result = solve(target, args.connection, seed, settings)
    report = ik_report(result, target, args.units)
    if args.json:
        print_json(report)
    else:
        q = report["q"]
        print(f"{report['status']}: q ({args.units}) {q}")
        print(f"position error {result.position_error:.3g} m, orientation error "
              f"{result.orientation_error:.3g} rad, {result.iterations} iterations "
              f"({result.reason})")
    return 0 if result.reached else 1


def run_urdf(args: argparse.Namespace) -> int:
    """``roombots urdf``."""
    import sys
    from pathlib import Path

    from roombots.model.urdf import MODULE_MASS_KG, urdf_xml, write_meshes, write_urdf

    mass = MODULE_MASS_KG if args.module_mass is None else args.module_mass
    try:
        if args.out is not None:
            path = write_urdf(args.out, args.connection, module_mass=mass)
            print(f"wrote {path} and its meshes in {path.parent / 'meshes'}", file=sys.stderr)
            return 0
        mesh_dir = Path(args.mesh_dir).resolve()
        text = urdf_xml(args.connection, f"{mesh_dir}/", module_mass=mass)
    except ValueError as exc:
        raise ValueError(str(exc).replace("module_mass", "--module-mass", 1)) from None
    write_meshes(mesh_dir)
    print(f"meshes written to {mesh_dir}", file=sys.stderr)
    sys.stdout.write(text)
    return 0
