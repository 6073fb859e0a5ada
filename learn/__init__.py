"""Learned constraint checking (dataset, MLP, calibration, planner modes): see issue 4."""

__all__: list[str] = []
