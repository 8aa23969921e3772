"""Database subcommands: ``build-db`` (the offline builder) and ``db-info``."""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections.abc import Callable
from typing import Any, TextIO

from cli.common import print_json


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the database subcommands."""
    from db import DEFAULT_DB_PATH
    from roombots.model.constants import Connection

    # the database the supervisor serves: ROOMBOTS_DB when set (as for `roombots serve`)
    default_db = os.environ.get("ROOMBOTS_DB") or str(DEFAULT_DB_PATH)

    names = [c.value for c in Connection]
    p = sub.add_parser(
        "build-db",
        help="build the cloud database (milestones, neighbour edges, their clouds)",
        description="Build the cloud database into a new file and rename it over --out when "
        "complete and checked; an interrupted build resumes from <out>.partial.",
    )
    p.add_argument("--out", default=default_db,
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
    p.add_argument("--resolution", choices=["roadmap", "fine"], default="roadmap",
                   help="roadmap: the shape-position roadmap (default); fine: also the fine "
                   "level (S every π/3, M every π/4, one- and two-joint moves: every fine "
                   "key's cloud, 663,552 per type; --limit N: the first N start classes)")
    p.add_argument("--max-joint-change", type=float, default=None, metavar="DEG",
                   help="neighbours: largest change of a joint (degrees, default 120)")
    p.add_argument("--max-end-displacement", type=float, default=None, metavar="M",
                   help="neighbours: largest end connector displacement (m, default 0.18)")
    p.add_argument("--accuracy", type=float, default=None, metavar="M",
                   help="clouds: a box is added if the solid comes within this of entering "
                   "it (m, 0.0002..0.02, default 0.002)")
    p.add_argument("--tolerance", type=float, default=None, metavar="M",
                   help="clouds: a box counts when the solid enters it by more than this "
                   "(m, >= 0, default 0)")
    p.add_argument("--contact-margin", type=float, default=None, metavar="M",
                   help="clouds: flush contact up to this depth does not count (m, "
                   "1e-6..accuracy/2, default 0.0001)")
    p.add_argument("--limit", type=int, default=None, metavar="N",
                   help="only the first N milestones of each type are sources (for tests)")
    p.add_argument("--chunk-size", type=int, default=256, help="moves per task (%(default)s)")
    p.add_argument("--no-progress", action="store_true",
                   help="no progress (a bar on a terminal, else a line every 5 %% or 10 s)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(handler=run_build)

    p = sub.add_parser("db-info", help="check a cloud database and print its summary")
    p.add_argument("path", nargs="?", default=default_db,
                   help="database file (default %(default)s: ROOMBOTS_DB or the package's)")
    p.add_argument("--verify", action="store_true",
                   help="also verify the checksum of every cloud blob")
    p.set_defaults(handler=run_info)


class ProgressLines:
    """Progress as one line each on a stream that is not a terminal (logs, Docker): a line
    when another ``step`` of the moves is done or ``every_s`` seconds have passed, and one
    at the end. Callable as a build ``progress`` callback."""

    def __init__(self, stream: TextIO, label: str = "build-db", step: float = 0.05,
                 every_s: float = 10.0, clock: Callable[[], float] = time.monotonic) -> None:
        self.stream = stream
        self.label = label
        self.step = step
        self.every_s = every_s
        self.clock = clock
        self.t0 = clock()
        self._last_t = -float("inf")
        self._last_frac = -1.0

    def __call__(self, done: int, total: int) -> None:
        now = self.clock()
        frac = done / total if total else 1.0
        if not (frac >= 1.0 or frac - self._last_frac >= self.step
                or now - self._last_t >= self.every_s):
            return
        if frac >= 1.0 and self._last_frac >= 1.0:
            return
        elapsed = now - self.t0
        started = self._last_frac < 0
        self._last_t, self._last_frac = now, frac
        eta = ""
        if 0 < frac < 1 and not started:
            eta = f", about {elapsed * (1 - frac) / frac:.0f} s left"
        print(f"{self.label}: {done:,}/{total:,} moves ({100 * frac:.0f} %), "
              f"{elapsed:.0f} s{eta}", file=self.stream, flush=True)


def cloud_settings(args: argparse.Namespace) -> Any:
    """The :class:`CloudSettings` of ``--accuracy``, ``--tolerance``, ``--contact-margin``
    (defaults for those not given); bad values are a ``ValueError`` naming the option."""
    from roombots.clouds.api import DEFAULT_CLOUD, CloudSettings

    values = {"accuracy": args.accuracy, "tolerance": args.tolerance,
              "contact_margin": args.contact_margin}
    for name, v in values.items():
        if v is not None and not math.isfinite(v):
            raise ValueError(f"--{name.replace('_', '-')}: expected a number of metres, "
                             f"got {v}")
    given = {k: v for k, v in values.items() if v is not None}
    if not given:
        return DEFAULT_CLOUD
    try:
        return CloudSettings(**{**{"accuracy": DEFAULT_CLOUD.accuracy,
                                   "tolerance": DEFAULT_CLOUD.tolerance,
                                   "contact_margin": DEFAULT_CLOUD.contact_margin}, **given})
    except ValueError as exc:
        raise ValueError(f"--{str(exc).replace('_', '-')}") from None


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
        "chunk_size": args.chunk_size, "cloud": cloud_settings(args),
        "fine": args.resolution == "fine",
    }
    if args.no_progress or args.json:
        result = build_database(args.out, progress=None, **kwargs)
    elif not sys.stderr.isatty():
        result = build_database(args.out, progress=ProgressLines(sys.stderr), **kwargs)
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
