"""A protocol's report: results as parquet, figures as PNG and PDF, and a markdown summary.

Every number says which profile and how many seeds produced it; the protocol's deviations from
the paper are listed in the report.
"""

from __future__ import annotations

import json
import re
from collections import Counter
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pandas as pd
from irlbench.methods.registry import get_learner, load_model
from irlbench.protocols.protocol import Protocol
from irlbench.protocols.rl import SECONDARY
from irlbench.protocols.runner import iter_results, results_folder
from irlbench.protocols.speed import REFERENCE_WORK, read_calibration
from irlbench.reports import offline
from irlbench.reports.figures import (
    COLORS,
    curve_figure,
    demo_count_figure,
    embodiment_grid_figure,
    in_order,
    reward_curve_figure,
)
from irlbench.reports.ordering import AT_FLOOR, FLOOR, check_ordering, ordering_markdown
from irlbench.reports.published import CLAIMS, ORDERINGS, PUBLISHED
from irlbench.reports.results import curves_frame, finals_frame
from irlbench.reports.stats import summarize

__all__ = ["COLORS", "make_report"]


def _fmt(s: dict, key: str) -> str:
    return f"{s[key]:.2f} [{s[key + '_lo']:.2f}, {s[key + '_hi']:.2f}]"


def _reused_note(results: list) -> str:
    """Which runs were computed by another protocol (the same computation, reused rather than retrained)."""
    sources = Counter(r.reused_from["protocol"] for r in results if r.reused_from)
    if not sources:
        return ""
    return " " + "; ".join(f"{n} run{'s' if n > 1 else ''} reused from protocol `{p}` (identical computation)"
                           for p, n in sorted(sources.items())) + "."


SECONDARY_MEANING = {
    "final_distance": "the task's distance to the goal at the episode's last step (m, lower is better; L1 for the "
                      "state Pusher, as its success indicator)",
    "success_05": "that distance below 5 cm at the last step (not latched)",
    "success_15": "that distance below 15 cm at the last step (not latched)",
}


def secondary_markdown(finals: pd.DataFrame, cells: list, profile: str, ordering) -> list[str]:
    """The secondary measures' table (and the paper's ordering on ``success_15``), where runs recorded them.

    Runs made before evaluation kept these measures (records without the columns) are left out of a cell's n.
    """
    names = [n for n in SECONDARY.values() if n in finals and finals[n].notna().any()]
    if not names:
        return []
    lines = ["", "## Secondary measures (not the paper's metric)", "",
             f"Profile `{profile}`; final evaluation, mean over the runs that recorded the measure [95% "
             "percentile-bootstrap interval] (n runs). "
             + "; ".join(f"`{n}`: {SECONDARY_MEANING[n]}" for n in names)
             + ". They show how close each method gets where the paper's success indicator is still at zero; "
             "they are not evidence for or against the paper's numbers. Cells whose runs were all made before "
             "evaluation kept these measures have no row.", "",
             "| task | method | demos | " + " | ".join(f"`{n}`" for n in names) + " |",
             "|---|---|---|" + "---|" * len(names)]
    for (task, method, n_demos), g in cells:
        vals = []
        for n in names:
            v = g[n].dropna().to_numpy()
            s = summarize(v) if v.size else None
            vals.append(f"{_fmt(s, 'mean')} ({s['n']})" if s else "-")
        if any(v != "-" for v in vals):  # a cell whose runs all predate these measures has no row
            lines.append(f"| {task} | {method} | {n_demos or '-'} | " + " | ".join(vals) + " |")
    if ordering and "success_15" in names:
        table = check_ordering(finals, "success_15", ordering)
        lines += ["", "The paper's ordering checked on `success_15` instead of the paper's metric (same test as "
                  "above):", "", *ordering_markdown(table, "success_15")]
    return lines


def zero_action_markdown(results: list, order, metric: str, profile: str) -> list[str]:
    """What a policy that never acts scores on each task, on the same evaluation episodes as the runs' seeds."""
    from irlbench.protocols.rl import zero_action_evaluation
    from irlbench.protocols.spec import RunSpec
    from irlbench.tasks import get_task

    rl_of: dict[tuple[str, int], object] = {}
    for res in results:
        spec = RunSpec.from_json(res.spec)
        rl_of.setdefault((spec.task, spec.seed), spec.rl)
    rows = []
    for (name, seed), rl in sorted(rl_of.items()):
        task = get_task(name)
        tspec = task.resolve(name)
        rows.append({"task": name, "seed": seed,
                     **zero_action_evaluation(lambda task=task, tspec=tspec: task.make_env(tspec), rl, seed)})
    frame = pd.DataFrame(rows)
    extra = [n for n in SECONDARY.values() if n in frame]
    lines = ["", "## Zero-action reference", "",
             f"A policy whose action is always zero, evaluated on the episodes each seed's runs are evaluated on "
             f"(profile `{profile}`, n = seeds): the chance level of the numbers above. A method at or near it has "
             "not learned to act on the task at this budget, whatever its mean.", "",
             "| " + " | ".join(["task", "n", f"{metric} mean [95% CI]", "env return", *(f"`{n}`" for n in extra)])
             + " |", "|---|---|---|---|" + "---|" * len(extra)]
    for task in in_order(frame.task, order):
        g = frame[frame.task == task]
        s = summarize(g[metric].to_numpy())
        means = ["-" if g[n].isna().all() else f"{g[n].mean():.2f}" for n in extra]
        lines.append("| " + " | ".join([task, str(s["n"]), _fmt(s, "mean"), f"{g.env_return.mean():.1f}", *means])
                     + " |")
    return lines


def compute_hours(results: list) -> tuple[float, float, int, int]:
    """Core-hours of a protocol's results: ``(runs, fits, number of fits, fits that recorded no time)``.

    A run's total includes its reward model's fit only when the run fitted the model itself; the runner fits
    each model once, in a stage of its own, and the runs then load it. So the runs count without their model
    time, and each fit (by fit key) counts once, from the ``fit_seconds`` its model recorded.
    """
    runs_s = sum(r.timings["total_s"] - r.timings.get("model_s", 0.0) for r in results)
    fit_s: dict[str, float | None] = {}
    for r in results:
        rm = r.reward_model or {}
        if "fit_key" in rm:
            fit_s[rm["fit_key"]] = rm.get("fit_seconds")
    timed = [v for v in fit_s.values() if v is not None]
    return runs_s / 3600, sum(timed) / 3600, len(fit_s), len(fit_s) - len(timed)


def notes_hours(results: list, notes_speed: float) -> tuple[float, int]:
    """Core-hours of the runs and fits that recorded their machine speed, scaled to ``notes_speed``.

    A job's seconds times the speed it recorded over ``notes_speed``: what it would have taken on the
    machine the environment notes describe. Returns the hours and how many runs or fits recorded no speed
    (left out); a fit of under a second (env_reward's, which learns nothing) has nothing to scale and is
    not counted as left out.
    """
    scaled, missing, fits = 0.0, 0, {}
    for r in results:
        if "speed_ref" in r.timings:
            scaled += (r.timings["total_s"] - r.timings.get("model_s", 0.0)) * r.timings["speed_ref"] / notes_speed
        else:
            missing += 1
        rm = r.reward_model or {}
        if "fit_key" in rm and rm.get("fit_seconds") is not None:
            fits[rm["fit_key"]] = (rm["fit_seconds"], rm.get("fit_speed_ref"))
    for seconds, speed in fits.values():
        if speed is None:
            missing += seconds >= 1.0
        else:
            scaled += seconds * speed / notes_speed
    return scaled / 3600, missing


def speed_summary(results: list, calibration: dict | None = None) -> str:
    """The machine speed its runs and fits recorded (``irlbench.protocols.speed``), as a sentence for the report.

    With a ``calibration`` (``irlbench.protocols.speed.read_calibration``), also the hours scaled to the environment
    notes' machine.
    """
    speeds = [r.timings["speed_ref"] for r in results if "speed_ref" in r.timings]
    fit_speeds = {(r.reward_model or {}).get("fit_key"): r.reward_model["fit_speed_ref"]
                  for r in results if "fit_speed_ref" in (r.reward_model or {})}
    if not speeds and not fit_speeds:
        return ("Machine speed: not recorded (these runs predate `irlbench.protocols.speed`), so these hours cannot be "
                "scaled to another machine or day.")
    both = speeds + list(fit_speeds.values())
    q = np.percentile(both, [0, 50, 100])
    missing = len(results) - len(speeds)
    return (f"Machine speed while they ran: median {q[1]:.0f} reference updates/s (range {q[0]:.0f}–{q[2]:.0f}; "
            f"{REFERENCE_WORK}; {len(speeds)} runs and {len(fit_speeds)} fits recorded it"
            + (f", {missing} runs did not" if missing else "") + "). Hours scale about inversely with it."
            + ("" if calibration is None else _notes_line(results, calibration)))


def _notes_line(results: list, calibration: dict) -> str:
    speed = calibration["notes_reference_speed"]
    hours, missing = notes_hours(results, speed)
    return (f" At the environment notes' speed ({speed:.0f} reference updates/s: SB3 SAC at "
            f"{calibration['notes_sac_steps_per_s']:.0f} env steps/s on 1 thread, calibrated by `irlbench speed`) "
            f"the same work is about {hours:.2f} core-hours, {hours / 2:.1f} h on 2 cores"
            + (f" ({missing} runs or fits without a recorded speed left out)" if missing else "") + ".")


def make_report(proto: Protocol, profile: str, out: Path, offline_check: bool = True) -> Path:
    """Write ``report.md``, ``results.parquet`` and the figures into the protocol's results folder.

    ``offline_check``: measure the offline reward check's missing rows from the cached models and redraw the
    reward curves; False shows the stored rows (and earlier drawings) only.
    """
    folder = results_folder(out, proto.name, profile)
    curves = curves_frame(out, proto.name, profile)
    curves.to_parquet(folder / "results.parquet", index=False)
    finals = finals_frame(curves)
    metric = proto.metric
    published = PUBLISHED.get(proto.published, {})
    if proto.figure == "embodiment_grid":
        figures = embodiment_grid_figure(curves, folder, profile, metric, order=proto.tasks)
    elif proto.figure == "demo_count":
        figures = demo_count_figure(finals, folder, profile, metric, order=proto.tasks)
    else:
        figures = curve_figure(curves, folder, profile, metric, reference=published, order=proto.tasks)
    results = list(iter_results(out, proto.name, profile))
    expected = len(proto.expand(profile))

    lines = [f"# {proto.name} — profile `{profile}`", "",
             proto.description, "",
             f"Protocol file `{Path(proto.path).name}` version {proto.version} (fingerprint `{proto.fingerprint()}`); "
             f"{len(results)} of {expected} runs finished; generated {datetime.now(UTC):%Y-%m-%d %H:%M} UTC."
             + _reused_note(results), "",
             f"## Final {metric} (last evaluation)", "",
             f"Profile `{profile}`; n = seeds per cell. Mean and interquartile mean (IQM) over seeds, each with a "
             "95% percentile-bootstrap interval." + (" `paper` = the paper's published number." if published else ""),
             "",
             f"| task | method | demos | n | env steps | {metric} mean [95% CI] | {metric} IQM [95% CI] | env return |"
             + (" paper |" if published else ""),
             "|---|---|---|---|---|---|---|---|" + ("---|" if published else "")]
    task_rank = {t: i for i, t in enumerate(in_order(finals.task, proto.tasks))}
    method_rank = {m: i for i, m in enumerate(proto.methods)}
    cells = sorted(finals.groupby(["task", "method", "n_demos"]), key=lambda kv: (
        task_rank[kv[0][0]], method_rank.get(kv[0][1], len(method_rank)), kv[0][1], kv[0][2]))
    for (task, method, n_demos), g in cells:
        s = summarize(g[metric].to_numpy())
        paper = f" {published[method]:.3f} |" if method in published else (" - |" if published else "")
        lines.append(f"| {task} | {method} | {n_demos or '-'} | {s['n']} | {int(g.step.max())} | {_fmt(s, 'mean')} "
                     f"| {_fmt(s, 'iqm')} | {g.env_return.mean():.1f} |{paper}")
    if proto.published in CLAIMS or proto.name in CLAIMS:
        lines += ["", f"The paper's claim: {CLAIMS.get(proto.published) or CLAIMS[proto.name]}"]
    ordering = ORDERINGS.get(proto.published) or ORDERINGS.get(proto.name)
    if ordering:
        table = check_ordering(finals, metric, ordering)
        lines += ["", "## The paper's ordering of methods", "",
                  f"Final {metric} per method (profile `{profile}`, n = seeds); one-sided Mann–Whitney U over seeds "
                  "(see `reports/ordering.py` for the verdicts).", "", *ordering_markdown(table, metric)]
        if (table.verdict == "differs").any():
            lines += ["", "Where ours differs from the paper, the deviations listed at the end of this report "
                      "(budgets far below the paper's, our own task and demo renderings, randomly initialised "
                      "encoders) are the first suspects; no claim about the methods follows from a differing row "
                      "at this profile."]
        if (table.verdict == AT_FLOOR).any():
            lines += ["", f"A row *at the floor* has both methods' mean final {metric} below {FLOOR:g}: at this "
                      "profile's budget (the env steps column above) neither method has been taken off zero, so "
                      "the row neither supports nor contradicts the paper; the budgets are in the deviations "
                      "below, and the offline reward check is this profile's evidence on the rewards themselves."]
    lines += secondary_markdown(finals, cells, profile, ordering)
    lines += zero_action_markdown(results, proto.tasks, metric, profile)
    lines += ["", f"![{metric}]({figures[0].name})", ""]

    # The offline reward check: one row per fitted reward (task, method, demo count), kept in offline_check.json so
    # that clearing the model cache loses no measured row; a model scores only observations of its own task.
    rows, cached = offline.offline_check(results, out, folder, measure=offline_check)
    if rows:
        lines += ["## Offline reward check", "",
                  "Kendall's τ between the learned reward and time on 16 fresh successful demos (seeds disjoint "
                  "from training), one row per fitted reward (the first fit seed of each task, method and demo "
                  f"count), kept in `{offline.OFFLINE_FILE}`: a row is measured once, from the model in the results' "
                  "cache, and kept while its fit is in the results (the `measured` column says when). `spread`: the "
                  "embedding's mean per-dimension standard deviation over those demos' frames ÷ its mean norm; near "
                  "0 the embedding has collapsed and its reward is noise times the scale (- where not measured). "
                  "Below it, reward "
                  "along two successful and one failed episode (per method, the reward fitted on the most demos).",
                  "", *offline.rows_markdown(rows, proto.tasks, proto.methods), ""]
        tasks = in_order({r["task"] for r in rows}, proto.tasks)
        for task in tasks:
            slug = re.sub(r"[^a-z0-9]+", "-", task).strip("-")
            stem = "reward_curves" if len(tasks) == 1 else f"reward_curves_{slug}"
            of_task: dict[str, tuple] = {}
            for (t, m, _n), mv in sorted(cached.items()):  # ascending demo count: the last one kept is the largest
                if t == task:
                    of_task[m] = mv
            if of_task and offline_check:
                first = next(iter(of_task.values()))[1]
                vision = any("frames" in get_learner(m).consumes for m in of_task)
                reward_curve_figure({m: load_model(mv[0]) for m, mv in of_task.items()}, task, folder, stem=stem,
                                    views=tuple(first["demos"]["views"]) if vision else (),
                                    image_size=first["demos"]["image_size"])
            elif not (folder / f"{stem}.png").exists():
                continue  # no model to draw from and no earlier drawing
            lines += [f"![reward curves, {task}]({stem}.png)", ""]

    timings = pd.DataFrame([{"method": r.spec["method"], **r.timings} for r in results])
    lines += ["## Time", "", f"Median seconds per run (profile `{profile}`), on {results[0].host}:", "",
              "| method | runs | total | RL | evaluation | env steps/s |", "|---|---|---|---|---|---|"]
    for method, g in timings.groupby("method"):
        lines.append(f"| {method} | {len(g)} | {g.total_s.median():.0f} | {g.rl_s.median():.0f} "
                     f"| {g.eval_s.median():.0f} | {g.env_steps_per_s.median():.0f} |")
    runs_h, fits_h, n_fits, untimed = compute_hours(results)
    core_h = runs_h + fits_h
    lines += ["", f"Compute: {core_h:.2f} core-hours: {runs_h:.2f} for these {len(results)} runs (RL and evaluation) "
              f"and {fits_h:.2f} for their {n_fits} reward fit{'' if n_fits == 1 else 's'} (each counted once, from "
              "the time its model "
              "recorded" + (f"; {untimed} fits recorded no time" if untimed else "") + "; rendering the demos is not "
              f"counted), so about {core_h / 2:.1f} h on 2 cores at one job per core, or {core_h / 16:.2f} h on 16; "
              "runs reused from another protocol count the time they took there.", "",
              speed_summary(results, read_calibration())]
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
