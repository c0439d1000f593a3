"""A protocol's report: results as parquet, figures as PNG and PDF, and a markdown summary.

Every number says which profile and how many seeds produced it; the protocol's deviations from
the paper are listed in the report.
"""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from methods.registry import load_model  # noqa: E402
from protocols.protocol import Protocol  # noqa: E402
from protocols.runner import iter_results, results_folder  # noqa: E402
from reports.results import curves_frame, finals_frame  # noqa: E402
from reports.reward_curves import example_episodes, kendall_tau_on_demos  # noqa: E402
from reports.stats import bootstrap_ci, summarize  # noqa: E402

COLORS = {"env_reward": "black", "graphirl": "tab:red", "xirl": "tab:blue", "tcn": "tab:green", "lifs": "tab:purple"}


def _save(fig, folder: Path, stem: str) -> list[Path]:
    paths = [folder / f"{stem}.png", folder / f"{stem}.pdf"]
    for p in paths:
        fig.savefig(p, dpi=150, bbox_inches="tight")
    plt.close(fig)
    return paths


def success_curve_figure(curves: pd.DataFrame, folder: Path, profile: str, metric: str = "success") -> list[Path]:
    """Success vs env steps per task: mean over seeds with a 95% bootstrap band."""
    tasks = sorted(curves.task.unique())
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.5 * len(tasks), 3.4), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for method, g in curves[curves.task == task].groupby("method"):
            per_step = g.groupby("step")[metric]
            steps = np.array(sorted(g.step.unique()))
            mean = per_step.mean().loc[steps].to_numpy()
            band = np.array([bootstrap_ci(per_step.get_group(s).to_numpy()) for s in steps])
            n = g.seed.nunique()
            c = COLORS.get(method)
            ax.plot(steps, mean, label=f"{method} (n={n})", color=c)
            ax.fill_between(steps, band[:, 0], band[:, 1], alpha=0.2, color=c)
        ax.set(title=task, xlabel="env steps", ylabel=f"{metric} rate", ylim=(-0.03, 1.03))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"{metric} vs env steps — profile {profile}; mean over seeds, 95% bootstrap band", fontsize=10,
                 y=1.03)
    return _save(fig, folder, f"{metric}_vs_steps")


def reward_curve_figure(models: dict, spec: str, folder: Path) -> list[Path]:
    """Learned reward of each method along two successful and one failed episode (appendix Fig. 7–12)."""
    episodes = example_episodes(spec)
    fig, axes = plt.subplots(1, len(episodes), figsize=(4.2 * len(episodes), 3.2), squeeze=False)
    for ax, ep in zip(axes[0], episodes):
        for method, model in models.items():
            ax.plot(np.arange(1, len(ep.batch) + 1), model.rewards(ep.batch), label=method, color=COLORS.get(method))
        ax.set(title=ep.label, xlabel="step", ylabel="learned reward")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"learned reward along episodes of {spec}", fontsize=10, y=1.03)
    return _save(fig, folder, "reward_curves")


def _fmt(s: dict, key: str) -> str:
    return f"{s[key]:.2f} [{s[key + '_lo']:.2f}, {s[key + '_hi']:.2f}]"


def make_report(proto: Protocol, profile: str, out: Path, offline_check: bool = True) -> Path:
    """Write ``report.md``, ``results.parquet`` and the figures into the protocol's results folder."""
    folder = results_folder(out, proto.name, profile)
    curves = curves_frame(out, proto.name, profile)
    curves.to_parquet(folder / "results.parquet", index=False)
    finals = finals_frame(curves)
    figures = success_curve_figure(curves, folder, profile)
    results = list(iter_results(out, proto.name, profile))
    expected = len(proto.expand(profile))

    lines = [f"# {proto.name} — profile `{profile}`", "",
             proto.description, "",
             f"Protocol file `{Path(proto.path).name}` version {proto.version} (fingerprint `{proto.fingerprint()}`); "
             f"{len(results)} of {expected} runs finished; generated {datetime.now(UTC):%Y-%m-%d %H:%M} UTC.", "",
             "## Final success (last evaluation)", "",
             f"Profile `{profile}`; n = seeds per cell. Mean and interquartile mean (IQM) over seeds, each with a "
             "95% percentile-bootstrap interval.", "",
             "| task | method | n | env steps | success mean [95% CI] | success IQM [95% CI] | env return |",
             "|---|---|---|---|---|---|---|"]
    for (task, method), g in finals.groupby(["task", "method"]):
        s = summarize(g.success.to_numpy())
        lines.append(f"| {task} | {method} | {s['n']} | {int(g.step.max())} | {_fmt(s, 'mean')} | {_fmt(s, 'iqm')} "
                     f"| {g.env_return.mean():.1f} |")
    lines += ["", f"![success vs steps]({figures[0].name})", ""]

    # Reward models of this protocol, read back from the cache, for reward curves and the offline check.
    models = {}
    for res in results:
        method = res.spec["method"]
        if res.spec.get("demos") and method not in models:
            mfolder = Path(out) / "cache" / "models" / f"{method}-{res.reward_model['fit_key']}"
            if (mfolder / "model.json").exists():
                models[method] = (load_model(mfolder), res.spec)
    if models and offline_check:
        lines += ["## Offline reward check", "",
                  "Kendall's τ between the learned reward and time on 16 fresh successful demos (seeds disjoint "
                  "from training), and the figure of reward along two successful and one failed episode.", "",
                  "| task | method | demonstrator | τ mean | τ min |", "|---|---|---|---|---|"]
        for method, (model, spec) in models.items():
            demos = spec["demos"]
            tau = kendall_tau_on_demos(model, spec["task"], demos["demonstrator"], views=tuple(demos["views"]),
                                       image_size=demos["image_size"])
            lines.append(f"| {spec['task']} | {method} | {demos['demonstrator']} | {tau['tau_mean']:.3f} "
                         f"| {tau['tau_min']:.3f} |")
        first_task = next(iter(models.values()))[1]["task"]
        rc = reward_curve_figure({m: mv[0] for m, mv in models.items()}, first_task, folder)
        lines += ["", f"![reward curves]({rc[0].name})", ""]

    timings = pd.DataFrame([{"method": r.spec["method"], **r.timings} for r in results])
    lines += ["## Time", "", f"Median seconds per run (profile `{profile}`), on {results[0].host}:", "",
              "| method | runs | total | RL | evaluation | env steps/s |", "|---|---|---|---|---|---|"]
    for method, g in timings.groupby("method"):
        lines.append(f"| {method} | {len(g)} | {g.total_s.median():.0f} | {g.rl_s.median():.0f} "
                     f"| {g.eval_s.median():.0f} | {g.env_steps_per_s.median():.0f} |")
    lines += ["", "## Deviations from the paper's protocol", ""]
    lines += [f"- {d}" for d in proto.deviations]
    prof = proto.profile(profile)
    if profile == "paper" and not proto.deviations:
        lines.append("- none")
    if profile != "paper":
        lines.append(f"- Profile `{profile}` scales budgets down: {prof.seeds} seeds, {prof.rl.total_steps} env steps, "
                     f"{prof.rl.eval_episodes} evaluation episodes, demos = {prof.demos}, fit overrides "
                     f"{json.dumps(prof.fit) if prof.fit else 'none'}.")
    lines += ["", f"Versions: `{json.dumps(results[0].versions)}`", ""]
    path = folder / "report.md"
    path.write_text("\n".join(lines))
    return path
