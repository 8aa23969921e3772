"""Program subcommands: ``program`` (run an instruction file) and ``handover`` (print the plate
hand-over program of report 2.5)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from cli.common import add_connection, add_units, print_json


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the program subcommands."""
    p = sub.add_parser(
        "program",
        help="run an instruction file (exit status 1 if it has issues or collides)",
        description="Run an instruction file on the simulated metamodule: the timed joint "
        "trajectory, lock events, each move's cloud, approaches and plates "
        "(docs/instructions.md). '-' reads standard input.",
    )
    p.add_argument("file", help="instruction file, or - for standard input")
    add_connection(p)
    add_units(p)
    p.add_argument("--occupancy", nargs="+", type=int, default=None, metavar="N",
                   help="occupied boxes of the program frame (the root frame at the start), "
                        "as i j k triples")
    p.add_argument("--vc", choices=["vc", "vc_rule", "best"], default="vc_rule",
                   help="what the VC suffix does (default %(default)s)")
    p.add_argument("--plate-method", choices=["vc", "aligned"], default="vc",
                   help="what the Plate suffix does (default %(default)s)")
    p.add_argument("--no-clouds", action="store_true", help="skip the clouds (faster)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=run_program_cmd)

    p = sub.add_parser("handover", help="print the plate hand-over program of report 2.5")
    p.set_defaults(handler=run_handover)


def run_program_cmd(args: argparse.Namespace) -> int:
    from roombots.programs.docking import ApproachMethod
    from roombots.programs.instructions import parse_program
    from roombots.programs.runner import ProgramSettings, program_result_to_dict, run_program

    text = sys.stdin.read() if args.file == "-" else Path(args.file).read_text()
    occupancy = None
    if args.occupancy is not None:
        if len(args.occupancy) % 3:
            raise ValueError(f"occupancy: expected i j k triples, got {len(args.occupancy)} "
                             f"numbers")
        occupancy = [args.occupancy[i:i + 3] for i in range(0, len(args.occupancy), 3)]
    settings = ProgramSettings(vc_method=ApproachMethod(args.vc),
                               plate_method=ApproachMethod(args.plate_method),
                               clouds=not args.no_clouds)
    result = run_program(parse_program(text), args.connection, settings, occupancy)
    if args.json:
        print_json(program_result_to_dict(result, args.units))
    else:
        print(f"{len(result.moves)} moves, {result.duration_s:.2f} s, root {result.final_root}, "
              f"free: {result.free}")
        for m in result.moves:
            size = "-" if m.cloud is None else m.cloud.size
            print(f"  line {m.line:3d} {m.phase:9s} t={m.t_start:7.3f} s "
                  f"{m.duration_s:6.3f} s cloud {size} free {m.free}")
        for a in result.approaches:
            angle = "-" if a.docking_angle is None else f"{math.degrees(a.docking_angle):.2f}°"
            print(f"  line {a.line:3d} approach {a.used} docking angle {angle}")
        for i in result.issues:
            print(f"  line {i.line:3d} {i.kind}: {i.message}")
    return 0 if result.ok else 1


def run_handover(args: argparse.Namespace) -> int:
    from roombots.programs.handover import handover_program

    h = handover_program()
    sys.stdout.write(h.program)
    for note in h.issues:
        print(f"# note: {note}")
    return 0
