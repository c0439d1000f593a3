"""Statistics for few-seed RL results: interquartile mean and (stratified) bootstrap intervals.

rliable (Agarwal et al., NeurIPS 2021) recommends the interquartile mean (IQM) and stratified-bootstrap 95%
confidence intervals over mean ± std. These are small numpy versions of those estimators, tested against
direct computations, known answers and numbers from rliable 1.2.0 in tests/reports/test_stats.py (rliable
itself is not a dependency: it brings arch, statsmodels, seaborn and formulaic with it).

Below MIN_RUNS seeds neither is what its name says, and reports must not print them as if they were: the
percentile bootstrap of 3 seeds *is* their range [min, max] (each end is drawn with probability 1/27 > 2.5%)
and their IQM *is* their mean (scipy's 25% trim cuts nothing from 3 values). So ``summarize`` gives the range
for n < 5, labelled so (``interval``), and no IQM but a note (``iqm_note``).

For an aggregate over tasks or demo counts, ``aggregate_iqm`` pools the runs of every group (stratum) and
bootstraps as rliable's ``StratifiedBootstrap`` does: each resample draws each group's runs with replacement
within that group, independently, keeping its size, and the statistic (the IQM) is taken over the pooled
resampled runs; the interval is the percentile interval. rliable applies it with as few as 3 runs per task,
since the pooled runs are many; ``aggregate_iqm`` withholds the IQM where fewer than MIN_RUNS runs are pooled,
and the interval where a group has a single run (it has no spread to resample).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np
from scipy import stats as sps

MIN_RUNS = 5
"""Fewest runs for an IQM and a bootstrap interval worth the name; below it, the range and no IQM."""
CI_LABEL = "95% bootstrap CI"
RANGE_LABEL = f"range (n < {MIN_RUNS})"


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


def interval(values: Sequence[float] | np.ndarray, seed: int = 0) -> tuple[float, float]:
    """``summarize``'s interval of the mean: the 95% percentile bootstrap where n >= MIN_RUNS, the range [min, max]
    below it (NaN for no values). Figures draw this one, so a band or error bar means what the tables' does."""
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return float("nan"), float("nan")
    return bootstrap_ci(v, np.mean, seed=seed) if v.size >= MIN_RUNS else (float(v.min()), float(v.max()))


def interval_label(n: int) -> str:
    """What ``summarize``'s interval of ``n`` seeds is: the 95% bootstrap CI, or (n < MIN_RUNS) the range."""
    return CI_LABEL if n >= MIN_RUNS else RANGE_LABEL


def iqm_note(n: int) -> str:
    """Why there is no IQM of ``n`` runs ("" where there is one)."""
    return "" if n >= MIN_RUNS else f"IQM needs >= {MIN_RUNS} runs (n = {n})"


def summarize(values: Sequence[float] | np.ndarray, seed: int = 0) -> dict[str, float | int | str]:
    """n, the mean with its interval, and the IQM with its 95% bootstrap interval, over seeds.

    ``mean_lo``/``mean_hi`` are the 95% percentile-bootstrap interval of the mean where n >= MIN_RUNS and the
    range [min, max] below it; ``interval`` says which (``interval_label``). Below MIN_RUNS ``iqm``, ``iqm_lo``
    and ``iqm_hi`` are NaN and ``iqm_note`` says why ("" otherwise).
    """
    v = np.asarray(values, dtype=float)
    n = int(v.size)
    out: dict[str, float | int | str] = {"n": n, "mean": float(v.mean()) if n else float("nan"),
                                         "interval": interval_label(n), "iqm_note": iqm_note(n)}
    out["mean_lo"], out["mean_hi"] = interval(v, seed=seed)
    if n >= MIN_RUNS:
        out["iqm"] = iqm(v)
        out["iqm_lo"], out["iqm_hi"] = bootstrap_ci(v, iqm, seed=seed)
    else:
        out["iqm"] = out["iqm_lo"] = out["iqm_hi"] = float("nan")
    return out


def aggregate_iqm(groups: Mapping[str, Sequence[float]], n_boot: int = 2000, confidence: float = 0.95,
                  seed: int = 0) -> dict:
    """The IQM over the pooled runs of several groups (tasks, demo counts), with rliable's stratified bootstrap.

    Returns ``n`` (runs per group, by name), ``runs`` (pooled), ``iqm``, ``lo`` and ``hi`` (the percentile
    interval at ``confidence``; ``stratified_bootstrap_ci``), ``interval`` (its label) and ``note``: why a number
    is withheld (NaN) — fewer than MIN_RUNS pooled runs (no IQM, no interval), or a group with one run (no
    interval) — or "".
    """
    n = {name: len(v) for name, v in groups.items()}
    runs = sum(n.values())
    out = {"n": n, "runs": runs, "iqm": float("nan"), "lo": float("nan"), "hi": float("nan"),
           "interval": f"{confidence:.0%} stratified bootstrap CI", "note": ""}
    if runs < MIN_RUNS:
        out["note"] = f"IQM needs >= {MIN_RUNS} runs (n = {runs} over {len(n)} groups)"
        return out
    out["iqm"] = iqm(np.concatenate([np.asarray(v, dtype=float) for v in groups.values()]))
    single = [name for name, k in n.items() if k == 1]
    if single:
        out["note"] = (f"no interval: {', '.join(single)} {'has' if len(single) == 1 else 'have'} a single run, "
                       "which a stratified bootstrap cannot resample")
        return out
    out["lo"], out["hi"] = stratified_bootstrap_ci([g for g in groups.values() if len(g)], iqm, n_boot=n_boot,
                                                   confidence=confidence, seed=seed)
    return out
