"""Statistics for few-seed RL results: interquartile mean and (stratified) bootstrap intervals.

With about five seeds, rliable (Agarwal et al., NeurIPS 2021) recommends the interquartile mean
and stratified-bootstrap 95% confidence intervals over mean ± std. These are small numpy
versions of those estimators, tested against direct computations in tests/reports.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from scipy import stats as sps


def iqm(values: Sequence[float] | np.ndarray) -> float:
    """Interquartile mean: the mean of the middle 50% (scipy's 25% trimmed mean)."""
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return float("nan")
    return float(sps.trim_mean(v, 0.25))


def bootstrap_ci(values: Sequence[float] | np.ndarray, statistic: Callable[[np.ndarray], float] = np.mean,
                 n_boot: int = 2000, confidence: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of ``statistic`` over seeds (resampled with replacement)."""
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return float("nan"), float("nan")
    if v.size == 1:
        return float(v[0]), float(v[0])
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, v.size, size=(n_boot, v.size))
    boot = np.apply_along_axis(statistic, 1, v[idx])
    a = (1 - confidence) / 2
    return float(np.quantile(boot, a)), float(np.quantile(boot, 1 - a))


def stratified_bootstrap_ci(groups: Sequence[Sequence[float]], statistic: Callable[[np.ndarray], float] = iqm,
                            n_boot: int = 2000, confidence: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """Bootstrap that resamples seeds *within* each group (task) and pools them, as rliable does."""
    arrays = [np.asarray(g, dtype=float) for g in groups if len(g)]
    if not arrays:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    boot = np.empty(n_boot)
    for b in range(n_boot):
        boot[b] = statistic(np.concatenate([g[rng.integers(0, g.size, g.size)] for g in arrays]))
    a = (1 - confidence) / 2
    return float(np.quantile(boot, a)), float(np.quantile(boot, 1 - a))


def summarize(values: Sequence[float] | np.ndarray, seed: int = 0) -> dict[str, float]:
    """mean, IQM, and 95% bootstrap intervals of both, over seeds."""
    v = np.asarray(values, dtype=float)
    lo, hi = bootstrap_ci(v, np.mean, seed=seed)
    ilo, ihi = bootstrap_ci(v, iqm, seed=seed)
    return {"n": int(v.size), "mean": float(v.mean()) if v.size else float("nan"), "mean_lo": lo, "mean_hi": hi,
            "iqm": iqm(v), "iqm_lo": ilo, "iqm_hi": ihi}
