"""Cloud subcommand: ``roombots cloud`` (the collision cloud of a move or a path)."""

from __future__ import annotations

import argparse
from typing import Any

from cli.common import add_connection, add_units, joints_rad, print_json, rounded


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the cloud subcommand."""
    p = sub.add_parser(
        "cloud",
        help="collision cloud of a move (or a path through --via waypoints)",
        description="The grid boxes the metamodule sweeps moving from --from to --to "
        "(through each --via in order) under the motion law.",
    )
    add_connection(p)
    add_units(p)
    p.add_argument("--from", dest="q_from", nargs=6, type=float, required=True, metavar="Q",
                   help="start joint vector (six values)")
    p.add_argument("--to", dest="q_to", nargs=6, type=float, required=True, metavar="Q",
                   help="final joint vector (six values)")
    p.add_argument("--via", nargs=6, type=float, action="append", default=[], metavar="Q",
                   help="intermediate waypoint (six values); repeat for several, in order")
    p.add_argument("--law", choices=["servo", "constant"], default="servo",
                   help="motion law (default %(default)s)")
    p.add_argument("--tolerance", type=float, default=0.0,
                   help="a box counts when entered by more than this (m, default 0)")
    p.add_argument("--accuracy", type=float, default=0.002,
                   help="boxes only added within this of being entered (m, default 0.002)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=run_cloud)


def cloud_report(args: argparse.Namespace) -> dict[str, Any]:
    """The cloud of the command line's path: the cloud view
    (:func:`roombots.clouds.views.cloud_view`, shared with ``GET /v1/cloud``) plus the
    waypoints (``q_path_rad``) and the settings (``law``, ``tolerance``, ``accuracy``)."""
    import numpy as np

    from roombots import model
    from roombots.clouds.api import CloudSettings, compute_cloud
    from roombots.clouds.views import cloud_view
    from roombots.model.motion import MotionLaw, MotionSettings

    points = [args.q_from, *args.via, args.q_to]
    names = ["--from", *[f"--via {i + 1}" for i in range(len(args.via))], "--to"]
    path = np.stack([joints_rad(v, args.units, n) for v, n in zip(points, names, strict=True)])
    settings = CloudSettings(
        tolerance=args.tolerance, accuracy=args.accuracy,
        motion=MotionSettings(law=MotionLaw(args.law)),
    )
    cloud = compute_cloud(path, args.connection, settings)
    # The cloud view (what GET /v1/cloud answers, less what only a database knows), then
    # what only the command line has: the waypoints and the cloud settings.
    report = cloud_view(model.Connection.parse(args.connection), args.units, path[0], path[-1],
                        cloud.boxes, cloud.duration_s, cloud.self_collision)
    report.update({"q_path_rad": rounded(path), "law": args.law, "tolerance": args.tolerance,
                   "accuracy": args.accuracy})
    return report


def run_cloud(args: argparse.Namespace) -> int:
    """``roombots cloud``."""
    report = cloud_report(args)
    if args.json:
        print_json(report)
        return 0
    print(f"connection {report['connection']}  law {report['law']}  "
          f"duration {report['duration_s']:.3f} s  size {report['size']}")
    sc = report["self_collision"]
    if sc:
        print(f"self-collision: submodules {sc['submodules']} at {sc['time_s']:.3f} s")
    else:
        print("self-collision: none")
    for b in report["boxes"]:
        print(f"  ({b[0]},{b[1]},{b[2]})")
    return 0
