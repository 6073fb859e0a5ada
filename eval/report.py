"""``report.md`` of ``m4c eval all``: each experiment's table and plots, and one sentence per place
where our numbers differ from the paper's, with the reason.

A count differs when its rate does; a mean when it is more than twice or less than half the
paper's (times and residuals), or more than 30 % off (distances); a checker rate when it is more
than 0.05 off.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from eval.output import write_atomic
from eval.trials import PLANNER_LABELS

# why our numbers differ, by (metric, planner label or "*")
REASONS: dict[tuple[str, str], str] = {
    ("initial_planning_time_s", "crrtc"): (
        "our planner first tries a direct projected connection and steers in the arm's chart with "
        "a closed-form projector (about 80 us a projection), where the paper's steered in robot "
        "joint space with a 50-iteration IK handshake over PyBullet"
    ),
    ("initial_planning_time_s", "learned-filter"): (
        "the filter is only consulted when the direct connection fails, and a rejected sample "
        "costs a resample, not the MPPI fallback the paper timed after a failed plan"
    ),
    ("initial_planning_time_s", "mppi"): (
        "our MPPI is a reimplementation of the original's (its costs, horizon rule and follower) "
        "over our model; whether it departs from the original is the subject of issue 11's "
        "fair-baseline investigation"
    ),
    ("initial_planning_time_s", "*"): "the planner and the machine differ from the paper's",
    ("success", "crrtc"): (
        "our validity test (exact mesh collisions with a margin, clinical range of motion, a "
        "1 mm contact tolerance) is stricter than the original's 3 cm grasp test, and goals are "
        "drawn by our sampler on the start's inverse-kinematics branch"
    ),
    ("task_success", "*"): (
        "tasks are executed in our MuJoCo model (compliant weld grasp, passive arm, the named "
        "disturbance) with monitoring, repair and replanning, not in the paper's PyBullet "
        "pipeline, and success also requires every executed state valid and the grasp force "
        "under its limit"
    ),
    ("initial_plan_success", "learned-filter"): (
        "our checker is trained on our own labels and dataset (see the checker table), so its "
        "false negatives fall elsewhere than the paper's"
    ),
    ("initial_plan_success", "*"): "our planners and validity test differ from the paper's",
    ("contact_pos_error_m", "plan"): (
        "a planned path is projected to the projector's 1e-6 tolerance, while the paper's "
        "residuals come from an iterative projection accepted within the original's 3 cm grasp "
        "test"
    ),
    ("contact_pos_error_m", "executed"): (
        "executed residuals are those of our compliant weld in MuJoCo, not PyBullet's"
    ),
    ("ee_move_distance_m", "*"): (
        "goals come from our sampler (and another robot placement), and the distance is the "
        "grasp point's path in our model"
    ),
    ("ee_displacement_m", "*"): "our candidate goals come from our sampler and scene geometry",
    ("projection_success_rate", "*"): (
        "the paper does not define its 'global projection success rate'; ours is the share of "
        "the planner's projector calls that succeeded, most of them steering steps near the tree"
    ),
    ("projection", "*"): (
        "our handshake projector and validity test are not the original's: collisions are exact "
        "meshes with a margin and the range of motion is clinical"
    ),
    ("checker", "*"): (
        "our labels come from our validity test and our dataset's mix of sources, and a checker "
        "built by `m4c eval all` trains on far fewer states than the paper's 60,000"
    ),
}


def reason(metric: str, planner: str) -> str:
    return REASONS.get((metric, planner)) or REASONS.get((metric, "*"), "see the experiment")


def _rate(c: Any) -> float | None:
    return c[0] / c[1] if c and c[1] else None


def _fmt(v: Any) -> str:
    """A count as ``k/n``, a described metric or the paper's ``(mean, std)`` as its mean."""
    if isinstance(v, list | tuple) and len(v) == 2 and all(isinstance(x, int) for x in v):
        return f"{v[0]}/{v[1]}"
    if isinstance(v, dict):
        return f"{v['mean']:.4g} (mean of {v['n']})"
    if isinstance(v, list | tuple):
        return f"{v[0]:.4g} (mean)"
    return f"{v:.4g}"


def _differs(ours: Any, paper: Any, metric: str) -> bool:
    if ours is None or paper is None:
        return False
    if isinstance(paper, list) and all(isinstance(x, int) for x in paper):
        return _rate(ours) != _rate(paper)
    o = ours["mean"] if isinstance(ours, dict) else float(ours)
    p = paper[0] if isinstance(paper, list) else float(paper)
    if metric.startswith("ee_"):
        return abs(o - p) > 0.3 * abs(p)
    if p == 0:
        return o != 0
    return not 0.5 <= o / p <= 2.0


# (our summary key, the paper's key, how the sentence names it)
_COMPARED = (
    ("task_success", "task_success", "task success"),
    ("initial_plan_success", "initial_plan_success", "initial-plan success"),
    ("success", "success", "plan success"),
    ("initial_planning_time_s", "initial_planning_time_s", "mean initial planning time [s]"),
    ("ee_move_distance_m", "ee_move_distance_m", "mean grasp move distance [m]"),
    ("ee_displacement_m", "ee_displacement_m", "mean far-goal displacement [m]"),
    ("max_contact_pos_error_m", "contact_pos_error_m", "mean contact position error [m]"),
    ("contact_pos_error_m", "contact_pos_error_m", "mean contact position error [m]"),
    ("projection_success_rate", "projection_success_rate", "projection success rate"),
)
_GROUP_KEYS = ("planner", "scene", "disturbance")


def _failures(doc: dict[str, Any], row: dict[str, Any], key: str) -> str:
    """The most frequent reasons of the row's trials that failed ``key`` (a success count)."""
    keys = [k for k in _GROUP_KEYS if k in row]
    counts: dict[str, int] = {}
    for t in doc["trials"]:
        if all(t.get(k) == row[k] for k in keys) and t.get(key) is False:
            text = str(t.get("reason") or "no reason given").split(" (")[0].split(": ")[0][:70]
            counts[text] = counts.get(text, 0) + 1
    top = sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))[:2]
    return "; ".join(f"{n}x {text}" for text, n in top)


def _row_differences(doc: dict[str, Any]) -> Iterator[str]:
    """One sentence per experiment, metric and reason, over every row that differs."""
    name = doc["experiment"]
    places: dict[tuple[str, str], list[str]] = {}
    for row in doc["summary"]:
        ref = row.get("paper") or {}
        planner = row.get("planner", "crrtc")
        where = " / ".join(str(row[k]) for k in _GROUP_KEYS if k in row)
        for ours_key, paper_key, metric in _COMPARED:
            ours, theirs = row.get(ours_key), ref.get(paper_key)
            if ours_key not in row or not _differs(ours, theirs, ours_key):
                continue
            if paper_key == "contact_pos_error_m":
                why = reason(paper_key, "plan" if name == "analytical_50" else "executed")
            else:
                why = reason(paper_key, planner)
            item = f"{where} {_fmt(ours)} (paper {_fmt(theirs)})"
            failed = _failures(doc, row, ours_key) if ours_key.endswith("success") else ""
            places.setdefault((metric, why), []).append(
                item + (f" [failures: {failed}]" if failed else "")
            )
    for (metric, why), items in places.items():
        yield f"`{name}`, {metric}: {', '.join(items)}; because {why}."


def _projection_differences(doc: dict[str, Any]) -> Iterator[str]:
    from eval.paper import PROJECTION_ATTEMPTS

    for p in doc.get("projections", []):
        ref = PROJECTION_ATTEMPTS.get(p["scene"])
        if p["projector"] != "handshake" or ref is None or not p["samples"]:
            continue
        ours, theirs = p["valid"] / p["samples"], ref["valid"] / ref["attempts"]
        if abs(ours - theirs) > 0.05:
            yield (
                f"`analytical_50`, {p['scene']}: {ours:.3f} of the paper's sampler's projections "
                f"are valid against the paper's {theirs:.3f}, because {reason('projection', '*')}."
            )


def _checker_differences(doc: dict[str, Any]) -> Iterator[str]:
    from eval.paper import CHECKER

    for s in doc.get("scores", []):
        m, ref = s["metrics"], CHECKER["f1"]
        items = [
            f"{key} {m['f1'][key]:.3f} (paper {ref[key]:.3f})"
            for key in ("accuracy", "precision", "recall", "fpr")
            if m["f1"].get(key) is not None and abs(m["f1"][key] - ref[key]) > 0.05
        ]
        if m.get("auroc") is not None and abs(m["auroc"] - ref["auroc"]) > 0.02:
            items.append(f"AUROC {m['auroc']:.4f} (paper {ref['auroc']})")
        if items:
            yield (
                f"`checker`, {s['group']} ({s['features']} features), at the F1 threshold: "
                f"{', '.join(items)}; because {reason('checker', '*')}."
            )


def differences(doc: dict[str, Any]) -> list[str]:
    """One sentence per place where a results.json differs from the paper, with the reason."""
    return [
        *_row_differences(doc),
        *_projection_differences(doc),
        *_checker_differences(doc),
    ]


def write_report(
    out: Path, written: dict[str, Any], built: dict[str, Any], elapsed_s: float, command: str
) -> Path:
    """Write ``out/report.md`` over the experiments ``written`` (name -> `Written`)."""
    lines = ["# Manip4Care+ experiments: ours beside the paper's", "", f"`{command}`", ""]
    docs = {n: json.loads(w.results.read_text(encoding="utf-8")) for n, w in written.items()}
    first = next(iter(docs.values()), None)
    if first is not None:
        prov = first["provenance"]
        versions = ", ".join(f"{k} {v}" for k, v in prov["versions"].items() if v)
        dirty = " (with local changes)" if prov["git"]["dirty"] else ""
        lines += [
            f"git {prov['git']['commit']}{dirty}; "
            f"{versions}; executor {prov['executor']['name']} ({prov['executor']['workers']} "
            f"workers); {elapsed_s / 60:.1f} min in all.",
            "",
        ]
    if built.get("commands"):
        sizes = built.get("sizes", {})
        lines += [
            "## Built datasets and checkpoints",
            "",
            f"Not given on the command line, so built small: {sizes.get('positives')} positives "
            f"and {sizes.get('negatives')} negatives per scene and dataset, {sizes.get('epochs')} "
            f"epochs, {sizes.get('onpolicy_plans')} harvested plans per on-policy checkpoint "
            f"({sizes.get('onpolicy_features')} features) "
            "(the paper: 5,000 + 25,000 per scene). The same, command by command:",
            "",
            "```bash",
            *built["commands"],
            "```",
            "",
        ]
    diffs = []
    for name, w in written.items():
        doc = docs[name]
        rel = w.out.relative_to(out) if w.out.is_relative_to(out) else w.out
        table = w.table.read_text(encoding="utf-8").split("\n", 1)[1].strip()
        lines += [
            f"## {doc['title']}",
            "",
            f"[table]({rel}/table.md), [every trial]({rel}/results.json)",
            "",
            table,
            "",
            *(f"![{p.stem}]({rel}/{p.name})" for p in w.plots),
            "",
        ]
        diffs += differences(doc)
    lines += ["## Where we differ from the paper, and why", ""]
    lines += [f"- {d}" for d in diffs] or ["- Nowhere beyond the thresholds above."]
    names = ", ".join(f"{p.label} = {p.display}" for p in PLANNER_LABELS.values())
    lines += ["", f"Planner labels: {names}.", ""]
    return write_atomic(out / "report.md", "\n".join(lines))
