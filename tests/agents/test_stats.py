"""agents.stats: mean/sem, IQM, and the two-level bootstrap across seeds."""
import numpy as np
import pytest

from agents import stats


def test_mean_sem_matches_the_textbook_formula():
    m, s = stats.mean_sem([1.0, 2.0, 3.0, 4.0])
    assert m == 2.5 and s == pytest.approx(np.std([1, 2, 3, 4], ddof=1) / 2)
    assert stats.mean_sem([0.7]) == (0.7, 0.0)
    with pytest.raises(ValueError):
        stats.mean_sem([])


def test_iqm_drops_the_outer_quartiles():
    assert stats.iqm([0, 1, 2, 3, 4, 5, 6, 7]) == pytest.approx(3.5)  # mean of 2..5
    assert stats.iqm([0.0, 10.0, 10.0, 1000.0]) == pytest.approx(10.0)


def test_interval_covers_the_truth_and_widens_with_seed_spread():
    rng = np.random.default_rng(1)
    tight = [rng.normal(0.5, 0.05, 500) for _ in range(3)]
    spread = [rng.normal(mu, 0.05, 500) for mu in (0.40, 0.50, 0.60)]
    it, isp = stats.seed_interval(tight), stats.seed_interval(spread)
    assert it.low < 0.5 < it.high and it.high - it.low < 0.02
    # seed-to-seed differences dominate: the interval must hold most of the spread of the seed means
    assert isp.high - isp.low > 0.1 and isp.low < 0.45 and isp.high > 0.55
    assert isp.seeds == 3 and isp.episodes == 500
    assert stats.seed_interval(spread, seed=3).value == pytest.approx(np.mean(np.concatenate(spread)))


def test_difference_interval_sign():
    rng = np.random.default_rng(2)
    a = [rng.normal(0.60, 0.05, 300) for _ in range(3)]
    b = [rng.normal(0.55, 0.05, 300) for _ in range(3)]
    d = stats.difference_interval(a, b)
    assert d.low > 0.03 and d.high < 0.07 and d.value == pytest.approx(0.05, abs=0.01)
    same = stats.difference_interval(a, a)
    assert same.low < 0 < same.high


def test_bad_input_names_the_fix():
    with pytest.raises(ValueError, match="mean, iqm"):
        stats.seed_interval([[1.0]], statistic="median")
    with pytest.raises(ValueError, match="equally long"):
        stats.seed_interval([[1.0, 2.0], [1.0]])


def test_ratio_interval_pairs_the_episodes():
    den = np.array([40.0, 50.0, 60.0, 30.0])
    r = stats.ratio_interval(0.9 * den, den)  # every episode at 90 %: no spread to resample
    assert r.value == pytest.approx(0.9) and r.low == pytest.approx(0.9) and r.high == pytest.approx(0.9)
    num = np.array([40.0, 20.0, 60.0, 30.0])
    r = stats.ratio_interval(num, den)
    assert r.value == pytest.approx(150 / 180) and r.low < r.value < r.high <= 1.0 and r.episodes == 4
    with pytest.raises(ValueError, match="paired"):
        stats.ratio_interval([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match="> 0"):
        stats.ratio_interval([1.0], [0.0])


def test_paired_difference_removes_the_shared_seed_spread():
    rng = np.random.default_rng(3)
    base = rng.normal(0.5, 0.1, (3, 1)) + rng.normal(0.0, 0.05, (3, 200))  # seeds 0.1 apart, shared by a and b
    a, b = base + 0.01 + rng.normal(0.0, 0.01, (3, 200)), base
    paired, apart = stats.paired_difference_interval(a, b), stats.difference_interval(a, b)
    assert paired.value == pytest.approx(apart.value) == pytest.approx(0.01, abs=0.003)
    assert paired.low > 0 and apart.low < 0  # only the pairing shows a beats b
    assert paired.as_dict() == stats.seed_interval(a - b).as_dict()
    with pytest.raises(ValueError, match="same seeds and episodes"):
        stats.paired_difference_interval(a, b[:2])
