"""The robot's trajectory as CSV: a header ``t, q_<joint>..., qd_<joint>..., qdd_<joint>...`` and
one row per sample, in seconds and radians (floats written exactly, by ``repr``)."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from eval.export.robot_trajectory import RobotTrajectory
from eval.output import write_atomic
from toolkit import ArgumentError


def csv_header(joint_names: tuple[str, ...]) -> list[str]:
    return ["t", *(f"{k}_{n}" for k in ("q", "qd", "qdd") for n in joint_names)]


def write_csv(traj: RobotTrajectory, out: str | Path, flag: str = "-o") -> Path:
    """Write the CSV file ``out`` (atomically) and return it."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(csv_header(traj.joint_names))
    rows = np.column_stack(
        [traj.times_s, traj.positions_rad, traj.velocities_rad_s, traj.accelerations_rad_s2]
    )
    w.writerows([[repr(float(v)) for v in row] for row in rows])
    return write_atomic(out, buf.getvalue(), flag)


def read_csv(path: str | Path) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Joint names, times (n,) [s], positions, velocities, accelerations (n, 6) of a CSV that
    `write_csv` wrote.

    Raises:
        ArgumentError: (named by the file) a header or a row that is not of that form.
    """
    src = str(path)
    try:
        rows = list(csv.reader(Path(path).read_text(encoding="utf-8").splitlines()))
    except (OSError, UnicodeDecodeError) as exc:
        raise ArgumentError(src, f"cannot be read as CSV text ({exc})") from exc
    if not rows or rows[0][:1] != ["t"] or (len(rows[0]) - 1) % 3:
        raise ArgumentError(src, "expected a header t, q_<joint>..., qd_<joint>..., qdd_<joint>...")
    n = (len(rows[0]) - 1) // 3
    names = [h.removeprefix("q_") for h in rows[0][1 : 1 + n]]
    if rows[0] != csv_header(tuple(names)):
        raise ArgumentError(src, f"header {rows[0]} is not {csv_header(tuple(names))}")
    try:
        data = np.array([[float(v) for v in r] for r in rows[1:]], dtype=float)
    except ValueError as exc:
        raise ArgumentError(src, f"a row is not numbers: {exc}") from exc
    if data.ndim != 2 or data.shape[1] != 1 + 3 * n:
        raise ArgumentError(src, f"rows must have {1 + 3 * n} values")
    return names, data[:, 0], data[:, 1 : 1 + n], data[:, 1 + n : 1 + 2 * n], data[:, 1 + 2 * n :]
