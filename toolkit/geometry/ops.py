"""The few element-wise operations the shared geometry formulas need, for each array library.

The formulas of `toolkit.geometry.lie` and `toolkit.geometry.primitives` are written once, on
components (a 3-vector is three arrays, a rotation nine), and evaluated by NumPy, PyTorch or CasADi
through one of these namespaces. ``eps`` is added under square roots whose argument can be zero:
0 for NumPy (exact values), a tiny constant where derivatives must stay finite (`Ops.eps`
for distances, `Ops.eps_angle` for the log maps' sines).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Ops:
    """Element-wise operations of one array library."""

    where: Callable[[Any, Any, Any], Any]
    sqrt: Callable[[Any], Any]
    atan2: Callable[[Any, Any], Any]
    tan: Callable[[Any], Any]
    clip: Callable[[Any, float | None, float | None], Any]  # either bound may be None
    maximum: Callable[[Any, Any], Any]  # of two arrays
    minimum: Callable[[Any, Any], Any]
    logical_and: Callable[[Any, Any], Any]
    eps: float  # added under square roots of squared distances [m^2]
    eps_angle: float  # ... and of squared sines in the log maps


NUMPY = Ops(
    np.where, np.sqrt, np.arctan2, np.tan, np.clip, np.maximum, np.minimum, np.logical_and, 0.0, 0.0
)


def torch_ops() -> Ops:
    """Operations on PyTorch tensors (differentiable; ``eps`` keeps gradients finite)."""
    import torch

    return Ops(
        torch.where,
        torch.sqrt,
        torch.atan2,
        torch.tan,
        torch.clamp,
        torch.maximum,
        torch.minimum,
        torch.logical_and,
        1e-12,
        1e-30,
    )


def casadi_ops() -> Ops:
    """Operations on CasADi expressions (symbolic; ``eps`` keeps derivatives finite)."""
    import casadi as ca

    def clip(x: Any, lo: float | None, hi: float | None) -> Any:
        x = x if lo is None else ca.fmax(x, lo)
        return x if hi is None else ca.fmin(x, hi)

    return Ops(
        lambda c, a, b: ca.if_else(c, a, b),
        ca.sqrt,
        ca.atan2,
        ca.tan,
        clip,
        ca.fmax,
        ca.fmin,
        ca.logic_and,
        1e-30,
        1e-30,
    )
