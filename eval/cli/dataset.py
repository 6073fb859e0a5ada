"""``m4c dataset``: generate a labelled dataset for the learned checker."""

from __future__ import annotations

import argparse
import json
import sys

from eval import arguments as arg
from eval.output import write_atomic
from toolkit import load_scene


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scene", default="supine", help="supine, seated, or a scene TOML path")
    p.add_argument("--positives", type=arg.positive_int, default=5000, help="valid states")
    p.add_argument("--negatives", type=arg.count, default=25000, help="invalid states")
    p.add_argument("--seed", type=int, default=0, help="seed of the samples")
    p.add_argument("--workers", type=arg.positive_int, default=2, help="processes (or Ray CPUs)")
    p.add_argument(
        "--executor",
        default="local",
        choices=("local", "ray"),
        help="local processes, or Ray (--address HOST:PORT, else a local Ray)",
    )
    p.add_argument("--address", help="Ray cluster HOST:PORT (with --executor ray)")
    p.add_argument("-o", "--output", required=True, help=".npz file to write")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout, only")


def run(args: argparse.Namespace) -> int:
    import time

    import numpy as np

    from learn.dataset import Dataset, DatasetConfig, generate_dataset

    output = Dataset.file_path(args.output)  # "-o d" writes d.npz; "-o a_directory" is refused
    arg.check_outputs(("-o", args.output))
    arg.check_outputs(("-o", str(output)))
    config = DatasetConfig(positives=args.positives, negatives=args.negatives, workers=args.workers)
    scene = load_scene(args.scene)
    map_fn = None
    if args.executor != "local" or args.address:
        from eval.experiments.trial_pool import make_trial_pool

        map_fn = make_trial_pool(args.executor, args.address, args.workers).map
    t0 = time.perf_counter()
    data = generate_dataset(scene, config, seed=args.seed, progress=True, map_fn=map_fn)
    elapsed = time.perf_counter() - t0
    path = write_atomic(output, data.to_bytes(), "-o")
    summary = {
        "output": str(path),
        "samples": len(data),
        "valid": int(data.valid.sum()),
        "sources": {s: int((data.source == s).sum()) for s in np.unique(data.source)},
        "projection_stats": {k: v for k, v in data.stats.items() if k != "config"},
        "time_s": elapsed,
        "scene": data.scene,
        "seed": data.seed,
    }
    if args.json:
        sys.stdout.write(json.dumps(summary) + "\n")
    else:
        print(f"wrote {path}: {len(data)} states ({summary['valid']} valid) in {elapsed:.1f} s")
        for name, st in summary["projection_stats"].items():
            print(
                f"  {name}: {st['attempts']} attempts, {st['state_invalid']} state-invalid, "
                f"{st['not_converged']} not converged, {st['unreachable']} unreachable, "
                f"{st['robot_limits']} only outside the robot's limits"
            )
    return 0
