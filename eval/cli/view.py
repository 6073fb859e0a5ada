"""``m4c view FILE.json``: write an offline HTML page that animates a plan or an execution
(`eval.viewer`)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from eval.output import check_output_path
from eval.viewer import DEFAULT_RATE_HZ, load_motion, write_view
from toolkit.errors import ArgumentError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``m4c view PLAN.json -o plan.html``."""
    parser.add_argument(
        "motion", metavar="FILE.json", help="plan (m4c plan --json/-o) or execution JSON"
    )
    parser.add_argument("-o", "--output", help="HTML file to write (default: FILE.html)")
    parser.add_argument(
        "--scene", help="supine, seated, or a scene TOML path (default: the file's)"
    )
    parser.add_argument("--title", default="", help="page title (default: the scene and source)")
    parser.add_argument(
        "--rate",
        type=float,
        default=DEFAULT_RATE_HZ,
        help=f"frames per second of a path without timing (default: {DEFAULT_RATE_HZ:g})",
    )


def run(args: argparse.Namespace) -> int:
    """Write the page; print where it is."""
    from eval.record_file import read_record, record_system

    if not (math.isfinite(args.rate) and args.rate > 0):
        raise ArgumentError("--rate", f"must be a positive number of frames/s, not {args.rate}")
    output = args.output or str(Path(args.motion).with_suffix(".html"))
    check_output_path(output, "-o")
    motion = load_motion(args.motion)
    system = record_system(read_record(args.motion), args.scene, args.motion)
    title = args.title or f"{system.scene.name}: {motion.label}"
    path = write_view(system, motion.states, output, motion.times_s, title, args.rate, flag="-o")
    size_mb = path.stat().st_size / 1e6
    print(f"wrote {path}: {motion.kind}, {len(motion.states)} states, {size_mb:.1f} MB")
    return 0
