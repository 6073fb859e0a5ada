"""On-policy retraining: harvest planner states, retrain recall-oriented, store a new checkpoint.

    python -m eval.experiments.onpolicy --scene supine --base supine.npz --plans 50 \\
        --data-out supine_onpolicy.npz --checkpoint-out supine_onpolicy.pt

Retraining uses the base dataset plus the harvested one, a heavier positive-class weight and a
higher recall target; the report gives recall on the harvested validation states. The checkpoint
is what ``python -m eval.experiments.onpolicy_50`` (Table III) evaluates.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from learn.checkpoint import save_checkpoint
from learn.dataset import Dataset
from learn.onpolicy import OnPolicyConfig, harvest
from learn.report import format_metrics
from learn.train import TrainConfig, TrainResult, train
from toolkit import CoupledSystem


@dataclass(frozen=True)
class Retrained:
    """An on-policy retraining: the harvested states, the trained checker and its report."""

    harvested: Dataset
    result: TrainResult
    report: dict[str, Any]


def retrain(
    system: CoupledSystem,
    base: Dataset,
    plans: int = 50,
    epochs: int = 100,
    features: str = "distance",
    pos_weight_factor: float = 3.0,
    recall_target: float = 0.995,
    seed: int = 0,
    progress: bool = True,
) -> Retrained:
    """Harvest ``plans`` analytical plans' states, retrain on ``base`` plus them (positive weight
    ``pos_weight_factor`` x negatives/positives, recall target ``recall_target``), and report the
    recall on the harvested validation states at both thresholds."""
    on = harvest(
        system,
        replace(OnPolicyConfig(), plans=plans),
        np.random.default_rng(seed),
        progress=progress,
    )
    data = Dataset.concatenate([base, on])
    data.scene = base.scene
    ratio = float((~data.valid).sum() / data.valid.sum())
    config = TrainConfig(
        epochs=epochs,
        features=features,
        seed=seed,
        pos_weight=pos_weight_factor * ratio,
        recall_target=recall_target,
    )
    result = train(data, config, progress=progress)
    val_on = result.validation_indices[result.validation_indices >= len(base)]
    probs, _ = result.net.predict(data.x[val_on])
    report: dict[str, Any] = {
        "on_policy_states": len(on),
        "on_policy_valid": int(on.valid.sum()),
        "validation_on_policy_states": len(val_on),
    }
    pos = data.valid[val_on]
    for name, t in result.thresholds.items():
        report[f"on_policy_recall_{name}"] = float((probs[pos] >= t).mean()) if pos.any() else None
    report["thresholds"] = result.thresholds
    return Retrained(on, result, report)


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
    run = retrain(
        CoupledSystem(args.scene),
        Dataset.load(args.base),
        args.plans,
        args.epochs,
        args.features,
        args.pos_weight_factor,
        args.recall_target,
        args.seed,
    )
    run.harvested.save(args.data_out)
    save_checkpoint(run.result, args.checkpoint_out, extra={"on_policy_states": len(run.harvested)})
    print(format_metrics(run.result.metrics))
    print(json.dumps(run.report, indent=2))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump({"report": run.report, "metrics": run.result.metrics}, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
