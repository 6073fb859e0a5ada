"""On-policy retraining: harvest planner states, retrain recall-oriented, store a new checkpoint.

    python -m eval.onpolicy --scene supine --base supine.npz --plans 50 \\
        --data-out supine_onpolicy.npz --checkpoint-out supine_onpolicy.pt

Retraining uses the base dataset plus the harvested one, a heavier positive-class weight and a
higher recall target; the report gives recall on the harvested validation states.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace

import numpy as np

from learn.checkpoint import save_checkpoint
from learn.dataset import Dataset
from learn.onpolicy import OnPolicyConfig, harvest
from learn.report import format_metrics
from learn.train import TrainConfig, train
from toolkit import CoupledSystem


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="supine")
    ap.add_argument("--base", required=True, help="base dataset .npz (same scene)")
    ap.add_argument("--plans", type=int, default=50)
    ap.add_argument("--epochs", type=int, default=100)
    ap.add_argument("--features", default="distance", help="joints, contact or distance")
    ap.add_argument(
        "--pos-weight-factor",
        type=float,
        default=3.0,
        help="positive weight = factor x negatives/positives",
    )
    ap.add_argument("--recall-target", type=float, default=0.995)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--data-out", required=True)
    ap.add_argument("--checkpoint-out", required=True)
    ap.add_argument("--json", help="write the report to this JSON file")
    args = ap.parse_args(argv)
    system = CoupledSystem(args.scene)
    on = harvest(
        system, replace(OnPolicyConfig(), plans=args.plans), np.random.default_rng(args.seed)
    )
    on.save(args.data_out)
    base = Dataset.load(args.base)
    data = Dataset.concatenate([base, on])
    data.scene = base.scene
    ratio = float((~data.valid).sum() / data.valid.sum())
    config = TrainConfig(
        epochs=args.epochs,
        features=args.features,
        seed=args.seed,
        pos_weight=args.pos_weight_factor * ratio,
        recall_target=args.recall_target,
    )
    result = train(data, config)
    save_checkpoint(result, args.checkpoint_out, extra={"on_policy_states": len(on)})
    val_on = result.validation_indices[result.validation_indices >= len(base)]
    probs, _ = result.net.predict(data.x[val_on])
    report = {
        "on_policy_states": len(on),
        "on_policy_valid": int(on.valid.sum()),
        "validation_on_policy_states": len(val_on),
    }
    for name, t in result.thresholds.items():
        pos = data.valid[val_on]
        report[f"on_policy_recall_{name}"] = float((probs[pos] >= t).mean()) if pos.any() else None
    report["thresholds"] = result.thresholds
    print(format_metrics(result.metrics))
    print(json.dumps(report, indent=2))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump({"report": report, "metrics": result.metrics}, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
