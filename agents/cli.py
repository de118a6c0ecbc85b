"""Argument checks shared by the command lines: argparse types that reject bad input before any work.

Each raises ``argparse.ArgumentTypeError`` with the problem and the fix, which argparse prints as one line
(``error: argument --out: ...``) before exiting with status 2.
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path

SEED_MAX = 2 ** 63 - 1


def output_path(value: str) -> Path:
    """A file the command will write: not a directory, in a folder that exists and is writable."""
    p = Path(value)
    if p.is_dir():
        raise argparse.ArgumentTypeError(f"{value} is a directory; give a file name inside it")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise argparse.ArgumentTypeError(f"folder {parent} does not exist; create it first")
    if not os.access(parent, os.W_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise argparse.ArgumentTypeError(f"{value} is not writable; choose another path")
    return p


def seed(value: str) -> int:
    """A random seed: an integer in [0, 2**63 - 1]."""
    try:
        v = int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"seed {value!r} is not an integer; give one in [0, {SEED_MAX}]") from None
    if not 0 <= v <= SEED_MAX:
        raise argparse.ArgumentTypeError(f"seed {v} is out of range; give one in [0, {SEED_MAX}]")
    return v


def positive_int(value: str) -> int:
    """An integer >= 1."""
    try:
        v = int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{value!r} is not an integer; give one >= 1") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"{v} must be >= 1")
    return v


def on_off(value: str) -> bool:
    """``on`` or ``off`` as a bool."""
    if value not in ("on", "off"):
        raise argparse.ArgumentTypeError(f"{value!r}: choose on or off")
    return value == "on"


class Parser(argparse.ArgumentParser):
    """argparse that reports a bad argument in one line (``prog: error: ...``) without the usage block."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")
