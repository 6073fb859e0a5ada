"""Experiments (``python -m eval.<name>``) and the ``m4c`` command line."""

__all__: list[str] = []
