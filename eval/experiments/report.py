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

from eval.experiments.trials import PLANNER_LABELS
from eval.output import write_atomic

# Where the difference from the paper is split: a row run in the paper's configuration by our code
# on the same trials (`eval.experiments.trials.PlannerLabel.paper_configuration_of`) measures the
# configuration's share; the rest is "everything else", said as such and not explained further.
EVERYTHING_ELSE = (
    "everything else (our model, validity test, goals, implementation and machine), not split "
    "further"
)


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


def _ablation(doc: dict[str, Any], row: dict[str, Any]) -> dict[str, Any] | None:
    """The summary row that runs ``row``'s trials in the paper's configuration, if there is
    one."""
    keys = [k for k in _GROUP_KEYS if k in row and k != "planner"]
    for other in doc["summary"]:
        label = PLANNER_LABELS.get(other.get("planner", ""))
        if (
            label is not None
            and label.paper_configuration_of == row.get("planner", "crrtc")
            and all(other.get(k) == row[k] for k in keys)
        ):
            return other
    return None


def _row_differences(doc: dict[str, Any]) -> Iterator[str]:
    """One sentence per row and metric that differs from the paper: split into the paper's
    configuration's share where an ablation row measures it, else said to be unmeasured."""
    name = doc["experiment"]
    for row in doc["summary"]:
        ref = row.get("paper") or {}
        label = PLANNER_LABELS.get(row.get("planner", "crrtc"))
        if label is not None and label.paper_configuration_of is not None:
            continue  # an ablation row is the measure, not a result beside the paper
        where = " / ".join(str(row[k]) for k in _GROUP_KEYS if k in row)
        ablation = _ablation(doc, row)
        for ours_key, paper_key, metric in _COMPARED:
            ours, theirs = row.get(ours_key), ref.get(paper_key)
            if ours_key not in row or not _differs(ours, theirs, ours_key):
                continue
            failed = _failures(doc, row, ours_key) if ours_key.endswith("success") else ""
            head = f"`{name}`, {where}, {metric}: ours {_fmt(ours)}, the paper's {_fmt(theirs)}"
            if failed:
                head += f" [our failures: {failed}]"
            config = None if ablation is None else ablation.get(ours_key)
            if config is None:
                yield f"{head}; no ablation row measures why."
                continue
            yield (
                f"{head}; the paper's configuration on our code and the same trials: "
                f"{_fmt(config)} ({ablation['planner']}), so the configuration accounts for "
                f"{_fmt(ours)} against {_fmt(config)} and {EVERYTHING_ELSE} for {_fmt(config)} "
                f"against {_fmt(theirs)}."
            )


def _projection_differences(doc: dict[str, Any]) -> Iterator[str]:
    from eval.experiments.paper import PROJECTION_ATTEMPTS

    for p in doc.get("projections", []):
        ref = PROJECTION_ATTEMPTS.get(p["scene"])
        if p["projector"] != "handshake" or ref is None or not p["samples"]:
            continue
        ours, theirs = p["valid"] / p["samples"], ref["valid"] / ref["attempts"]
        if abs(ours - theirs) > 0.05:
            yield (
                f"`analytical_50`, {p['scene']}: {ours:.3f} of the paper's sampler's projections "
                f"are valid against the paper's {theirs:.3f}; this is the paper's sampler and "
                f"projector on our code, so the difference is {EVERYTHING_ELSE}."
            )


def _checker_differences(doc: dict[str, Any]) -> Iterator[str]:
    from eval.experiments.paper import CHECKER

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
                f"{', '.join(items)}; these are the paper's features and network on our labels, "
                f"so the difference is {EVERYTHING_ELSE}."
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
    lines += ["## Where we differ from the paper, and what measures why", ""]
    lines += [f"- {d}" for d in diffs] or ["- Nowhere beyond the thresholds above."]
    names = ", ".join(f"{p.label} = {p.display}" for p in PLANNER_LABELS.values())
    lines += ["", f"Planner labels: {names}.", ""]
    return write_atomic(out / "report.md", "\n".join(lines))
