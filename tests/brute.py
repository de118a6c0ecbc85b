"""Plain transcriptions shared by the grid tests: every placement of a box on a heightmap, one at a time."""
import numpy as np


def placements(h: np.ndarray, box):
    """Yield (r, x, y, w', l', z) for every footprint of box (w, l, d) inside the W x L map h, z the highest cell under it."""
    W, L = h.shape
    for r in range(2):
        w, l = (box[0], box[1]) if r == 0 else (box[1], box[0])
        for x in range(W - w + 1):
            for y in range(L - l + 1):
                yield r, x, y, w, l, h[x:x + w, y:y + l].max()


def brute(h: np.ndarray, box, decide) -> np.ndarray:
    """bool [2, W, L]: decide(r, x, y, w', l', z) at every placement inside the bin, False outside."""
    out = np.zeros((2,) + h.shape, bool)
    for r, x, y, w, l, z in placements(h, box):
        out[r, x, y] = decide(r, x, y, w, l, z)
    return out
