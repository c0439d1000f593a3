"""Figures, laid out like the paper's; each saved as PNG and PDF.

- :func:`curve_figure`: a metric vs env steps, one panel per task (Figure 15, quickstart);
- :func:`embodiment_grid_figure`: variants as rows × embodiments as columns (Figure 13);
- :func:`demo_count_figure`: final metric vs number of demos, one panel per task (Figure 14);
- :func:`reward_curve_figure`: learned reward along episodes (appendix Figures 7–12), drawn from the arrays
  a measurement record keeps (``irlbench.protocols.measure``), so no model is loaded.

Bands and error bars are the tables' interval of the mean over seeds (``stats.interval``): the 95% percentile
bootstrap where a point has at least ``MIN_RUNS`` seeds, and the range [min, max] where it has fewer (the
bootstrap of so few seeds is their range, or nearly, and no 95% interval); each title says so.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from irlbench.reports.stats import MIN_RUNS, interval  # noqa: E402

COLORS = {"env_reward": "black", "graphirl": "tab:red", "xirl": "tab:blue", "tcn": "tab:green", "lifs": "tab:purple"}
BAND = f"mean over seeds; band: 95% bootstrap CI where n >= {MIN_RUNS} seeds, range [min, max] where n < {MIN_RUNS}"
BARS = BAND.replace("band:", "error bars:")


def colour_of(method: str) -> str | None:
    """A method's colour; ``graphirl (detector)`` and ``graphirl (oracle)`` share graphirl's."""
    return COLORS.get(method.split(" (")[0])


def line_of(method: str) -> str:
    """Dotted for a method's ``(oracle)``-box runs beside its detector-box ones; solid otherwise."""
    return ":" if method.endswith("(oracle)") else "-"


def in_order(tasks: Iterable[str], order: Sequence[str] = ()) -> list[str]:
    """``tasks`` (resolved specs) in the order of ``order`` (the protocol's task list, specs or their prefixes).

    The paper's figures follow its own order (Reach, Push, Peg in Box; gripper to long stick), not the alphabet;
    a task no entry of ``order`` names comes last, alphabetically.
    """
    def key(task: str) -> tuple[int, str]:
        return next((i for i, o in enumerate(order) if task == o or task.startswith(o + ":")), len(order)), task

    return sorted(set(tasks), key=key)


def _methods(curves: pd.DataFrame):
    """``curves`` grouped by method, in the figures' fixed order (the reference first, then as in ``COLORS``)."""
    rank = {m: i for i, m in enumerate(COLORS)}
    groups = dict(tuple(curves.groupby("method")))
    return [(m, groups[m]) for m in sorted(groups, key=lambda m: (rank.get(m, len(rank)), m))]


def save_figure(fig, folder: Path, stem: str) -> list[Path]:
    """Save ``fig`` as ``stem``.png and .pdf in ``folder`` and close it; the PDF carries no creation date, so an
    unchanged figure is an unchanged file (a regenerated report's diff shows only what changed)."""
    paths = [folder / f"{stem}.png", folder / f"{stem}.pdf"]
    for p in paths:
        fig.savefig(p, dpi=150, bbox_inches="tight", metadata={"CreationDate": None} if p.suffix == ".pdf" else None)
    plt.close(fig)
    return paths


def _plot_curves(ax, curves: pd.DataFrame, metric: str, reference: Mapping[str, float] | None = None) -> None:
    for method, g in _methods(curves):
        per_step = g.groupby("step")[metric]
        steps = np.array(sorted(g.step.unique()))
        mean = per_step.mean().loc[steps].to_numpy()
        band = np.array([interval(per_step.get_group(s).to_numpy()) for s in steps])
        c = colour_of(method)
        ax.plot(steps, mean, label=f"{method} (n={g.seed.nunique()})", color=c, ls=line_of(method))
        ax.fill_between(steps, band[:, 0], band[:, 1], alpha=0.2, color=c)
        if reference and method in reference:
            ax.axhline(reference[method], color=c, ls="--", lw=1)
    ax.set(xlabel="env steps", ylabel=metric, ylim=(-0.03, 1.03))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)


def curve_figure(curves: pd.DataFrame, folder: Path, profile: str, metric: str = "success",
                 reference: Mapping[str, float] | None = None, stem: str | None = None,
                 order: Sequence[str] = ()) -> list[Path]:
    """``metric`` vs env steps, one panel per task; ``reference`` values drawn as dashed lines."""
    tasks = in_order(curves.task, order)
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.5 * len(tasks), 3.4), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        _plot_curves(ax, curves[curves.task == task], metric, reference)
        ax.set_title(task, fontsize=9)
    note = "; dashed: the paper's final numbers" if reference else ""
    fig.suptitle(f"{metric} vs env steps — profile {profile}; {BAND}{note}", fontsize=10, y=1.03)
    return save_figure(fig, folder, stem or f"{metric}_vs_steps")


def embodiment_grid_figure(curves: pd.DataFrame, folder: Path, profile: str, metric: str = "score",
                           stem: str = "embodiment_grid", order: Sequence[str] = ()) -> list[Path]:
    """Figure 13's layout: one row per environment variant, one column per RL embodiment (in ``order``'s order)."""
    parts = curves.task.str.split(":", expand=True)
    curves = curves.assign(embodiment=parts[1], variant=parts[2])
    variants = sorted(curves.variant.unique(), key=lambda v: (v != "standard", v))
    embodiments = list(dict.fromkeys(t.split(":")[1] for t in in_order(curves.task, order)))
    fig, axes = plt.subplots(len(variants), len(embodiments), figsize=(3.6 * len(embodiments), 3.0 * len(variants)),
                             squeeze=False)
    for i, variant in enumerate(variants):
        for j, emb in enumerate(embodiments):
            sel = curves[(curves.variant == variant) & (curves.embodiment == emb)]
            ax = axes[i][j]
            if sel.empty:
                ax.set_axis_off()
                continue
            _plot_curves(ax, sel, metric)
            ax.set_title(f"{variant} — {emb}", fontsize=9)
    fig.suptitle(f"{metric} vs env steps per held-out embodiment — profile {profile}; {BAND}", fontsize=10, y=1.02)
    fig.tight_layout()
    return save_figure(fig, folder, stem)


def demo_count_figure(finals: pd.DataFrame, folder: Path, profile: str, metric: str = "success",
                      stem: str = "demo_count", order: Sequence[str] = ()) -> list[Path]:
    """Figure 14's layout: final ``metric`` vs number of demos, one panel per task (in ``order``'s order)."""
    tasks = in_order(finals.task, order)
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.2 * len(tasks), 3.3), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for method, g in _methods(finals[finals.task == task]):
            counts = np.array(sorted(g.n_demos.unique()))
            vals = [g[g.n_demos == n][metric].to_numpy() for n in counts]
            mean = np.array([v.mean() for v in vals])
            ci = np.array([interval(v) for v in vals])
            c = colour_of(method)
            ax.errorbar(counts, mean, yerr=[mean - ci[:, 0], ci[:, 1] - mean], marker="o", capsize=3, color=c,
                        ls=line_of(method), label=f"{method} (n={g.seed.nunique()})")
        ax.set(title=task, xlabel="number of demonstrations", ylabel=f"final {metric}", ylim=(-0.03, 1.03))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"final {metric} vs number of demos — profile {profile}; {BARS}",
                 fontsize=10, y=1.03)
    return save_figure(fig, folder, stem)


def reward_curve_figure(curves: Mapping[str, Sequence[Mapping]], folder: Path, stem: str = "reward_curves",
                        title: str = "") -> list[Path]:
    """Each method's learned reward along the same episodes, one panel per episode (appendix Figures 7–12).

    ``curves``: per method, its episodes in panel order, each ``{"label", "success", "rewards"}`` (an
    ``episodes`` or ``reward_check`` record's ``values["episodes"]``); the first method's labels title the panels.
    """
    methods = [m for m in curves if curves[m]]
    n_panels = max(len(curves[m]) for m in methods)
    fig, axes = plt.subplots(1, n_panels, figsize=(4.2 * n_panels, 3.2), squeeze=False)
    for i, ax in enumerate(axes[0]):
        for method in methods:
            if i < len(curves[method]):
                rewards = np.asarray(curves[method][i]["rewards"], dtype=float)
                ax.plot(np.arange(1, len(rewards) + 1), rewards, label=method, color=colour_of(method))
        ax.set(title=next(curves[m][i]["label"] for m in methods if i < len(curves[m])), xlabel="step",
               ylabel="learned reward")
        ax.title.set_fontsize(9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10, y=1.03)
    return save_figure(fig, folder, stem)
