"""Where a result came from: the checkout's git commit (and whether it had local changes), for
``m4c --version`` and the experiments' ``results.json``."""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]


def git_state() -> dict[str, Any]:
    """``{"commit": SHA or None, "dirty": bool or None}`` of the checkout this code runs from
    (None outside a git checkout, e.g. an installed wheel); untracked files do not count."""

    def git(*cmd: str) -> str | None:
        try:
            p = subprocess.run(
                ["git", "-C", str(REPO), *cmd], capture_output=True, text=True, timeout=10
            )
        except (OSError, subprocess.SubprocessError):
            return None
        return p.stdout.strip() if p.returncode == 0 else None

    commit = git("rev-parse", "HEAD")
    status = git("status", "--porcelain", "--untracked-files=no") if commit else None
    return {"commit": commit, "dirty": None if status is None else bool(status)}


def version_text() -> str:
    """The package's version and the commit, e.g. ``0.1.0 (commit 8b72d1f, local changes)``."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        text = version("manip4care-plus")
    except PackageNotFoundError:
        text = "(not installed)"
    g = git_state()
    if g["commit"] is None:
        return f"{text} (no git checkout)"
    return f"{text} (commit {g['commit'][:12]}{', local changes' if g['dirty'] else ''})"
