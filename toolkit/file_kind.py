"""What a file is, from its first bytes, in words for an error message ("JSON text", ...).

Loaders of scenes, datasets and checkpoints say what they were given when it is not what they
expected, instead of passing on a parser's message about the wrong format.
"""

from __future__ import annotations

import re

ZIP_ARCHIVE = "a zip archive"
HEAD_BYTES = 512  # how much of a file `file_kind` needs
# an object, or an array of values (a TOML table header such as "[robot]" is not JSON)
_JSON_START = re.compile(r'\{|\[\s*($|[\[{"\-\d\]]|true|false|null)')
_MAGIC: tuple[tuple[bytes, str], ...] = (
    (b"PK\x03\x04", ZIP_ARCHIVE),
    (b"PK\x05\x06", ZIP_ARCHIVE),  # an empty zip archive
    (b"\x93NUMPY", "a single NumPy array (.npy)"),
    (b"\x89PNG", "a PNG image"),
    (b"%PDF", "a PDF document"),
    (b"\x1f\x8b", "gzip-compressed data"),
    (b"\x80", "a Python pickle"),
)


def file_kind(head: bytes) -> str:
    """The kind of a file whose first bytes (up to `HEAD_BYTES`) are ``head``: ``"an empty
    file"``, `ZIP_ARCHIVE` (npz datasets and PyTorch checkpoints are zip archives), another known
    binary format, ``"JSON text"``, ``"XML text"``, ``"text"`` or ``"binary data"``."""
    if not head:
        return "an empty file"
    for magic, kind in _MAGIC:
        if head.startswith(magic):
            return kind
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError as exc:
        if exc.start < len(head) - 3 or b"\x00" in head:  # not a character cut by the head
            return "binary data"
        text = head[: exc.start].decode("utf-8")
    if "\x00" in text:
        return "binary data"
    stripped = text.lstrip()
    if _JSON_START.match(stripped):
        return "JSON text"
    if stripped.startswith("<"):
        return "XML text"
    return "text"
