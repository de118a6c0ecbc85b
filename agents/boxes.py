"""Box sets: the paper's Env-1 / Env-2 side distributions and physical SKU catalogues (env2r).

A box set is a JSON file (schema ``boxtwin.boxset/1``) with a ``bin`` block and either
``sides`` (each side drawn independently and uniformly from its list, in cells) or
``boxes`` (a catalogue of SKUs with ``size_mm`` and ``mass_g``, drawn uniformly).
The grid sees a catalogue box's sides rounded up to whole cells.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import torch

from agents.jsonfile import JsonFileError, read_json

BOXES_DIR = Path(__file__).resolve().parent.parent / "assets" / "boxes"
SCHEMA = "boxtwin.boxset/1"


class BoxSetError(ValueError):
    """A box set that cannot be used; the message names the problem and the fix."""


@dataclass(frozen=True)
class Sku:
    """One physical box type.

    size_mm: outer size (w, l, d) in [mm]; mass_g: mass in [g]; cells: sides rounded up to grid cells.
    """

    sku: str
    size_mm: tuple[float, float, float]
    mass_g: float
    cells: tuple[int, int, int]


@dataclass(frozen=True)
class BoxSet:
    """A bin and the distribution of boxes arriving at it.

    bin_size: (W, L, H) in cells; cell_mm: cell pitch in [mm].
    sides: per-axis choices in cells (side-distribution sets), or None.
    skus: catalogue entries (catalogue sets), or None.
    """

    name: str
    bin_size: tuple[int, int, int]
    cell_mm: float
    sides: tuple[tuple[int, ...], tuple[int, ...], tuple[int, ...]] | None = None
    skus: tuple[Sku, ...] | None = None
    friction: float | None = None
    path: str | None = None

    @property
    def volume(self) -> int:
        W, L, H = self.bin_size
        return W * L * H

    def sample(self, n: int, generator: torch.Generator, device: torch.device | str = "cpu"):
        """Draw ``n`` boxes. Returns (cells int64 [n, 3], sku index int64 [n], -1 for side sets)."""
        if self.skus is not None:
            table = torch.tensor([s.cells for s in self.skus], dtype=torch.long)
            idx = torch.randint(len(self.skus), (n,), generator=generator)
            return table[idx].to(device), idx.to(device)
        cols = []
        for choices in self.sides:
            c = torch.tensor(choices, dtype=torch.long)
            cols.append(c[torch.randint(len(c), (n,), generator=generator)])
        return torch.stack(cols, -1).to(device), torch.full((n,), -1, dtype=torch.long, device=device)

    def max_cells(self) -> tuple[int, int, int]:
        if self.skus is not None:
            return tuple(max(s.cells[i] for s in self.skus) for i in range(3))
        return tuple(max(c) for c in self.sides)

    def min_volume(self) -> int:
        """The smallest box volume the set can draw [cells^3]."""
        if self.skus is not None:
            return min(s.cells[0] * s.cells[1] * s.cells[2] for s in self.skus)
        return min(self.sides[0]) * min(self.sides[1]) * min(self.sides[2])


BUILTIN = ("env1", "env2", "env2r", "zhao-rs")


def _err(src: str, what: str) -> BoxSetError:
    return BoxSetError(f"box set {src}: {what}")


def _int_list(src, key, v):
    if not isinstance(v, list) or not v or not all(isinstance(x, int) and not isinstance(x, bool) and x > 0 for x in v):
        raise _err(src, f"'sides.{key}' must be a non-empty list of positive integers (cells), got {v!r}")
    return tuple(v)


def parse_box_set(data: dict, src: str = "<dict>", path: str | None = None) -> BoxSet:
    """Validate a decoded box-set JSON object; raises BoxSetError naming the bad entry."""
    if not isinstance(data, dict):
        raise _err(src, "top level must be a JSON object")
    if data.get("schema", SCHEMA) != SCHEMA:
        raise _err(src, f"unknown schema {data.get('schema')!r}, expected {SCHEMA!r}")
    b = data.get("bin")
    if not isinstance(b, dict):
        raise _err(src, "missing 'bin' object with W, L, H (cells) and cell_mm")
    try:
        W, L, H = (int(b[k]) for k in ("W", "L", "H"))
        cell_mm = float(b.get("cell_mm", 10))
    except (KeyError, TypeError, ValueError):
        raise _err(src, "'bin' needs integer W, L, H (cells) and a numeric cell_mm") from None
    if min(W, L, H) <= 0 or cell_mm <= 0:
        raise _err(src, f"bin sizes must be positive, got W={W} L={L} H={H} cell_mm={cell_mm}")
    name = str(data.get("name", Path(src).stem))
    has_sides, has_boxes = "sides" in data, "boxes" in data
    if has_sides == has_boxes:
        raise _err(src, "give exactly one of 'sides' (per-axis choices in cells) or 'boxes' (SKU catalogue)")
    friction = (data.get("material") or {}).get("friction_cardboard_cardboard")
    if has_sides:
        s = data["sides"]
        if not isinstance(s, dict):
            raise _err(src, "'sides' must be an object with lists w, l, d")
        sides = tuple(_int_list(src, k, s.get(k)) for k in ("w", "l", "d"))
        for k, choices in zip("wld", sides):
            lim = H if k == "d" else min(W, L)
            if max(choices) > lim:
                raise _err(src, f"'sides.{k}' value {max(choices)} is larger than the bin ({W}x{L}x{H} cells)")
        return BoxSet(name, (W, L, H), cell_mm, sides=sides, friction=friction, path=path)
    boxes = data["boxes"]
    if not isinstance(boxes, list) or not boxes:
        raise _err(src, "'boxes' must be a non-empty list of {sku, size_mm, mass_g}")
    skus = []
    for i, e in enumerate(boxes):
        label = f"boxes[{i}]" + (f" ({e.get('sku')})" if isinstance(e, dict) and "sku" in e else "")
        if not isinstance(e, dict):
            raise _err(src, f"{label} must be an object")
        size = e.get("size_mm")
        if not (isinstance(size, list) and len(size) == 3 and all(isinstance(x, (int, float)) and not isinstance(x, bool) and x > 0 for x in size)):
            raise _err(src, f"{label}: 'size_mm' must be three positive numbers [w, l, d] in mm, got {size!r}")
        mass = e.get("mass_g")
        if not (isinstance(mass, (int, float)) and not isinstance(mass, bool) and mass > 0):
            raise _err(src, f"{label}: 'mass_g' must be a positive number in g, got {mass!r}")
        cells = tuple(int(math.ceil(x / cell_mm - 1e-9)) for x in size)
        fits = (cells[0] <= W and cells[1] <= L) or (cells[1] <= W and cells[0] <= L)
        if not fits or cells[2] > H:
            raise _err(src, f"{label}: size {size} mm = {tuple(cells)} cells is larger than the bin ({W}x{L}x{H} cells); shrink the box or enlarge 'bin'")
        skus.append(Sku(str(e.get("sku", f"sku{i}")), tuple(float(x) for x in size), float(mass), cells))
    return BoxSet(name, (W, L, H), cell_mm, skus=tuple(skus), friction=friction, path=path)


def load_box_set(name_or_path: str | Path) -> BoxSet:
    """Load a built-in box set (env1, env2, env2r) or a catalogue file of the same schema."""
    s = str(name_or_path)
    if s in BUILTIN:
        p = BOXES_DIR / f"{s}.json"
    else:
        p = Path(s)
        if not p.suffix and not p.exists():
            raise BoxSetError(f"unknown box set {s!r}: choose one of {', '.join(BUILTIN)} or give a path to a .json catalogue")
        if not p.is_file():
            raise BoxSetError(f"box set file {s!r} not found: choose one of {', '.join(BUILTIN)} or give an existing .json path")
    try:
        data = read_json(p)
    except JsonFileError as e:
        raise BoxSetError(f"box set {p}: {e}; fix the file or choose one of {', '.join(BUILTIN)}") from None
    return parse_box_set(data, str(p), str(p))
