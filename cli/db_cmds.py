"""Database subcommands: ``build-db`` (the offline builder) and ``db-info``."""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from cli.common import print_json


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the database subcommands."""
    from db import DEFAULT_DB_PATH
    from roombots.model.constants import Connection

    names = [c.value for c in Connection]
    p = sub.add_parser(
        "build-db",
        help="build the cloud database (milestones, neighbour edges, their clouds)",
        description="Build the cloud database into a new file and rename it over --out when "
        "complete and checked; an interrupted build resumes from <out>.partial.",
    )
    p.add_argument("--out", default=str(DEFAULT_DB_PATH),
                   help="database file (default %(default)s)")
    p.add_argument("--connection", nargs="+", type=str.upper, choices=names, default=None,
                   metavar="CONN", help=f"connection types to build (default all: {names})")
    p.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: number of CPUs; 1: no pool)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="Dask distributed scheduler, e.g. tcp://host:8786 (instead of "
                   "local processes)")
    p.add_argument("--direct-pairs", nargs="*", type=str.upper, choices=names, default=None,
                   metavar="CONN", help="also build the direct clouds of every ordered pair of "
                   "shape positions (432² per type); no value: every type built")
    p.add_argument("--max-joint-change", type=float, default=None, metavar="DEG",
                   help="neighbours: largest change of a joint (degrees, default 120)")
    p.add_argument("--max-end-displacement", type=float, default=None, metavar="M",
                   help="neighbours: largest end connector displacement (m, default 0.18)")
    p.add_argument("--limit", type=int, default=None, metavar="N",
                   help="only the first N milestones of each type are sources (for tests)")
    p.add_argument("--chunk-size", type=int, default=256, help="moves per task (%(default)s)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(handler=run_build)

    p = sub.add_parser("db-info", help="check a cloud database and print its summary")
    p.add_argument("path", nargs="?", default=str(DEFAULT_DB_PATH))
    p.add_argument("--verify", action="store_true",
                   help="also verify the checksum of every cloud blob")
    p.set_defaults(handler=run_info)


def run_build(args: argparse.Namespace) -> int:
    """``roombots build-db``."""
    from db.build import build_database
    from roombots.planning.milestones import DEFAULT_NEIGHBOURS, NeighbourSettings

    neighbours = NeighbourSettings(
        max_joint_change=(DEFAULT_NEIGHBOURS.max_joint_change if args.max_joint_change is None
                          else math.radians(args.max_joint_change)),
        max_end_displacement=(DEFAULT_NEIGHBOURS.max_end_displacement
                              if args.max_end_displacement is None
                              else args.max_end_displacement),
    )
    direct: bool | list[str] = False
    if args.direct_pairs is not None:
        direct = args.direct_pairs if args.direct_pairs else True
    kwargs: dict[str, Any] = {
        "connections": args.connection, "workers": args.workers, "scheduler": args.scheduler,
        "direct_pairs": direct, "neighbours": neighbours, "limit": args.limit,
        "chunk_size": args.chunk_size,
    }
    if args.no_progress or args.json:
        result = build_database(args.out, progress=None, **kwargs)
    else:
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        with Progress(TextColumn("[bold]build-db[/]"), BarColumn(), MofNCompleteColumn(),
                      TextColumn("moves"), TimeElapsedColumn(), TextColumn("ETA"),
                      TimeRemainingColumn(), transient=False) as bar:
            job = bar.add_task("moves", total=None)

            def progress(done: int, total: int) -> None:
                bar.update(job, completed=done, total=total)

            result = build_database(args.out, progress=progress, **kwargs)
    summary = {
        "path": str(result.path), "grid": {"lo": list(result.grid.lo),
                                           "shape": list(result.grid.shape)},
        "edges": result.edges, "self_colliding_dropped": result.self_colliding,
        "tasks": result.tasks_total, "tasks_resumed": result.tasks_resumed,
        "clouds_computed": result.clouds_computed, "duration_s": round(result.duration_s, 3),
        "file_size": result.file_size, "checksum": result.checksum,
    }
    if args.json:
        print_json(summary)
    else:
        print(f"wrote {result.path} ({result.file_size / 1e6:.1f} MB) in "
              f"{result.duration_s:.1f} s: edges {result.edges}, grid {list(result.grid.lo)} "
              f"shape {list(result.grid.shape)}, resumed {result.tasks_resumed}/"
              f"{result.tasks_total} tasks", file=sys.stderr)
    return 0


def run_info(args: argparse.Namespace) -> int:
    """``roombots db-info``."""
    from db.store import open_store

    store = open_store(args.path)
    if args.verify:
        store.verify()
    print_json(store.info())
    store.close()
    return 0
