"""Atomic file writes: a reader (or a killed writer) sees the old file or the new one, never half of one."""
from __future__ import annotations

import json
import os
from pathlib import Path


def atomic_write(path: str | Path, write) -> None:
    """``write(tmp)`` to a temporary file beside `path` (the folder created if missing), then rename it to `path`;
    where `write` raises, the temporary file is removed and `path` is left as it was."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.tmp{os.getpid()}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write `text` to `path` through a temporary file in the same folder (created if missing) and a rename."""
    atomic_write(path, lambda tmp: tmp.write_text(text))


def atomic_save(obj, path: str | Path) -> None:
    """``torch.save(obj)`` to `path` through a temporary file in the same folder (created if missing) and a rename."""
    import torch

    atomic_write(path, lambda tmp: torch.save(obj, tmp))


def _plain(v):
    """numpy scalars and arrays as JSON numbers and lists; anything else is a TypeError (no silent coercion)."""
    import numpy as np

    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(f"{type(v).__name__} is not JSON: convert it before writing ({v!r:.80})")


def atomic_json(doc: dict, path: str | Path) -> None:
    """`doc` as indented JSON (numpy scalars and arrays converted; any other non-JSON value raises TypeError)."""
    atomic_write_text(path, json.dumps(doc, indent=1, default=_plain) + "\n")


class JsonLines:
    """Append-only JSON lines: each record goes out in one ``write`` of a whole line, so a killed writer leaves
    only complete lines. The file is truncated when opened."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND, 0o644)

    def write(self, record: dict) -> None:
        os.write(self._fd, (json.dumps(record, separators=(",", ":")) + "\n").encode())

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
