"""The battery's summary: one row per (scene, condition), from the executed trials' records.

`battery_table` is the full table (``table.md`` of ``execute_50 --battery``); it ends with
`battery_summary`, the scenes side by side per condition (the README's and
``docs/execution.md``'s table). ``python -m eval.experiments.battery_table RESULTS.json`` prints
both again from a run's ``results.json``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from eval.experiments.tables import groups


def _median(values: list[float]) -> float | None:
    v = [x for x in values if x is not None and np.isfinite(x)]
    return float(np.median(v)) if v else None


def battery_rows(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per scene and condition: counts, extremes and medians (see `eval.experiments.execute_50`)."""
    undisturbed = {
        (r["scene"], r["seed"]): r["executed_time_s"]
        for r in records
        if r.get("condition") == "none" and r["task_success"]
    }
    rows = []
    for (scene, condition), rs in groups(records, "scene", "condition").items():
        ok = [r for r in rs if r["task_success"]]
        ratios = [
            r["executed_time_s"] / undisturbed[(scene, r["seed"])]
            for r in ok
            if (scene, r["seed"]) in undisturbed
        ]
        latencies = [v for r in rs for v in r["replan_latencies_s"]]
        initial = _median([r["initial_planning_time_s"] for r in rs])
        # by the measured forces, whatever ended the task ("person resisting" included)
        limit_q = [r for r in rs if r["quasi_static_force_n"] > r["force_limit_n"]]
        limit_t = [r for r in rs if r["peak_grasp_force_n"] > r["transient_force_limit_n"]]
        slips = [
            abs(r["slip_estimated_m"] - r["slip_simulated_m"])
            for r in rs
            if r["slip_simulated_m"] > 0
        ]
        rows.append(
            {
                "scene": scene,
                "condition": condition,
                "trials": len(rs),
                "success": len(ok),
                "person_resisting": sum(r["outcome"] == "person resisting" for r in rs),
                "quasi_static_violations": len(limit_q),
                "transient_violations": len(limit_t),
                "peak_force_n": max(r["peak_grasp_force_n"] for r in rs),
                "peak_quasi_static_force_n": max(r["quasi_static_force_n"] for r in rs),
                "max_rom_overshoot_rad": max(r["max_rom_overshoot_rad"] for r in rs),
                "rom_overshoot_tasks": sum(
                    r["max_rom_overshoot_rad"] > r["rom_tolerance_rad"] for r in rs
                ),
                **{
                    k: float(np.mean([r[k] for r in rs]))
                    for k in ("slowdowns", "holds", "yields", "repairs", "replans", "regrasps")
                },
                "max_slip_error_m": max(slips) if slips else None,
                "max_slip_m": max((r["slip_simulated_m"] for r in rs), default=0.0),
                "time_ratio_median": _median(ratios),
                "latency_median_s": _median(latencies),
                "initial_planning_median_s": initial,
                "real_time_factor_median": _median([r["real_time_factor"] for r in rs]),
                "failures": sorted({(r["reason"] or "")[:70] for r in rs if not r["task_success"]}),
            }
        )
    return rows


def _f(v: float | None, digits: int) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def _latency(r: dict[str, Any]) -> str:
    """A row's recovery latency against its initial plan (medians), or "-"."""
    if r["latency_median_s"] is None or not r["initial_planning_median_s"]:
        return "-"
    return f"{r['latency_median_s'] * 1e3:.0f} / {r['initial_planning_median_s'] * 1e3:.0f} ms"


def battery_table(rows: list[dict[str, Any]], name: str) -> str:
    """A Markdown table of `battery_rows`."""
    head = (
        "| scene | condition | success | person resisting | force > limit (q-s / transient) "
        "| peak force N (transient / q-s) | ROM overshoot rad | slow / hold / yield / repair / "
        "replan / re-grasp (mean) | slip error mm | time vs undisturbed | latency / initial plan "
        "| real-time factor |"
    )
    lines = [f"Battery `{name}`, Constraint-RRTConnect.", "", head, "|" + "---|" * 12]
    for r in rows:
        acts = " / ".join(
            f"{r[k]:.1f}"
            for k in ("slowdowns", "holds", "yields", "repairs", "replans", "regrasps")
        )
        lat = _latency(r)
        slip = "-" if r["max_slip_error_m"] is None else f"{r['max_slip_error_m'] * 1e3:.2f}"
        lines.append(
            f"| {r['scene']} | {r['condition']} | {r['success']}/{r['trials']} "
            f"| {r['person_resisting']} | {r['quasi_static_violations']} / "
            f"{r['transient_violations']} | {r['peak_force_n']:.0f} / "
            f"{r['peak_quasi_static_force_n']:.0f} | {r['max_rom_overshoot_rad']:.3f} | {acts} "
            f"| {slip} | {_f(r['time_ratio_median'], 2)} | {lat} "
            f"| {_f(r['real_time_factor_median'], 1)} |"
        )
    fails = [(r["scene"], r["condition"], r["failures"]) for r in rows if r["failures"]]
    if fails:
        lines += ["", "Failures by reason:"]
        lines += [f"- {s}, {c}: " + "; ".join(f) for s, c, f in fails]
    lines += ["", "The scenes side by side:", "", battery_summary(rows)]
    return "\n".join(lines)


def battery_summary(rows: list[dict[str, Any]]) -> str:
    """Per condition, the scenes side by side (in the order of ``rows``): success (with "person
    resisting" tasks), tasks over the force limits, tasks past the range-of-motion tolerance,
    the largest overshoot, and the recovery latency against the initial plan (medians)."""
    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    by = {(r["scene"], r["condition"]): r for r in rows}
    names = ", ".join(scenes)
    head = (
        f"| condition | success {' / '.join(scenes)} | tasks over the force limit (quasi-static "
        f"/ transient), {names} | ROM overshoot past the tolerance, tasks {names} | largest "
        f"overshoot [rad] | latency / initial plan, medians, {names} |"
    )
    lines = [head, "|" + "---|" * 6]
    for condition in dict.fromkeys(r["condition"] for r in rows):
        cells = [by.get((s, condition)) for s in scenes]
        present = [c for c in cells if c is not None]

        def each(fmt: Any, sep: str = ", ", cells: list = cells) -> str:
            return sep.join("-" if c is None else fmt(c) for c in cells)

        def success(c: dict[str, Any]) -> str:
            extra = f" (+{c['person_resisting']} resisting)" if c["person_resisting"] else ""
            return f"{c['success']}/{c['trials']}{extra}"

        def forces(c: dict[str, Any]) -> str:
            return f"{c['quasi_static_violations']} / {c['transient_violations']}"

        worst = max(c["max_rom_overshoot_rad"] for c in present)
        lines.append(
            f"| {condition} | {each(success, ' / ')} | {each(forces)} "
            f"| {each(lambda c: str(c['rom_overshoot_tasks']))} | {worst:.3f} | {each(_latency)} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Print the battery's tables again from a run's ``results.json``."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m eval.experiments.battery_table RESULTS.json", file=sys.stderr)
        return 2
    try:
        data = json.loads(Path(args[0]).read_text())
        records, name = data["trials"], data["config"]["battery"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        print(f"error: {args[0]}: not a battery's results.json ({exc})", file=sys.stderr)
        return 1
    print(battery_table(battery_rows(records), _battery_name(name)))
    return 0


def _battery_name(given: str) -> str:
    """The name a battery given as ``--battery`` (a name or a TOML path) calls itself."""
    from toolkit.battery import load_battery
    from toolkit.errors import ToolkitError

    try:
        return load_battery(given).name
    except (ToolkitError, OSError):
        return Path(given).stem


if __name__ == "__main__":
    raise SystemExit(main())
