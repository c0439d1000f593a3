"""Does our result keep the paper's ordering of methods? One row per (task, pair), with a rank test.

``a > b`` holds when a's mean final metric is above b's; it is *significant* when a one-sided
Mann–Whitney U test of a > b over seeds gives p < α. ``a >= b`` holds unless b's mean is above a's;
it *differs significantly* only when the test of b > a gives p < α. With 5 seeds per method the
smallest attainable p is 1/252, so α = 0.05 needs a clear separation of the seeds.

A pair whose two means both lie below ``FLOOR`` (success or score in [0, 1]) is *at the floor*: the
budget has not taken either method off zero, so the row tests nothing and says so rather than
"holds" or "differs".
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.stats import mannwhitneyu

ALPHA = 0.05
FLOOR = 0.05
AT_FLOOR = f"both at the floor (< {FLOOR:g}): not testable"


def _p_greater(x: np.ndarray, y: np.ndarray) -> float:
    """One-sided p of "x is stochastically greater than y" (1.0 when the samples are identical constants)."""
    if len(x) == 0 or len(y) == 0:
        return float("nan")
    if np.all(x == x[0]) and np.all(y == y[0]) and x[0] == y[0]:
        return 1.0
    return float(mannwhitneyu(x, y, alternative="greater").pvalue)


def check_ordering(finals: pd.DataFrame, metric: str, ordering, floor: float = FLOOR) -> pd.DataFrame:
    """``finals``: one row per run with columns task, method, ``metric``. ``ordering``: ``(a, rel, b)`` triples.

    Pairs with both means below ``floor`` get the verdict ``AT_FLOOR`` (their p-value is still reported).
    """
    rows = []
    for task, g in finals.groupby("task"):
        for a, rel, b in ordering:
            if rel not in (">", ">="):
                raise ValueError(f"ordering relation must be '>' or '>=', got {rel!r}")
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
            else:
                p = _p_greater(xb, xa)
                differs = row["mean_b"] > row["mean_a"]
                row.update(p_value=p, verdict=("differs" if p < ALPHA else "holds within noise") if differs
                           else "holds")
            if len(xa) and len(xb) and max(row["mean_a"], row["mean_b"]) < floor:
                row["verdict"] = f"both at the floor (< {floor:g}): not testable"
            rows.append(row)
    return pd.DataFrame(rows)


def ordering_markdown(table: pd.DataFrame, metric: str) -> list[str]:
    lines = [f"| task | the paper's claim | ours: mean {metric} (a vs b) | n | one-sided p | verdict |",
             "|---|---|---|---|---|---|"]
    for _, r in table.iterrows():
        p = "-" if np.isnan(r.p_value) else f"{r.p_value:.3f}"
        lines.append(f"| {r.task} | {r.claim} | {r.mean_a:.3f} vs {r.mean_b:.3f} | {r.n_a} / {r.n_b} | {p} "
                     f"| {r.verdict} |")
    return lines
