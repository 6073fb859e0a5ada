"""Benchmarks, each ``python -m eval.bench.NAME``: `plan` (planning time and projections per
variant), `lattice` (the planner's lattice stage), `checker` (planning with a learned checker),
`validity` (one-state, batched and learned tests on the same states), `tradeoff` (learned
checkers' quality against their cost), `bathing` (bed bathing planned round by round). Each
prints the machine; the timing ones a ratio against a reference measured in the same run."""

__all__: list[str] = []
