"""Does our result keep the paper's claims? Orderings of methods per task, and trends over demo counts.

``a > b`` holds when a's mean final metric is above b's; it is *significant* when a one-sided
Mann–Whitney U test of a > b over seeds gives p < α (exact: counted over every split of the pooled seeds,
ties at their midranks, as success rates at 0.00 tie). ``a >= b`` holds unless b's mean is above a's;
it *differs significantly* only when the test of b > a gives p < α. ``a ~ b`` (comparable) *holds within
noise* unless a two-sided test finds them different (p < α): with few seeds that is weak evidence of
equality, and the row's p says how weak.

*Multiple comparisons.* A figure panel makes each claim on several embodiments (Fig. 13's Standard panel:
``graphirl > tcn`` on 4 agents), and one of 4 true-null tests passes p < 0.05 by luck a fifth of the time.
So the verdicts compare Holm's adjusted p (``holm``) with α, the family being one claim over the embodiments
of one task and environment (``panel``: the task name without its embodiment, as the paper draws a panel)
on which both methods were measured: the chance that any embodiment is called significant when the claim is
false on all of them stays below α. Different claims and different panels (Fig. 13's Standard and Diverse)
are not corrected against each other (each is the paper's own statement, read on its own), and the
zero-action gate below is not corrected either (it only withholds verdicts). The raw p is kept beside the
adjusted one. With 5 seeds per method over 4 embodiments the smallest adjusted p is 4/252 = 0.016 one-sided
and 8/252 = 0.032 two-sided, both under α; with 4 seeds (4 x 1/70 = 0.057) none passes, and the row says too
few seeds.

A comparison is *not testable* when its runs cannot tell the methods apart at this budget: when both means
lie below ``FLOOR`` (success or score in [0, 1]); when it has too few seeds for its test ever to reach p < α
(``smallest_p``: with 1 seed against 1, or 3 against 3, no outcome is significant; nor with 4 against 4 on a
claim over 4 embodiments once Holm's correction divides α by 4: a grid run seed by seed says so until its seeds are
in); or, where the zero-action policy's runs on the task are given (``chance``), when neither method beats
them (one-sided test, p < α). Such a row says so rather than "holds" or "differs".

A *trend* (``check_trend``) compares one method's final metric at the most and the fewest demos of a task:
``degrades`` holds when the most beat the fewest (one-sided test), ``flat`` when no two-sided test separates
them; not testable when the method beats chance at neither count. A trend over several embodiments of one
panel is one family for Holm's correction, as a claim is.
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


def too_few_seeds(m: int, n: int, two_sided: bool = False, family: int = 1) -> str:
    holm_ = f"; Holm over {family} embodiments needs p < {ALPHA / family:.4f}" if family > 1 else ""
    return (f"not testable: too few seeds (n = {m} / {n}: its test cannot go below p = "
            f"{smallest_p(m, n, two_sided):.3f}{holm_})")


def holm(p) -> np.ndarray:
    """Holm's step-down adjusted p values of one family of tests (NaN, a test not made, stays NaN and does
    not count): sorted ascending, the i-th of m is scaled by m - i + 1, made non-decreasing, capped at 1.
    A test is significant at family-wise level α when its adjusted p is below α."""
    p = np.asarray(p, dtype=float)
    out = np.full(p.shape, np.nan)
    made = np.flatnonzero(~np.isnan(p))
    if len(made):
        order = made[np.argsort(p[made], kind="stable")]
        scaled = (len(made) - np.arange(len(made))) * p[order]
        out[order] = np.minimum(1.0, np.maximum.accumulate(scaled))
    return out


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
                two_sided: bool = False, family: int = 1, family_smallest: float = 0.0) -> str | None:
    """Why the comparison cannot be told at this budget, or None. ``family``: the tests in its Holm family;
    ``family_smallest``: the smallest p any of them can reach (Holm lets none through unless family times
    that is below α)."""
    if max(xa.mean(), xb.mean()) < floor:
        return AT_FLOOR
    own = smallest_p(len(xa), len(xb), two_sided)
    if own >= ALPHA or family * min(own, family_smallest or own) >= ALPHA:
        return too_few_seeds(len(xa), len(xb), two_sided, family)
    if chance is not None and len(chance) and not (beats_chance(xa, chance) or beats_chance(xb, chance)):
        return AT_CHANCE
    return None


def panel(task: str) -> str:
    """The figure panel a task's runs are drawn in: its name without the embodiment
    (``xmagical/sweep-to-top:gripper:diverse`` -> ``xmagical/sweep-to-top:diverse``); a name without one is its
    own panel. A claim's Holm family is its rows in one panel."""
    parts = task.split(":")
    return f"{parts[0]}:{parts[2]}" if len(parts) == 3 else task


def _family_adjust(rows: list[dict], samples: list[tuple], chance: dict, floor: float, verdict_of) -> None:
    """Holm within each family (rows of one claim in one ``panel``), then each row's verdict:
    ``verdict_of(row, p)`` from its adjusted p, unless the comparison is not testable (``_untestable``)."""
    def family(r: dict) -> tuple[str, str]:
        return r["claim"], panel(r["task"])

    for fam in {family(r) for r in rows}:
        idx = [i for i, r in enumerate(rows) if family(r) == fam and not np.isnan(r["p_value"])]
        adjusted = holm([rows[i]["p_value"] for i in idx])
        reach = min(smallest_p(len(samples[i][0]), len(samples[i][1]), samples[i][2]) for i in idx) if idx else 1
        for i, q in zip(idx, adjusted, strict=True):
            xa, xb, two_sided = samples[i]
            rows[i].update(p_holm=float(q), family=len(idx))
            rows[i]["verdict"] = _untestable(xa, xb, chance.get(rows[i]["task"]), floor, two_sided, len(idx),
                                             reach) or verdict_of(rows[i], q)


def _ordering_verdict(row: dict, p: float) -> str:
    rel = row["rel"]
    if rel == ">":
        return ("holds" if p < ALPHA else "holds, not significant") if row["mean_a"] > row["mean_b"] else "differs"
    if rel == ">=":
        return ("differs" if p < ALPHA else "holds within noise") if row["mean_b"] > row["mean_a"] else "holds"
    return "differs" if p < ALPHA else "holds within noise"


def check_ordering(finals: pd.DataFrame, metric: str, ordering, floor: float = FLOOR,
                   chance: dict[str, np.ndarray] | None = None) -> pd.DataFrame:
    """``finals``: one row per run with columns task, method, ``metric``. ``ordering``: ``(a, rel, b)`` triples.
    ``chance``: per task, the zero-action policy's metric per seed (the comparison's chance level).

    Each row: the raw one-sided (two-sided for ``~``) p, Holm's adjusted p over the claim's embodiments in its
    ``panel`` (``p_holm``, ``family`` tests) and the verdict from the adjusted p. Pairs that cannot be told
    apart at this budget (module docstring) get ``AT_CHANCE``, ``AT_FLOOR`` or too few seeds; their p-values
    are still reported.
    """
    for _, rel, _ in ordering:
        if rel not in RELATIONS:
            raise ValueError(f"ordering relation must be one of {', '.join(RELATIONS)}, got {rel!r}")
    rows, samples = [], []
    for task, g in finals.groupby("task"):
        for a, rel, b in ordering:
            xa = g.loc[g.method == a, metric].dropna().to_numpy(dtype=float)  # runs that recorded the metric
            xb = g.loc[g.method == b, metric].dropna().to_numpy(dtype=float)
            row = {"task": task, "claim": f"{a} {rel} {b}", "rel": rel, "n_a": len(xa), "n_b": len(xb),
                   "mean_a": float(xa.mean()) if len(xa) else float("nan"),
                   "mean_b": float(xb.mean()) if len(xb) else float("nan"),
                   "p_value": float("nan"), "p_holm": float("nan"), "family": 0, "verdict": "not measured"}
            if len(xa) and len(xb):
                row["p_value"] = (_p_greater(xa, xb) if rel == ">" else _p_greater(xb, xa) if rel == ">="
                                  else _p_two_sided(xa, xb))
            rows.append(row)
            samples.append((xa, xb, rel == "~"))
    _family_adjust(rows, samples, chance or {}, floor, _ordering_verdict)
    return pd.DataFrame(rows).drop(columns="rel") if rows else pd.DataFrame(rows)


TRENDS = ("degrades", "flat")


def _trend_verdict(row: dict, p: float) -> str:
    if row["kind"] == "degrades":
        return ("holds" if p < ALPHA else "holds, not significant") if row["mean_a"] > row["mean_b"] \
            else "does not hold"
    return "does not hold" if p < ALPHA else "holds within noise"


def check_trend(finals: pd.DataFrame, metric: str, trends, chance: dict[str, np.ndarray] | None = None,
                floor: float = FLOOR) -> pd.DataFrame:
    """``trends``: ``(method, task prefix, "degrades" | "flat")``: the method's final metric at the most demos
    against the fewest, on every task of ``finals`` that starts with the prefix (``n_demos`` column); Holm's
    correction over the embodiments of a panel, as in ``check_ordering``."""
    rows, samples = [], []
    for method, prefix, kind in trends:
        if kind not in TRENDS:
            raise ValueError(f"trend must be one of {', '.join(TRENDS)}, got {kind!r}")
        for task, g in finals[finals.task.str.startswith(prefix) & (finals.method == method)].groupby("task"):
            counts = sorted(g.n_demos.dropna().unique())
            row = {"task": task, "claim": f"{method} {kind} with fewer demos", "kind": kind, "most": None,
                   "fewest": None, "n_a": 0, "n_b": 0, "mean_a": float("nan"), "mean_b": float("nan"),
                   "p_value": float("nan"), "p_holm": float("nan"), "family": 0,
                   "verdict": "not measured (one demo count)"}
            xa = xb = np.empty(0)
            if len(counts) >= 2:
                xa = g.loc[g.n_demos == counts[-1], metric].dropna().to_numpy(dtype=float)
                xb = g.loc[g.n_demos == counts[0], metric].dropna().to_numpy(dtype=float)
                row.update(most=int(counts[-1]), fewest=int(counts[0]), n_a=len(xa), n_b=len(xb),
                           mean_a=float(xa.mean()), mean_b=float(xb.mean()),
                           p_value=_p_greater(xa, xb) if kind == "degrades" else _p_two_sided(xa, xb))
            rows.append(row)
            samples.append((xa, xb, kind == "flat"))
    _family_adjust(rows, samples, chance or {}, floor, _trend_verdict)
    return pd.DataFrame(rows).drop(columns="kind") if rows else pd.DataFrame(rows)


def _p(p: float) -> str:
    return "-" if np.isnan(p) else f"{p:.3f}" if p >= 0.001 else f"{p:.1e}"


def _holm_cell(r) -> str:
    """The adjusted p and its family size (\"0.016 (of 4)\"), or the raw p's dash."""
    return "-" if np.isnan(r.p_holm) else f"{_p(r.p_holm)} (of {int(r.family)})"


def trend_markdown(table: pd.DataFrame, metric: str) -> list[str]:
    lines = [f"| task | the paper's claim | ours: mean {metric}, most vs fewest demos | n | p | p (Holm) | verdict |",
             "|---|---|---|---|---|---|---|"]
    for _, r in table.iterrows():
        nums = "-" if r.most is None else f"{r.mean_a:.3f} ({r.most}) vs {r.mean_b:.3f} ({r.fewest})"
        lines.append(f"| {r.task} | {r.claim} | {nums} | {r.n_a} / {r.n_b} | {_p(r.p_value)} | {_holm_cell(r)} "
                     f"| {r.verdict} |")
    return lines


def ordering_markdown(table: pd.DataFrame, metric: str) -> list[str]:
    lines = [f"| task | the paper's claim | ours: mean {metric} (a vs b) | n | p | p (Holm) | verdict |",
             "|---|---|---|---|---|---|---|"]
    for _, r in table.iterrows():
        lines.append(f"| {r.task} | {r.claim} | {r.mean_a:.3f} vs {r.mean_b:.3f} | {r.n_a} / {r.n_b} "
                     f"| {_p(r.p_value)} | {_holm_cell(r)} | {r.verdict} |")
    return lines
