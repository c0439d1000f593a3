"""Does our result keep the paper's claims? Orderings of methods per task, and trends over demo counts.

``a > b`` holds when a's mean final metric is above b's; it is *significant* when a one-sided
Mann–Whitney U test of a > b over seeds gives p < α (exact: counted over every split of the pooled seeds,
ties at their midranks, as success rates at 0.00 tie). ``a >= b`` holds unless b's mean is above a's;
it *differs significantly* only when the test of b > a gives p < α. ``a ~ b`` (comparable) *holds within
noise* unless a two-sided test finds them different (p < α): with few seeds that is weak evidence of
equality, and the row's p says how weak. With 5 seeds per method the smallest attainable one-sided p is
1/252, so α = 0.05 needs a clear separation of the seeds.

A comparison is *not testable* when its runs cannot tell the methods apart at this budget: when both means
lie below ``FLOOR`` (success or score in [0, 1]); when it has too few seeds for its test ever to reach p < α
(``smallest_p``: with 1 seed against 1, or 3 against 3, no outcome is significant: a grid run seed by seed
says so until its seeds are in); or, where the zero-action policy's runs on the task are given (``chance``),
when neither method beats them (one-sided test, p < α). Such a row says so rather than "holds" or "differs".

A *trend* (``check_trend``) compares one method's final metric at the most and the fewest demos of a task:
``degrades`` holds when the most beat the fewest (one-sided test), ``flat`` when no two-sided test separates
them; not testable when the method beats chance at neither count.
"""

from __future__ import annotations

import math
from itertools import combinations

import numpy as np
import pandas as pd
from scipy.stats import mannwhitneyu, rankdata

ALPHA = 0.05
FLOOR = 0.05
AT_FLOOR = f"both at the floor (< {FLOOR:g}): not testable"
AT_CHANCE = "not testable: neither beats the zero-action policy at this budget"
RELATIONS = (">", ">=", "~")


def smallest_p(m: int, n: int, two_sided: bool = False) -> float:
    """The smallest p a Mann–Whitney U test of ``m`` seeds against ``n`` can give (complete separation, no
    ties): 1 / C(m + n, m) one-sided, twice that two-sided."""
    return min(1.0, (2 if two_sided else 1) / math.comb(m + n, m)) if m and n else 1.0


def too_few_seeds(m: int, n: int, two_sided: bool = False) -> str:
    return (f"not testable: too few seeds (n = {m} / {n}: its test cannot go below p = "
            f"{smallest_p(m, n, two_sided):.3f})")


EXACT_SPLITS = 200_000
"""Up to this many ways of splitting the pooled seeds, the rank test's p is exact (every split counted); past
it (more than 10 seeds against 10) the seeds are many enough for the normal approximation."""


def _mann_whitney_p(x: np.ndarray, y: np.ndarray, alternative: str) -> float:
    """Mann–Whitney U's p over every split of the pooled seeds into groups of len(x) and len(y), ties at
    their midranks: the fraction of splits whose rank sum for the first group is as extreme as x's.

    Success rates tie often (seeds at 0.00): there SciPy's own test falls back to the normal approximation,
    which with 2 seeds against 2 gives p = 0.11 for a split no test of 4 seeds can make below 1/6, and for
    identical constants (zero variance) no p at all. The permutation distribution of the rank sum is exact
    with or without ties (without, it is SciPy's exact test), so p never goes below ``smallest_p``.
    """
    m, n = len(x), len(y)
    if math.comb(m + n, m) > EXACT_SPLITS:
        return float(mannwhitneyu(x, y, alternative=alternative).pvalue)
    ranks = rankdata(np.concatenate([x, y]))
    sums = ranks[np.array(list(combinations(range(m + n), m)))].sum(axis=1)
    observed, tol = ranks[:m].sum(), 1e-9 * (m + n) ** 2
    greater, less = np.mean(sums >= observed - tol), np.mean(sums <= observed + tol)
    return float({"greater": greater, "less": less}.get(alternative, min(1.0, 2 * min(greater, less))))


def _p_greater(x: np.ndarray, y: np.ndarray) -> float:
    """One-sided p of "x is stochastically greater than y" (1.0 when every seed of both has one value)."""
    if len(x) == 0 or len(y) == 0:
        return float("nan")
    return _mann_whitney_p(x, y, "greater")


def _p_two_sided(x: np.ndarray, y: np.ndarray) -> float:
    if len(x) == 0 or len(y) == 0:
        return float("nan")
    return _mann_whitney_p(x, y, "two-sided")


def beats_chance(x: np.ndarray, chance: np.ndarray | None) -> bool:
    """Whether runs ``x`` are above the zero-action runs ``chance`` (one-sided test, p < α)."""
    if chance is None or not len(chance) or not len(x):
        return False
    return bool(x.mean() > chance.mean() and _p_greater(x, chance) < ALPHA)


def _untestable(xa: np.ndarray, xb: np.ndarray, chance: np.ndarray | None, floor: float,
                two_sided: bool = False) -> str | None:
    if max(xa.mean(), xb.mean()) < floor:
        return AT_FLOOR
    if smallest_p(len(xa), len(xb), two_sided) >= ALPHA:
        return too_few_seeds(len(xa), len(xb), two_sided)
    if chance is not None and len(chance) and not (beats_chance(xa, chance) or beats_chance(xb, chance)):
        return AT_CHANCE
    return None


def check_ordering(finals: pd.DataFrame, metric: str, ordering, floor: float = FLOOR,
                   chance: dict[str, np.ndarray] | None = None) -> pd.DataFrame:
    """``finals``: one row per run with columns task, method, ``metric``. ``ordering``: ``(a, rel, b)`` triples.
    ``chance``: per task, the zero-action policy's metric per seed (the comparison's chance level).

    Pairs that cannot be told apart at this budget (module docstring) get ``AT_CHANCE`` or ``AT_FLOOR``;
    their p-value is still reported.
    """
    rows = []
    chance = chance or {}
    for task, g in finals.groupby("task"):
        for a, rel, b in ordering:
            if rel not in RELATIONS:
                raise ValueError(f"ordering relation must be one of {', '.join(RELATIONS)}, got {rel!r}")
            xa = g.loc[g.method == a, metric].dropna().to_numpy(dtype=float)  # runs that recorded the metric
            xb = g.loc[g.method == b, metric].dropna().to_numpy(dtype=float)
            row = {"task": task, "claim": f"{a} {rel} {b}", "n_a": len(xa), "n_b": len(xb),
                   "mean_a": float(xa.mean()) if len(xa) else float("nan"),
                   "mean_b": float(xb.mean()) if len(xb) else float("nan")}
            if not len(xa) or not len(xb):
                row.update(p_value=float("nan"), verdict="not measured")
            elif rel == ">":
                p = _p_greater(xa, xb)
                holds = row["mean_a"] > row["mean_b"]
                row.update(p_value=p, verdict=("holds" if p < ALPHA else "holds, not significant") if holds
                           else "differs")
            elif rel == ">=":
                p = _p_greater(xb, xa)
                differs = row["mean_b"] > row["mean_a"]
                row.update(p_value=p, verdict=("differs" if p < ALPHA else "holds within noise") if differs
                           else "holds")
            else:
                p = _p_two_sided(xa, xb)
                row.update(p_value=p, verdict="differs" if p < ALPHA else "holds within noise")
            if len(xa) and len(xb):
                row["verdict"] = _untestable(xa, xb, chance.get(task), floor, rel == "~") or row["verdict"]
            rows.append(row)
    return pd.DataFrame(rows)


TRENDS = ("degrades", "flat")


def check_trend(finals: pd.DataFrame, metric: str, trends, chance: dict[str, np.ndarray] | None = None,
                floor: float = FLOOR) -> pd.DataFrame:
    """``trends``: ``(method, task prefix, "degrades" | "flat")``: the method's final metric at the most demos
    against the fewest, on every task of ``finals`` that starts with the prefix (``n_demos`` column)."""
    rows = []
    chance = chance or {}
    for method, prefix, kind in trends:
        if kind not in TRENDS:
            raise ValueError(f"trend must be one of {', '.join(TRENDS)}, got {kind!r}")
        for task, g in finals[finals.task.str.startswith(prefix) & (finals.method == method)].groupby("task"):
            counts = sorted(g.n_demos.dropna().unique())
            row = {"task": task, "claim": f"{method} {kind} with fewer demos", "most": None, "fewest": None,
                   "n_a": 0, "n_b": 0, "mean_a": float("nan"), "mean_b": float("nan"), "p_value": float("nan")}
            if len(counts) < 2:
                rows.append({**row, "verdict": "not measured (one demo count)"})
                continue
            xa = g.loc[g.n_demos == counts[-1], metric].dropna().to_numpy(dtype=float)
            xb = g.loc[g.n_demos == counts[0], metric].dropna().to_numpy(dtype=float)
            row.update(most=int(counts[-1]), fewest=int(counts[0]), n_a=len(xa), n_b=len(xb),
                       mean_a=float(xa.mean()), mean_b=float(xb.mean()))
            if kind == "degrades":
                p = _p_greater(xa, xb)
                verdict = ("holds" if p < ALPHA else "holds, not significant") if xa.mean() > xb.mean() \
                    else "does not hold"
            else:
                p = _p_two_sided(xa, xb)
                verdict = "does not hold" if p < ALPHA else "holds within noise"
            row.update(p_value=p, verdict=_untestable(xa, xb, chance.get(task), floor, kind == "flat") or verdict)
            rows.append(row)
    return pd.DataFrame(rows)


def trend_markdown(table: pd.DataFrame, metric: str) -> list[str]:
    lines = [f"| task | the paper's claim | ours: mean {metric}, most vs fewest demos | n | p | verdict |",
             "|---|---|---|---|---|---|"]
    for _, r in table.iterrows():
        p = "-" if np.isnan(r.p_value) else f"{r.p_value:.3f}"
        nums = "-" if r.most is None else f"{r.mean_a:.3f} ({r.most}) vs {r.mean_b:.3f} ({r.fewest})"
        lines.append(f"| {r.task} | {r.claim} | {nums} | {r.n_a} / {r.n_b} | {p} | {r.verdict} |")
    return lines


def ordering_markdown(table: pd.DataFrame, metric: str) -> list[str]:
    lines = [f"| task | the paper's claim | ours: mean {metric} (a vs b) | n | p | verdict |",
             "|---|---|---|---|---|---|"]
    for _, r in table.iterrows():
        p = "-" if np.isnan(r.p_value) else f"{r.p_value:.3f}"
        lines.append(f"| {r.task} | {r.claim} | {r.mean_a:.3f} vs {r.mean_b:.3f} | {r.n_a} / {r.n_b} | {p} "
                     f"| {r.verdict} |")
    return lines
