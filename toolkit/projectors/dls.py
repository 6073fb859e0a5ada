"""Damped least squares on the full 10-D state, each step a box-constrained QP (ProxSuite).

Step: ``min_dx 1/2 |J dx + e|^2 + 1/2 lambda |dx|^2`` subject to ``x_lower <= x + dx <= x_upper``
and ``|dx_i| <= max_step``, with ``e`` the contact residual and ``J`` its Jacobian, and
``lambda = damping + mu |e|^2`` (Levenberg-Marquardt style). Joint limits hold at every iterate,
not only after clipping at the end.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import proxsuite

from toolkit.constraint import finite_state
from toolkit.projectors.base import ProjectionResult, ProjectorBase


@dataclass(eq=False)
class DLSProjector(ProjectorBase):
    """Damped Gauss-Newton on the contact residual with joint limits as QP box constraints."""

    name = "dls"
    max_iterations: int = 50
    damping: float = 1e-6
    mu: float = 1e-2
    max_step_rad: float = 0.5
    _qp: proxsuite.proxqp.dense.QP | None = field(default=None, init=False, repr=False)

    def _step(self, H: np.ndarray, g: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        if self._qp is None:
            qp = proxsuite.proxqp.dense.QP(10, 0, 0, True)
            qp.settings.eps_abs = 1e-12
            qp.settings.verbose = False
            qp.init(H, g, None, None, None, None, None, lo, hi)
            self._qp = qp
        else:
            self._qp.update(H=H, g=g, l_box=lo, u_box=hi)
        self._qp.solve()
        return np.asarray(self._qp.results.x, dtype=float).copy()

    def project(self, x: object) -> ProjectionResult:
        m = self.model
        cur = np.clip(finite_state(m, x), m.x_lower, m.x_upper)
        for it in range(1, self.max_iterations + 1):
            e, J = self.constraint.residual_and_jacobian(cur)
            pos, rot = float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))
            if pos <= self.tol_pos_m and rot <= self.tol_rot_rad:
                return ProjectionResult(cur, True, it - 1, pos, rot)
            lam = self.damping + self.mu * float(e @ e)
            H = J.T @ J + lam * np.eye(10)
            g = J.T @ e
            lo = np.maximum(m.x_lower - cur, -self.max_step_rad)
            hi = np.minimum(m.x_upper - cur, self.max_step_rad)
            dx = self._step(H, g, lo, hi)
            cur = np.clip(cur + dx, m.x_lower, m.x_upper)
        return self.result(cur, self.max_iterations)
