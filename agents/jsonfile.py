"""Reading the project's JSON files (catalogues, presets, calibrations, run files) with one-line errors.

Every loader reads through ``read_json`` and prefixes the problem with what the file is and how to fix it, so a
missing, unreadable, binary or malformed file gives the same kind of message everywhere, never a traceback.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any


class JsonFileError(ValueError):
    """A JSON file that cannot be read or parsed; the message (one line) says why, without the path."""


def read_json(path: str | Path) -> Any:
    """The parsed contents of the JSON file at `path`. JsonFileError when it is missing, a folder, unreadable,
    not UTF-8 text, or not valid JSON."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise JsonFileError("not found") from None
    except IsADirectoryError:
        raise JsonFileError("is a folder, not a file") from None
    except UnicodeDecodeError:
        raise JsonFileError("not a UTF-8 text file") from None
    except OSError as e:
        raise JsonFileError(f"cannot read it ({e.strerror or type(e).__name__})") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise JsonFileError(f"not valid JSON ({e.msg} at line {e.lineno})") from None
