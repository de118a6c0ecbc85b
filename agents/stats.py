"""Statistics shared by the evaluators: mean and standard error over episodes, and the interval across training
seeds that learned results are reported with.

Across seeds the field reports a point estimate (mean or IQM) with a 95 % bootstrap confidence interval
(Agarwal et al. 2021, "Deep RL at the edge of the statistical precipice"). With a handful of seeds and many
evaluation episodes per seed, both levels vary: `seed_interval` resamples seeds, then episodes within each
resampled seed (a two-level, stratified bootstrap), so the interval holds the seed-to-seed spread and the
episode noise. Percentile intervals, 10,000 resamples, a seeded generator.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

STATISTICS = ("mean", "iqm")


def mean_sem(values) -> tuple[float, float]:
    """(mean, standard error of the mean); the error is 0 for fewer than two values."""
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        raise ValueError("mean_sem needs at least one value")
    m = float(v.mean())
    return m, (float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else 0.0)


def iqm(values, axis=-1) -> np.ndarray:
    """Interquartile mean: the mean of the middle 50 % (25 % trimmed from each end; Agarwal et al. 2021)."""
    from scipy.stats import trim_mean

    return trim_mean(np.asarray(values, dtype=float), 0.25, axis=axis)


@dataclass(frozen=True)
class Interval:
    """A point estimate with its 95 % (by default) bootstrap interval; `seeds` and `episodes` say what it rests on."""

    statistic: str
    value: float
    low: float
    high: float
    seeds: int
    episodes: int

    def as_dict(self) -> dict:
        return {"statistic": self.statistic, "value": self.value, "ci95": [self.low, self.high],
                "seeds": self.seeds, "episodes_per_seed": self.episodes}

    def fmt(self, scale: float = 100.0, digits: int = 2) -> str:
        return fmt_interval(self.as_dict(), scale, digits)


def fmt_interval(d: dict, scale: float = 100.0, digits: int = 2, unit: str = "") -> str:
    """An interval as stored (``Interval.as_dict``): "value<unit> [low, high]", scaled (default: to %)."""
    v, (lo, hi) = d["value"] * scale, d["ci95"]
    return f"{v:.{digits}f}{unit} [{lo * scale:.{digits}f}, {hi * scale:.{digits}f}]"


def _stat(x: np.ndarray, statistic: str) -> np.ndarray:
    """x [..., seeds, episodes] -> the statistic over all of a resample's values [...]."""
    flat = x.reshape(*x.shape[:-2], -1)
    return flat.mean(-1) if statistic == "mean" else iqm(flat, -1)


def _boot(per_seed, statistic: str, n_boot: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(scores [seeds, episodes], the statistic of n_boot two-level resamples)."""
    if statistic not in STATISTICS:
        raise ValueError(f"statistic {statistic!r}: use one of {', '.join(STATISTICS)}")
    rows = [np.asarray(s, dtype=float).reshape(-1) for s in per_seed]
    if not rows or len({r.size for r in rows}) != 1 or rows[0].size < 1:
        raise ValueError("the bootstrap needs one equally long, non-empty list of episode scores per seed")
    x = np.stack(rows)
    n_s, n_e = x.shape
    rng = np.random.default_rng(seed)
    out = np.empty(n_boot)
    chunk = max(1, 2_000_000 // (n_s * n_e))  # bounds the index arrays to ~16 MB
    for lo in range(0, n_boot, chunk):
        k = min(chunk, n_boot - lo)
        s_idx = rng.integers(0, n_s, size=(k, n_s))
        e_idx = rng.integers(0, n_e, size=(k, n_s, n_e))
        out[lo:lo + k] = _stat(x[s_idx[..., None], e_idx], statistic)
    return x, out


def _interval(statistic, value, boots, confidence, x) -> Interval:
    a = (1.0 - confidence) / 2
    low, high = np.quantile(boots, [a, 1 - a])
    return Interval(statistic, float(value), float(low), float(high), x.shape[0], x.shape[1])


def seed_interval(per_seed, statistic: str = "mean", confidence: float = 0.95, n_boot: int = 10_000,
                  seed: int = 0) -> Interval:
    """Point estimate and bootstrap interval across training seeds.

    per_seed: one sequence of per-episode scores per training seed, all of the same length (the same evaluation
    episodes). Resamples seeds with replacement, then episodes within each chosen seed.
    """
    x, boots = _boot(per_seed, statistic, n_boot, seed)
    return _interval(statistic, _stat(x[None], statistic)[0], boots, confidence, x)


def difference_interval(a_per_seed, b_per_seed, statistic: str = "mean", confidence: float = 0.95,
                        n_boot: int = 10_000, seed: int = 0) -> Interval:
    """statistic(a) - statistic(b) with its interval, a and b independent sets of seeds, each resampled as in
    `seed_interval`. "a is not below b" holds at this confidence when the interval's low end is >= 0
    (or >= -margin for a stated margin)."""
    xa, ba = _boot(a_per_seed, statistic, n_boot, seed)
    xb, bb = _boot(b_per_seed, statistic, n_boot, seed + 1)
    value = _stat(xa[None], statistic)[0] - _stat(xb[None], statistic)[0]
    return _interval(statistic, value, ba - bb, confidence, xa)


def paired_difference_interval(a_per_seed, b_per_seed, statistic: str = "mean", confidence: float = 0.95,
                               n_boot: int = 10_000, seed: int = 0) -> Interval:
    """The per-episode differences a - b (the same seeds and episodes under two conditions), resampled together as
    in `seed_interval`: narrower than `difference_interval` when the conditions share the seed-to-seed spread."""
    if len(a_per_seed) != len(b_per_seed) or any(np.size(x) != np.size(y) for x, y in zip(a_per_seed, b_per_seed)):
        raise ValueError("paired_difference_interval needs the same seeds and episodes on both sides")
    return seed_interval([np.subtract(x, y) for x, y in zip(a_per_seed, b_per_seed)], statistic, confidence, n_boot, seed)


def ratio_interval(num, den, confidence: float = 0.95, n_boot: int = 10_000, seed: int = 0) -> Interval:
    """mean(num) / mean(den) for paired scores (the same episodes under two conditions, e.g. executed SU with high
    and with default depth noise) with a percentile interval from resampling the episode pairs."""
    a, b = np.asarray(num, dtype=float).reshape(-1), np.asarray(den, dtype=float).reshape(-1)
    if a.size < 1 or a.size != b.size:
        raise ValueError(f"ratio_interval needs paired, non-empty scores; got {a.size} and {b.size}")
    if b.mean() <= 0:
        raise ValueError("ratio_interval: the denominator's mean must be > 0")
    idx = np.random.default_rng(seed).integers(0, a.size, size=(n_boot, a.size))
    sb = b[idx].mean(1)
    boots = np.divide(a[idx].mean(1), sb, out=np.full(n_boot, np.nan), where=sb > 0)
    lo, hi = np.nanquantile(boots, [(1 - confidence) / 2, (1 + confidence) / 2])
    return Interval("ratio of means", float(a.mean() / b.mean()), float(lo), float(hi), 1, a.size)
