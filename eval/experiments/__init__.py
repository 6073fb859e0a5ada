"""The paper's experiments, one module each (``python -m eval.experiments.NAME``, or
``m4c eval NAME``), their frame (`frame`: options, outputs, provenance), the trial pool that runs
their trials (`trial_pool`: local processes or Ray), one trial as a record (`trials`), summaries
and tables with the paper's columns (`comparison`, `tables`, `battery_table`), `plots`, the
paper's numbers (`paper`), ``report.md`` (`report`) and all of them in one run (`suite`)."""

__all__: list[str] = []
