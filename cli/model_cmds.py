"""Model subcommands: ``fk`` and ``shapes``."""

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


def fk_report(q_rad: Any, connection: str) -> dict[str, Any]:
    """Forward kinematics of one joint vector as a JSON-able dict."""
    from roombots import model
    from roombots.kinematics import forward_kinematics

    fk = forward_kinematics(q_rad, connection)
    connectors = {}
    for i in range(20):
        name = f"{i // 10}:{model.CONNECTOR_NAMES[i % 10]}"
        connectors[name] = {
            "position": rounded(fk.connector_positions_world[0, i]),
            "rotation": rounded(fk.connector2world[0, i]),
        }
    return {
        "connection": fk.connection.value,
        "q_rad": rounded(fk.q[0]),
        "q_move": rounded(model.move_from_rad(fk.q[0])),
        "element_boxes": fk.element_boxes[0].tolist(),
        "element_centres": rounded(fk.element_centres_world[0]),
        "end_connector": {
            "position": rounded(fk.end_position_world[0]),
            "normal": rounded(fk.end_normal_world[0]),
            "rotation": rounded(fk.end2world[0]),
        },
        "submodules": [
            {"centre": rounded(fk.sub_centres_world[0, k]), "rotation": rounded(fk.sub2world[0, k])}
            for k in range(8)
        ],
        "connectors": connectors,
    }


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
    from roombots.shapes import shape_table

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
