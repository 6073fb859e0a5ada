"""Table I: a learned-checker checkpoint on a labelled dataset, per data source, at both
thresholds (F1 with FPR <= 0.1, and the recall-calibrated one), plus planning with it.

    python -m eval.experiments.checker --checkpoint checker.pt \
        --data supine_1.npz seated_1.npz --out DIR
    m4c eval checker --checkpoint supine=s.pt --checkpoint seated=c.pt --data ... --out DIR

Each dataset is scored by the checkpoint of its scene (``--checkpoint PATH`` for every scene,
``SCENE=PATH`` for one); when one checkpoint scores every scene, the union is scored too (the
paper's Table I is over both postures). Use a dataset the checkpoint was not trained on (another
``m4c dataset --seed``) for held-out figures. ``--trials`` plans per scene and threshold with the
checker in filter mode (trial ``i``: seed ``SEED + i``): initial-plan success, time and the
checker's acceptance rate.
"""

from __future__ import annotations

import argparse
from functools import partial
from typing import Any

from eval import arguments as arg
from eval.experiments.frame import Context, Experiment, Outcome, main_of

THRESHOLDS = ("f1", "recall")
ROC_POINTS = 400  # points of the stored ROC curve


def add_arguments(p: argparse.ArgumentParser) -> None:
    arg.add_checkpoints(p, required=True)
    p.add_argument("--data", nargs="+", required=True, help="labelled dataset(s) (.npz)")
    arg.add_time_limits(p, default_s=10.0, mppi=False)


class _Predicted:
    """A network's predictions computed once, served to `learn.evaluate` (which asks for them)."""

    def __init__(self, probs: Any, residuals: Any) -> None:
        self._out = (probs, residuals)

    def predict(self, x: Any) -> tuple[Any, Any]:
        return self._out


def _score(item: tuple[str, str, tuple[str, ...]]) -> dict[str, Any]:
    """Metrics of a checkpoint on the union of datasets, and its ROC curve (thinned)."""
    import numpy as np
    import torch

    from learn import Dataset, evaluate, load_checkpoint
    from learn.checker import require_scene
    from learn.metrics import roc_curve

    torch.set_num_threads(1)
    name, path, data_paths = item
    ckpt = load_checkpoint(path)
    parts = [Dataset.load(p) for p in data_paths]
    for d in parts:
        require_scene(ckpt, d.scene)
    data = Dataset.concatenate(parts) if len(parts) > 1 else parts[0]
    probs, res = ckpt.net.predict(data.x)
    idx = np.arange(len(data))
    metrics = evaluate(_Predicted(probs, res), data, idx, ckpt.thresholds)  # type: ignore[arg-type]
    fpr, tpr = roc_curve(probs, data.valid)
    keep = np.unique(np.linspace(0, len(fpr) - 1, min(ROC_POINTS, len(fpr))).round().astype(int))
    return {
        "group": name,
        "checkpoint": path,
        "data": list(data_paths),
        "dataset_sha256": data.digest(),
        "trained_on_sha256": ckpt.dataset_sha256,
        "features": ckpt.config.features,
        "metrics": metrics,
        "roc": {"fpr": fpr[keep].tolist(), "tpr": tpr[keep].tolist()},
    }


def _source_table(scores: list[dict[str, Any]]) -> str:
    from eval.experiments import paper
    from eval.experiments.tables import fmt_value, markdown

    rows = []
    for s in scores:
        f1, rec = s["metrics"]["f1"], s["metrics"]["recall"]
        for src, row in f1["per_source"].items():
            ref = paper.TABLE_I.get(src, {})
            rate = "recall" if "recall" in row else "fpr"
            rrow = rec["per_source"][src]
            rows.append(
                [
                    s["group"],
                    src,
                    str(row["samples"]),
                    fmt_value(ref.get("samples"), 0),
                    fmt_value(row["accuracy"]),
                    fmt_value(ref.get("accuracy")),
                    f"{rate} {fmt_value(row[rate])}",
                    f"{rate} {fmt_value(ref.get(rate))}" if rate in ref else "—",
                    f"{rate} {fmt_value(rrow[rate])}",
                ]
            )
    header = ["scenes", "source", "samples", "paper", "accuracy (F1 thr.)", "paper"]
    header += ["recall / FPR (F1 thr.)", "paper", "recall / FPR (recall thr.)"]
    return markdown(header, rows)


def _overall_table(scores: list[dict[str, Any]]) -> str:
    from eval.experiments import paper
    from eval.experiments.tables import fmt_value, markdown

    rows = []
    for s in scores:
        m = s["metrics"]
        for thr in THRESHOLDS:
            r, ref = m[thr], paper.CHECKER[thr]
            cells = [s["group"], s["features"], thr]
            for k in ("threshold", "accuracy", "precision", "recall", "fpr"):
                cells += [fmt_value(r[k]), fmt_value(ref.get(k))]
            cells += [fmt_value(m["auroc"], 4), fmt_value(ref.get("auroc"))]
            rows.append(cells)
    header = ["scenes", "features", "operating point"]
    for k in ("threshold", "accuracy", "precision", "recall", "FPR", "AUROC"):
        header += [k, "paper"]
    corr = [
        f"- {s['group']}: validity probability vs contact error, near-manifold states: pos "
        f"{fmt_value(s['metrics']['probability_vs_residual_pos_correlation'])}, rot "
        f"{fmt_value(s['metrics']['probability_vs_residual_rot_correlation'])} (paper: "
        f"{paper.PROBABILITY_RESIDUAL_CORRELATION['pos']}, "
        f"{paper.PROBABILITY_RESIDUAL_CORRELATION['rot']})"
        for s in scores
    ]
    return markdown(header, rows) + "\n\n" + "\n".join(corr)


def run(ctx: Context) -> Outcome:
    from eval.experiments import paper, plots
    from eval.experiments.comparison import checkpoints_by_scene, summarize
    from eval.experiments.tables import fmt_count, fmt_ms, markdown, values
    from eval.experiments.trials import Trial, preload, run_trial
    from learn import Dataset
    from toolkit import ArgumentError

    a = ctx.args
    if not a.time_limit > 0:
        raise ArgumentError("--time-limit", f"must be positive, got {a.time_limit}")
    scenes_of_data = {p: Dataset.load(p).scene for p in a.data}
    data_scenes = list(dict.fromkeys(scenes_of_data.values()))
    ckpt = checkpoints_by_scene(a.checkpoint, list(dict.fromkeys([*a.scenes, *data_scenes])), True)
    items = [
        (scene, ckpt[scene], tuple(p for p, s in scenes_of_data.items() if s == scene))
        for scene in data_scenes
    ]
    if len(data_scenes) > 1 and len({ckpt[s] for s in data_scenes}) == 1:
        items.append(("+".join(data_scenes), ckpt[data_scenes[0]], tuple(a.data)))
    preload(checker=True)
    scores = ctx.map(_score, items, desc="checker scores")
    trials = [
        Trial(
            i,
            scene,
            a.seed + i,
            "learned-filter",
            checker=ckpt[scene],
            threshold=thr,
            time_limit_s=a.time_limit,
        )
        for scene in a.scenes
        for thr in THRESHOLDS
        for i in range(a.trials)
    ]
    records = ctx.map(run_trial, trials, desc="plans with the checker")
    rows = summarize(records, ("scene", "threshold"))
    plan_rows = [
        [
            r["scene"],
            r["threshold"],
            fmt_count(r["initial_plan_success"]),
            fmt_ms(r["initial_planning_time_s"]),
            fmt_ms(r["checker_acceptance_rate"]),
        ]
        for r in rows
    ]
    table = (
        "Per data source (the paper's Table I is at its F1 threshold, 0.77, over both "
        "postures):\n\n"
        + _source_table(scores)
        + "\n\nOverall, at both operating points:\n\n"
        + _overall_table(scores)
        + "\n\nPlanning with the checker in filter mode (trials per scene and threshold; the "
        "paper reports no such row here, see `compare` and `onpolicy_50`):\n\n"
        + markdown(
            ["scene", "threshold", "initial plan success", "initial plan (s)", "acceptance"],
            plan_rows,
        )
    )
    top = scores[-1]  # the union of the scenes when one checkpoint scores them all
    points = {t: (top["metrics"][t]["fpr"], top["metrics"][t]["recall"]) for t in THRESHOLDS}
    paper_points = {t: (paper.CHECKER[t]["fpr"], paper.CHECKER[t]["recall"]) for t in THRESHOLDS}
    groups = {f"{r['scene']} / {r['threshold']}": [] for r in rows}
    for r in records:
        groups[f"{r['scene']} / {r['threshold']}"].append(r)
    plot_fns = {
        "roc.png": partial(
            plots.roc_figure,
            top["roc"]["fpr"],
            top["roc"]["tpr"],
            top["metrics"]["auroc"],
            points,
            paper_points,
            f"learned checker ROC ({top['group']})",
        ),
        "planning_time.png": partial(
            plots.times_figure,
            {k: values(v, "initial_planning_time_s") for k, v in groups.items()},
            "planning with the checker (filter mode)",
        ),
        "success.png": partial(
            plots.success_figure,
            list(groups),
            [r["initial_plan_success"] for r in rows],
            [None] * len(rows),
            "initial-plan success with the checker",
        ),
    }
    return Outcome(records, rows, table, plot_fns, {"scores": scores})


EXPERIMENT = Experiment(
    "checker",
    "Table I: the learned checker per data source, at both thresholds",
    50,
    add_arguments,
    run,
    trials_are="planning trials per scene and threshold",
)
main = main_of(EXPERIMENT)

if __name__ == "__main__":
    raise SystemExit(main())
