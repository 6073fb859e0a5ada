"""The learned checkers shipped for the built-in scenes (``--checker builtin``): `fast` features,
64-64, trained on 300,000 (supine) and 150,000 (seated) states labelled by the batched validity
test; how they were made and how good they are held out: ``docs/learned-checker.md``
(*The shipped checkers*). They load like any other checkpoint (``torch.load(weights_only=True)``).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from toolkit.errors import UnknownNameError

BUILTIN = "builtin"  # the checker name that means: the one shipped for the scene
PRETRAINED_SCENES: tuple[str, ...] = ("seated", "supine")


def pretrained_checkpoint(scene: str) -> Path:
    """The shipped checkpoint of built-in scene ``scene``.

    Raises:
        UnknownNameError: no checker is shipped for that scene (a scene of one's own: train
            one, ``docs/learned-checker.md``).
    """
    if scene not in PRETRAINED_SCENES:
        raise UnknownNameError("pretrained checker for scene", scene, PRETRAINED_SCENES)
    return Path(str(resources.files("learn").joinpath("checkpoints", f"{scene}.pt")))
