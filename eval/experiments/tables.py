"""Summary statistics of trial records and Markdown tables with the paper's numbers beside ours."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

NA = "—"


def groups(records: Iterable[dict[str, Any]], *keys: str) -> dict[tuple, list[dict[str, Any]]]:
    """Records grouped by the values of ``keys``, in first-seen order."""
    out: dict[tuple, list[dict[str, Any]]] = {}
    for r in records:
        out.setdefault(tuple(r[k] for k in keys), []).append(r)
    return out


def values(records: Iterable[dict[str, Any]], key: str) -> list[float]:
    """The finite numbers under ``key`` (missing, None and NaN left out)."""
    out = []
    for r in records:
        v = r.get(key)
        if isinstance(v, bool) or v is None:
            continue
        if isinstance(v, int | float) and math.isfinite(v):
            out.append(float(v))
    return out


def count(records: Sequence[dict[str, Any]], key: str) -> tuple[int, int] | None:
    """``(true, known)`` over the records where ``key`` is a bool; None when none is."""
    known = [r[key] for r in records if isinstance(r.get(key), bool)]
    return (sum(known), len(known)) if known else None


def describe(xs: Sequence[float]) -> dict[str, float] | None:
    """Mean, sample standard deviation (0 for one value), median, 95th percentile, min, max and
    count; None for no values."""
    if not xs:
        return None
    a = np.asarray(xs, dtype=float)
    return {
        "n": len(a),
        "mean": float(a.mean()),
        "std": float(a.std(ddof=1)) if len(a) > 1 else 0.0,
        "median": float(np.median(a)),
        "p95": float(np.percentile(a, 95)),
        "min": float(a.min()),
        "max": float(a.max()),
    }


def _num(v: float, digits: int) -> str:
    """``digits`` decimals, or 3 significant digits in scientific notation for values too small
    to show that way (0 as ``0``)."""
    if v == 0:
        return "0"
    if abs(v) >= 10.0**-digits or digits == 0:
        return f"{v:.{digits}f}"
    return f"{v:.2e}"


def fmt_count(c: tuple[int, int] | None) -> str:
    return NA if c is None else f"{c[0]}/{c[1]}"


def fmt_ms(d: dict[str, float] | tuple[float, float] | None, digits: int = 3) -> str:
    """``mean ± std`` of a `describe` result or of a paper's ``(mean, std)``."""
    if d is None:
        return NA
    mean, std = (d["mean"], d["std"]) if isinstance(d, dict) else d
    return f"{_num(mean, digits)} ± {_num(std, digits)}"


def fmt_stat(d: dict[str, float] | None, key: str, digits: int = 3) -> str:
    return NA if d is None else _num(d[key], digits)


def fmt_value(v: float | None, digits: int = 3) -> str:
    return NA if v is None or (isinstance(v, float) and not math.isfinite(v)) else _num(v, digits)


def markdown(header: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    """A Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def paper_pair(
    ours: str, paper: object, fmt: Callable[[Any], str] = lambda p: fmt_ms(p)
) -> list[str]:
    """``[ours, paper]`` cells (the paper's formatted with ``fmt``, or — when it has none)."""
    return [ours, NA if paper is None else fmt(paper)]
