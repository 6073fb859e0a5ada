"""``m4c export-urdf``: write the whole system (robot, arm, scene) as one URDF."""

from __future__ import annotations

import argparse

from eval.output import check_output_path
from toolkit import export_urdf, load_scene


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scene", default="supine", help="supine, seated, or a scene TOML path")
    p.add_argument("-o", "--output", required=True, help="URDF file to write")
    p.add_argument(
        "--mesh-dir",
        metavar="DIR",
        help="copy the robot's meshes into DIR and name them by paths relative to the URDF, so "
        "the URDF and DIR can be moved together (default: absolute paths on this machine)",
    )


def run(args: argparse.Namespace) -> int:
    check_output_path(args.output, "-o")
    path = export_urdf(load_scene(args.scene), args.output, mesh_dir=args.mesh_dir)
    print(f"wrote {path}" + (f" and its meshes under {args.mesh_dir}" if args.mesh_dir else ""))
    return 0
