"""The top floor: the ``m4c`` command line (`eval.cli`), the paper's experiments
(`eval.experiments`, ``python -m eval.experiments.NAME``), benchmarks (`eval.bench`,
``python -m eval.bench.NAME``), the offline viewer (`eval.viewer`) and the soak (`eval.soak`)."""

__all__: list[str] = []
