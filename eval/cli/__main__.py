"""``python -m eval.cli``: the same as ``m4c``."""

from eval.cli.main import main

raise SystemExit(main())
