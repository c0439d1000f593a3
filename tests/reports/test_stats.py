import numpy as np
import pytest

from irlbench.reports.stats import bootstrap_ci, iqm, stratified_bootstrap_ci, summarize


def test_iqm_is_mean_of_middle_half():
    v = np.array([0.0, 1, 2, 3, 4, 5, 6, 100])  # the middle half is 2, 3, 4, 5
    assert iqm(v) == pytest.approx(3.5)
    assert iqm([0.2, 0.4, 0.6, 0.8]) == pytest.approx(0.5)


def test_bootstrap_interval_covers_mean_and_shrinks_with_n():
    rng = np.random.default_rng(1)
    small = rng.normal(0.5, 0.1, 5)
    large = rng.normal(0.5, 0.1, 500)
    lo, hi = bootstrap_ci(small)
    assert lo <= small.mean() <= hi
    llo, lhi = bootstrap_ci(large)
    assert lhi - llo < hi - lo
    assert bootstrap_ci([0.7, 0.7, 0.7]) == pytest.approx((0.7, 0.7))
    assert bootstrap_ci(small, seed=3) == bootstrap_ci(small, seed=3)


def test_stratified_bootstrap_keeps_group_sizes():
    # Two tasks with very different levels: a stratified resample always has 3 of each, so the
    # pooled mean stays between the two levels' extremes and never reaches a single group's value.
    lo, hi = stratified_bootstrap_ci([[0.0, 0.0, 0.1], [1.0, 0.9, 1.0]], statistic=np.mean)
    assert 0.4 < lo <= hi < 0.6


def test_summarize_fields():
    s = summarize([0.0, 0.5, 1.0, 1.0, 1.0])
    assert s["n"] == 5 and s["mean"] == pytest.approx(0.7)
    assert s["mean_lo"] <= s["mean"] <= s["mean_hi"]
