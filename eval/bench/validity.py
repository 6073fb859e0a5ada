"""Validity benchmark: the one-state test, the batched test and learned checkers on the same states.

    python -m eval.bench.validity --scene all --states 100000
    python -m eval.bench.validity --scene supine --states 5000 --checkpoint contact=supine.pt

Per scene: random states on the contact manifold (uniform arm angles, the robot from the analytic
projector on a random branch, as the dataset's ``analytic`` positives are drawn); the one-state test
(`ValidityChecker.is_valid`) on each, the batched test (`toolkit.batched_validity`) on all at once,
and their agreement (counts by verdict; a state the batch calls valid where coal collides would be a
bug); then each checkpoint's checker on the same states (`LearnedChecker.probability`, the
classifier alone; for ``fast`` checkers also on the PyTorch features, `CheckerNet.probability`
with ``compiled=False``, in batches of `TORCH_BATCH`). Costs are CPU time per state of this process
(one thread), so that other work on the machine inflates them less than wall time. Also the
conservative model's fit: for each robot mesh, its capsules, their union's volume against the
mesh's, and how far the union's surface reaches beyond the mesh (coal's distance from points on it);
which pairs the batched test still leaves to coal, and how often; and its two-angle tables
(`PairTable`).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from collections.abc import Callable

import numpy as np
from tqdm import tqdm

from eval.output import check_output_path, write_atomic
from toolkit import CoupledSystem
from toolkit.errors import ToolkitError

TORCH_BATCH = 2048  # states per batch of the PyTorch ``fast`` features (their fastest size here)


def manifold_states(system: CoupledSystem, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` states: uniform arm angles, the robot from the analytic projector on a random branch
    (attempts the projector cannot solve are drawn again)."""
    m, analytic = system.model, system.projector("analytic")
    out = []
    with tqdm(total=n, desc=f"states {system.scene.name}", file=sys.stderr, leave=False) as bar:
        while len(out) < n:
            x = np.concatenate(
                [rng.uniform(-np.pi, np.pi, 6), rng.uniform(m.x_lower[6:], m.x_upper[6:])]
            )
            r = analytic.project(x)
            if r.success:
                out.append(r.x)
                bar.update()
    return np.array(out)


def machine_line() -> str:
    """The machine, its load and the versions that set the costs, as the benchmarks print it."""
    import torch

    return (
        f"machine: {platform.node()} {platform.machine()}, {os.cpu_count()} cores, load "
        f"{' '.join(f'{v:.1f}' for v in os.getloadavg())}; python {platform.python_version()}, "
        f"numpy {np.__version__}, torch {torch.__version__}"
    )


def cpu_per_state(f: Callable[[], object], n: int) -> tuple[float, object]:
    """CPU time [s] per state of one call of ``f`` on ``n`` states, and its result."""
    t = time.process_time()
    out = f()
    return (time.process_time() - t) / n, out


def _depth(p: np.ndarray, caps: tuple) -> np.ndarray:
    """Signed distance (C, M) [m] of points ``p`` (M, 3) to each capsule (negative inside)."""
    out = []
    for a, b, r in caps:
        ab = b - a
        t = np.clip((p - a) @ ab / max(float(ab @ ab), 1e-300), 0.0, 1.0)
        out.append(np.linalg.norm(p - (a + t[:, None] * ab), axis=1) - r)
    return np.array(out)


def overshoot(system: CoupledSystem, per_capsule: int = 300) -> list[dict]:
    """Per robot mesh: capsule count, union and mesh volumes [L], and the distance [m] from
    points on the union's surface (outside every other capsule) to the mesh (max, mean)."""
    import coal

    m = system.model
    rng = np.random.default_rng(0)
    rows = []
    for gid, obj in enumerate(m.geom_model.geometryObjects):
        g = obj.geometry
        if not isinstance(g, coal.BVHModelBase):
            continue
        body = m.collision_set.bodies[gid]
        M = np.array(obj.placement.homogeneous)  # mesh frame -> joint frame
        V = np.asarray(g.vertices())
        T = np.array([[g.tri_indices(i)[k] for k in range(3)] for i in range(g.num_tris)])
        tri = V[T]
        mesh_volume = abs(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum())
        caps = body.capsules
        # points on each capsule's surface: its side and its two half-sphere ends
        pts = []
        for a, b, r in caps:
            d = rng.normal(size=(per_capsule, 3))
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            ab = b - a
            length = float(np.linalg.norm(ab))
            u = ab / length if length > 0 else np.array([0.0, 0.0, 1.0])
            side = d - np.outer(d @ u, u)
            side /= np.maximum(np.linalg.norm(side, axis=1, keepdims=True), 1e-12)
            pts.append(a + rng.uniform(0, 1, (per_capsule, 1)) * ab + r * side)
            pts.append(np.where((d @ u)[:, None] < 0, a, b) + r * d)
        pts = np.concatenate(pts)
        surface = pts[(_depth(pts, caps) >= -1e-9).all(axis=0)]
        local = (surface - M[:3, 3]) @ M[:3, :3]  # into the mesh's frame
        probe, req = coal.Sphere(1e-9), coal.DistanceRequest()
        dist = np.array(
            [
                coal.distance(
                    g,
                    coal.Transform3s(),
                    probe,
                    coal.Transform3s(np.eye(3), p),
                    req,
                    coal.DistanceResult(),
                )
                for p in local
            ]
        )
        lo = np.min([np.minimum(a, b) - r for a, b, r in caps], axis=0)
        hi = np.max([np.maximum(a, b) + r for a, b, r in caps], axis=0)
        mc = rng.uniform(lo, hi, (100_000, 3))
        union = (_depth(mc, caps) <= 0).any(axis=0).mean() * np.prod(hi - lo)
        rows.append(
            {
                "mesh": body.name,
                "capsules": len(caps),
                "mesh_volume_l": mesh_volume / 6.0 * 1e3,
                "union_volume_l": union * 1e3,
                "overshoot_max_m": float(dist.max()),
                "overshoot_mean_m": float(dist.mean()),
            }
        )
    return rows


def bench_scene(system: CoupledSystem, args: argparse.Namespace) -> dict:
    from toolkit.batched_validity import BatchedValidity

    X = manifold_states(system, args.states, np.random.default_rng(args.seed))
    n = len(X)
    batched = BatchedValidity(system)
    one_s, ref = cpu_per_state(
        lambda: [system.validity.is_valid(x) for x in tqdm(X, file=sys.stderr, leave=False)], n
    )
    batch_s, res = cpu_per_state(lambda: batched.check(X), n)
    cs = system.model.collision_set

    def pair_name(k: int) -> str:
        return " - ".join(cs.names(cs.pairs[k]))

    one_valid = np.array([r.valid for r in ref])
    one_reason = np.array([r.reason for r in ref])
    row = {
        "scene": system.scene.name,
        "states": n,
        "one_state_us": one_s * 1e6,
        "batched_us": batch_s * 1e6,
        "agreement": {
            "both_valid": int((one_valid & res.valid).sum()),
            "both_invalid": int((~one_valid & ~res.valid).sum()),
            "batched_valid_coal_invalid": int((~one_valid & res.valid).sum()),
            "batched_invalid_coal_valid": int((one_valid & ~res.valid).sum()),
            "reasons_differ": int((one_reason != res.reason).sum()),
        },
        "reasons": res.counts(),
        "coal_pairs_per_state": res.coal_pairs / n,
        "coal_by_pair": {
            pair_name(k): int(res.coal_by_pair[k])
            for k in np.argsort(-res.coal_by_pair, kind="stable")[:6]
            if res.coal_by_pair[k]
        },
        "tables": [
            {
                "pair": pair_name(t.pair),
                "grid": list(t.distance_m.shape),
                "lever_m": list(t.lever_m),
                "slack_m": float(np.pi * sum(np.divide(t.lever_m, t.distance_m.shape))),
            }
            for t in batched.tables
        ],
        "checkers": [],
    }
    for spec in args.checkpoint:
        from learn.checker import LearnedChecker

        name, _, path = spec.rpartition("=")

        try:
            checker = LearnedChecker(path, "f1", scene=system.scene.name)
        except Exception as exc:  # a checkpoint of the other scene: skip it here
            print(f"{system.scene.name}: skipping {spec}: {exc}", file=sys.stderr)
            continue
        checker.probability(X[:64])  # warm up
        fast = checker.checkpoint.config.features == "fast"
        if fast:  # the PyTorch features, as `probability` computed them before the compiled ones
            checker.net.probability(X[:64], compiled=False)
            torch_s, _ = cpu_per_state(
                lambda c=checker: c.net.probability(X, batch=TORCH_BATCH, compiled=False), n
            )
        checker_s, p = cpu_per_state(lambda c=checker: c.probability(X), n)
        row["checkers"].append(
            {
                "name": name or os.path.basename(path),
                "features": checker.checkpoint.config.features,
                "hidden": list(checker.checkpoint.config.hidden),
                "checker_us": checker_s * 1e6,
                "torch_features_us": torch_s * 1e6 if fast else None,
                "agreement_with_coal": float(((p >= checker.threshold) == one_valid).mean()),
            }
        )
    if args.overshoot:
        row["overshoot"] = overshoot(system)
    return row


def print_row(row: dict) -> None:
    a = row["agreement"]
    print(
        f"\n{row['scene']}: {row['states']} manifold states; "
        f"one-state {row['one_state_us']:.1f} us/state, batched {row['batched_us']:.1f} us/state "
        f"({row['one_state_us'] / row['batched_us']:.1f}x); coal checks "
        f"{row['coal_pairs_per_state']:.3f}/state"
    )
    top = ", ".join(f"{k} {v / row['states']:.4f}" for k, v in row["coal_by_pair"].items())
    print(f"  coal checks per state by pair (most first): {top or 'none'}")
    for t in row["tables"]:
        print(
            f"  table {t['pair']}: grid {t['grid'][0]}x{t['grid'][1]}, levers "
            f"{t['lever_m'][0]:.3f}, {t['lever_m'][1]:.3f} m/rad, "
            f"slack <= {t['slack_m'] * 1e3:.1f} mm"
        )
    print(
        f"  agreement with the one-state (coal) test: both valid {a['both_valid']}, both invalid "
        f"{a['both_invalid']}, batched valid where coal collides {a['batched_valid_coal_invalid']}"
        f", batched invalid where valid {a['batched_invalid_coal_valid']}, reasons differ "
        f"{a['reasons_differ']}; reasons {row['reasons']}"
    )
    for c in row["checkers"]:
        one, torch_us = row["one_state_us"], c["torch_features_us"]
        also = (
            f", {torch_us:.2f} us/state with the PyTorch features ({one / torch_us:.1f}x)"
            if torch_us is not None
            else ""
        )
        print(
            f"  checker {c['name']} ({c['features']}, {c['hidden']}): {c['checker_us']:.2f} "
            f"us/state LearnedChecker.probability ({one / c['checker_us']:.1f}x cheaper than "
            f"one-state){also}; agrees with coal on {c['agreement_with_coal']:.4f} at its f1 "
            "threshold"
        )
    for o in row.get("overshoot", []):
        print(
            f"  {o['mesh']:15} {o['capsules']} capsule(s): union {o['union_volume_l']:.2f} L "
            f"vs mesh {o['mesh_volume_l']:.2f} L; surface beyond the mesh by max "
            f"{o['overshoot_max_m'] * 1e3:.1f} mm, mean {o['overshoot_mean_m'] * 1e3:.1f} mm"
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="all", help="supine, seated, all, or a scene TOML path")
    ap.add_argument("--states", type=int, default=2000, help="random manifold states per scene")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--checkpoint",
        action="append",
        default=[],
        metavar="NAME=PATH",
        help="a learned checker to time on the same states (repeatable; checkpoints of "
        "another scene are skipped)",
    )
    ap.add_argument("--no-overshoot", dest="overshoot", action="store_false")
    ap.add_argument("--json", help="write the results to this file")
    args = ap.parse_args(argv)
    if args.states < 1:
        ap.error("--states must be >= 1")
    if args.json:
        try:
            check_output_path(args.json, "--json")
        except ToolkitError as exc:
            ap.error(str(exc))
    import torch

    torch.set_num_threads(1)
    shown = sys.argv[1:] if argv is None else argv
    print(f"command: python -m eval.bench.validity {' '.join(shown)}")
    print(machine_line())
    scenes = ("supine", "seated") if args.scene == "all" else (args.scene,)
    rows = []
    for scene in scenes:
        rows.append(bench_scene(CoupledSystem(scene), args))
        print_row(rows[-1])
    if args.json:
        clean = json.loads(json.dumps(rows, default=float))
        write_atomic(args.json, json.dumps(clean, indent=2), "--json")
    bad = sum(r["agreement"]["batched_valid_coal_invalid"] for r in rows)
    return 1 if bad or not all(math.isfinite(r["batched_us"]) for r in rows) else 0


if __name__ == "__main__":
    raise SystemExit(main())
