"""A protocol's report: results as parquet, figures as PNG and PDF, and a markdown summary.

Every number says which profile and how many seeds produced it; the protocol's deviations from
the paper are listed in the report. The report reads records only — the protocol record, the run records
and the measurement records (``irlbench.protocols.records``) that ``irlbench run`` writes — and draws: it
builds no env and loads no model.
"""

from __future__ import annotations

import json
import math
import re
from collections import Counter
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from irlbench.protocols.records import (
    MeasureRecord,
    ProtocolRecord,
    engine_label,
    iter_measurements,
    iter_results,
    protocol_name,
    read_protocol_record,
    results_folder,
)
from irlbench.protocols.speed import CALIBRATION_NAME, REFERENCE_WORK, read_calibration
from irlbench.reports.figures import (
    COLORS,
    curve_figure,
    demo_count_figure,
    embodiment_grid_figure,
    in_order,
    reward_curve_figure,
)
from irlbench.reports.ordering import (
    AT_CHANCE,
    AT_FLOOR,
    FLOOR,
    check_ordering,
    check_trend,
    ordering_markdown,
    trend_markdown,
)
from irlbench.reports.published import CLAIMS, ORDERINGS, PUBLISHED, TRENDS
from irlbench.reports.stats import MIN_RUNS, aggregate_iqm, summarize
from irlbench.reports.tables import boxes_of, curves_frame, finals_frame, method_label

__all__ = ["COLORS", "make_report"]

CALIBRATION = Path(__file__).resolve().parent / "baselines" / CALIBRATION_NAME
"""The committed speed calibration (``irlbench speed --write``): reports scale their hours by it."""


def _fmt(s: dict, key: str) -> str:
    return f"{s[key]:.2f} [{s[key + '_lo']:.2f}, {s[key + '_hi']:.2f}]"


def _reused_note(results: list) -> str:
    """Which runs were computed by another protocol (the same computation, reused rather than retrained)."""
    sources = Counter(r.reused_from["protocol"] for r in results if r.reused_from)
    if not sources:
        return ""
    return " " + "; ".join(f"{n} run{'s' if n > 1 else ''} reused from protocol `{p}` (identical computation)"
                           for p, n in sorted(sources.items())) + "."


SECONDARY_MEANING = {  # the secondary measures evaluation records (irlbench.protocols.rl.SECONDARY), in order
    "final_distance": "the task's distance to the goal at the episode's last step (m, lower is better; L1 for the "
                      "state Pusher, as its success indicator)",
    "success_05": "that distance below 5 cm at the last step (not latched)",
    "success_15": "that distance below 15 cm at the last step (not latched)",
}


def secondary_markdown(finals: pd.DataFrame, cells: list, profile: str, ordering) -> list[str]:
    """The secondary measures' table (and the paper's ordering on ``success_15``), where runs recorded them.

    Runs made before evaluation kept these measures (records without the columns) are left out of a cell's n.
    """
    names = [n for n in SECONDARY_MEANING if n in finals and finals[n].notna().any()]
    if not names:
        return []
    lines = ["", "## Secondary measures (not the paper's metric)", "",
             f"Profile `{profile}`; final evaluation, mean over the runs that recorded the measure [its 95% "
             "percentile-bootstrap interval where n >= 5, its range where n < 5] (n runs). "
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
            vals.append(f"{_fmt(s, 'mean')} ({s['n']}{', range' if s['n'] < MIN_RUNS else ''})" if s else "-")
        if any(v != "-" for v in vals):  # a cell whose runs all predate these measures has no row
            lines.append(f"| {task} | {method} | {n_demos or '-'} | " + " | ".join(vals) + " |")
    if ordering and "success_15" in names:
        table = check_ordering(finals, "success_15", ordering)
        lines += ["", "The paper's ordering checked on `success_15` instead of the paper's metric (same test and "
                  "correction as above):", "", *ordering_markdown(table, "success_15")]
    return lines


def aggregate_markdown(finals: pd.DataFrame, metric: str, profile: str, method_order: Sequence[str]) -> list[str]:
    """Per method, the IQM of its final ``metric`` over every run of every cell (task x demo count), with
    rliable's stratified-bootstrap interval (``aggregate_iqm``); only where a method has more than one cell."""
    rows = []
    rank = {m: i for i, m in enumerate(method_order)}
    for method, g in sorted(finals.groupby("method"), key=lambda kv: (rank.get(kv[0], len(rank)), kv[0])):
        groups = {f"{t}|{n}": c[metric].to_numpy() for (t, n), c in g.groupby(["task", "n_demos"])}
        if len(groups) < 2:
            continue
        a = aggregate_iqm(groups)
        value = a["note"] if math.isnan(a["iqm"]) else (f"{a['iqm']:.2f}" + (
            f" [{a['lo']:.2f}, {a['hi']:.2f}]" if not math.isnan(a["lo"]) else f" ({a['note']})"))
        rows.append(f"| {method} | {len(groups)} | {a['runs']} | {value} |")
    if not rows:
        return []
    return ["", "## Aggregate over cells", "",
            f"Profile `{profile}`. Per method, the interquartile mean of the final {metric} over all its runs, every "
            "task and demo count pooled, with its 95% stratified-bootstrap interval (runs resampled within each "
            "cell, as rliable defines it; Agarwal et al. 2021). It weighs every run alike, so a cell with more "
            "seeds counts more; the paper reports no such aggregate.", "",
            f"| method | cells | runs | {metric} IQM [95% stratified CI] |", "|---|---|---|---|", *rows]


def _fit_keys(results: list) -> set[str]:
    return {(r.reward_model or {}).get("fit_key") for r in results} - {None}


def zero_action_rows(folder: Path, results: list) -> list[dict[str, Any]]:
    """The zero-action records of the results' tasks and seeds, at the evaluation settings they ran with."""
    wanted = {(r.spec["task"], r.spec["seed"], r.spec["rl"]["eval_episodes"], r.spec["rl"]["eval_seed_offset"])
              for r in results}
    rows = []
    for rec in iter_measurements(folder, "zero_action"):
        p = rec.spec["params"]
        if (p["task"], p["seed"], p["eval_episodes"], p["eval_seed_offset"]) in wanted:
            rows.append({"task": p["task"], "seed": p["seed"], **rec.values})
    return sorted(rows, key=lambda r: (r["task"], r["seed"]))  # by seed: the bootstrap interval depends on order


def chance_levels(rows: list[dict[str, Any]], metric: str) -> dict[str, np.ndarray]:
    """Per task, the zero-action policy's ``metric`` per seed (``zero_action_rows``): the claims' chance level."""
    out: dict[str, list[float]] = {}
    for r in rows:
        if r.get(metric) is not None:
            out.setdefault(r["task"], []).append(float(r[metric]))
    return {t: np.asarray(v) for t, v in out.items()}


def zero_action_markdown(rows: list[dict[str, Any]], order, metric: str, profile: str) -> list[str]:
    """What a policy that never acts scores on each task, on the same evaluation episodes as the runs' seeds."""
    if not rows:
        return []
    frame = pd.DataFrame(rows)
    extra = [n for n in SECONDARY_MEANING if n in frame]
    lines = ["", "## Zero-action reference", "",
             f"A policy whose action is always zero, evaluated on the episodes each seed's runs are evaluated on "
             f"(profile `{profile}`, n = seeds): the chance level of the numbers above. A method at or near it has "
             "not learned to act on the task at this budget, whatever its mean.", "",
             "| " + " | ".join(["task", "n", f"{metric} mean [interval]", "interval", "env return",
                                 *(f"`{n}`" for n in extra)])
             + " |", "|---|---|---|---|---|" + "---|" * len(extra)]
    for task in in_order(frame.task, order):
        g = frame[frame.task == task]
        s = summarize(g[metric].to_numpy())
        means = ["-" if g[n].isna().all() else f"{g[n].mean():.2f}" for n in extra]
        lines.append("| " + " | ".join([task, str(s["n"]), _fmt(s, "mean"), str(s["interval"]),
                                         f"{g.env_return.mean():.1f}", *means]) + " |")
    return lines


def _first_per_cell(records: list[MeasureRecord], cell) -> dict[tuple, MeasureRecord]:
    """Per ``cell(record)``, the record of the lowest fit seed (the first fit seed, as the runner plans)."""
    best: dict[tuple, MeasureRecord] = {}
    for rec in records:
        key = cell(rec)
        if key not in best or rec.spec["labels"].get("fit_seed", 0) < best[key].spec["labels"].get("fit_seed", 0):
            best[key] = rec
    return best


def _measured_method(recs: Sequence[MeasureRecord]):
    """A measurement record's method as tables name it (``method_label``: the box source where ``recs`` hold the
    method on both; records from before box sources read as oracle)."""
    sources: dict[str, set[str]] = {}
    for r in recs:
        sources.setdefault(r.spec["labels"]["method"], set()).add(r.spec["labels"].get("boxes") or "oracle")

    def name(r: MeasureRecord) -> str:
        m = r.spec["labels"]["method"]
        return method_label(m, r.spec["labels"].get("boxes") or "oracle", len(sources[m]) > 1)

    return name


def offline_rows(folder: Path, results: list, heldout_demos: int | None = None) -> list[dict[str, Any]]:
    """One row per fitted reward of the results (task, method, demo count) that has an ``offline`` record.

    Records of fits no run of the folder uses any more are left out; where the profile's held-out budget
    is given, so are records measured with another.
    """
    keys = _fit_keys(results)
    recs = [r for r in iter_measurements(folder, "offline") if r.spec["params"]["fit_key"] in keys
            and (heldout_demos is None or r.spec["params"]["heldout_demos"] == heldout_demos)]
    rows = []
    name = _measured_method(recs)
    for rec in _first_per_cell(recs, lambda r: (r.spec["labels"]["task"], name(r),
                                                r.spec["labels"]["demos"])).values():
        lab, v = rec.spec["labels"], rec.values
        rows.append({"task": lab["task"], "method": name(rec), "demos": lab["demos"],
                     "demonstrator": lab["demonstrator"], "fit_key": rec.spec["params"]["fit_key"],
                     "tau_mean": v["tau_mean"], "tau_min": v["tau_min"], "spread": v.get("spread"), "n": v["n"],
                     "measured": rec.measured, **{k: v.get(k) for k in ROBOT_COLUMNS}})
    return rows


def episode_curves(folder: Path, results: list, task: str, method_order: Sequence[str]) -> dict[str, list]:
    """Per method, the ``episodes`` record's reward curves on ``task`` (the reward fitted on the most demos)."""
    keys = _fit_keys(results)
    recs = [r for r in iter_measurements(folder, "episodes")
            if r.spec["params"]["fit_key"] in keys and r.spec["labels"]["task"] == task]
    most: dict[str, MeasureRecord] = {}
    name = _measured_method(recs)
    for rec in _first_per_cell(recs, lambda r: (name(r), r.spec["labels"]["demos"])).values():
        m = name(rec)
        if m not in most or rec.spec["labels"]["demos"] > most[m].spec["labels"]["demos"]:
            most[m] = rec
    rank = {m: i for i, m in enumerate(method_order)}
    return {m: most[m].values["episodes"] for m in sorted(most, key=lambda m: (rank.get(m, len(rank)), m))}


def offline_markdown(rows: Sequence[dict[str, Any]], task_order: Sequence[str], method_order: Sequence[str]
                     ) -> list[str]:
    """The offline check's table, in the protocol's order of tasks and methods, then by demo count."""
    task_rank = {t: i for i, t in enumerate(in_order([r["task"] for r in rows], task_order))}
    method_rank = {m: i for i, m in enumerate(method_order)}
    lines = ["| task | method | demos | demonstrator | τ demos | τ min | τ robot | separation | goal specificity "
             "| spread | centred spread | measured |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: (task_rank[r["task"]], method_rank.get(r["method"], len(method_rank)),
                                         r["method"], r["demos"])):
        lines.append(f"| {r['task']} | {r['method']} | {r['demos']} | {r['demonstrator']} | {_f(r['tau_mean'])} "
                     f"| {_f(r['tau_min'])} | {_f(r.get('tau_robot'))} | {_f(r.get('separation_robot'))} "
                     f"| {_specificity(r)} | {_f(r.get('spread'))} | {_f(r.get('spread_centred'))} "
                     f"| {r['measured']} |")
    return lines


ROBOT_COLUMNS = ("tau_robot", "separation_robot", "gap_robot", "goal_specificity", "goal_specificity_lo",
                 "goal_specificity_hi", "goal_pairs", "spread_centred")
"""The offline check's measures on the robot (``protocols.measure.robot_measures``) a report shows, and the
centred spread; records from before them (offline code 1) show -."""


def _specificity(r: dict[str, Any]) -> str:
    """Goal specificity with its interval, flagged where the interval holds 0.5 (a goal-blind reward)."""
    g = r.get("goal_specificity")
    if g is None or (isinstance(g, float) and math.isnan(g)):
        return "-"
    lo, hi = r.get("goal_specificity_lo"), r.get("goal_specificity_hi")
    chance = (" **≈ chance**" if lo <= 0.5 <= hi else " **below chance**" if hi < 0.5 else "") if lo is not None else ""
    return f"{g:.2f} [{lo:.2f}, {hi:.2f}] (n={r.get('goal_pairs')}){chance}"


def _f(x: float | None) -> str:
    if x is None:
        return "-"
    return "nan" if isinstance(x, float) and math.isnan(x) else f"{x:.3f}"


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


def budgets_line(rec: ProtocolRecord) -> str:
    """The deviation line of a scaled-down profile: its seeds, steps, demos, fit and measurement budgets."""
    b = rec.budgets
    m = b.get("measure", {})
    return (f"Profile `{rec.profile}` scales budgets down: {b['seeds']} seeds, {b['total_steps']} env steps, "
            f"{b['eval_episodes']} evaluation episodes, demos = {b['demos']}, fit budgets "
            f"{json.dumps(b['fit']) if b['fit'] else 'none'}; measurements: {m.get('heldout_demos', 16)} held-out "
            f"demos, {m.get('rollouts', 8)} rollouts.")


def presets_markdown(rec: ProtocolRecord) -> list[str]:
    """What each method is at this profile: its preset's name and why it is what it is."""
    lines = ["", "## Methods' presets", "",
             f"Profile `{rec.profile}`: each method runs one preset (its settings; the profile scales only budgets).",
             ""]
    groups: dict[tuple[str, str], list[str]] = {}  # methods sharing a preset share one line
    for m in rec.methods:
        if m in rec.presets:
            groups.setdefault((rec.presets[m]["name"], rec.presets[m]["about"]), []).append(m)
    lines += [f"- {', '.join(f'`{m}`' for m in ms)}: `{name}` — {about}" for (name, about), ms in groups.items()]
    return lines


def boxes_markdown(results: list) -> list[str]:
    """Where the demos' boxes came from, per method (only methods that read boxes depend on it)."""
    by: dict[str, Counter] = {}
    for r in results:
        if r.spec.get("demos"):
            by.setdefault(r.spec["method"], Counter())[boxes_of(r.spec)] += 1
    noises = sorted({", ".join(f"{k} = {v}" for k, v in r.spec["demos"].get("detector") or []) or "the defaults"
                     for r in results if r.spec.get("demos") and boxes_of(r.spec) == "detector"})
    if not any("detector" in c for c in by.values()):
        return ["", "## Demo boxes", "", "Every run's demos have their recorded (`oracle`) boxes: built like the "
                "robot's at RL time, so a box-reading reward (GraphIRL) faces no domain gap between demos and RL."]
    lines = ["", "## Demo boxes", "",
             "`detector`: the hand demonstrator's whole hand, with a detector's errors (`irlbench.tasks.detector`; "
             "its defaults cite their sources); `oracle`: the recorded boxes, built like the robot's at RL time (no "
             "domain gap). Only methods that read boxes depend on it; the others' demos are the same frames.", ""]
    lines += [f"- {m}: " + ", ".join(f"{n} run{'s' if n != 1 else ''} on {b} boxes" for b, n in sorted(c.items()))
              for m, c in by.items()]
    lines.append(f"- detector noise: {'; '.join(noises)}")
    return lines


def engines_markdown(results: list) -> list[str]:
    """Which RL engine and SAC settings made the runs (records from before the choice read as ``sb3``)."""
    counts = Counter(engine_label(r.spec) for r in results)
    return ["", "## RL engine", "", *[f"- {n} run{'s' if n != 1 else ''}: {label}" for label, n in counts.items()]]


def make_report(protocol: str | Path | Any, profile: str, out: Path, calibration: Path | None = CALIBRATION) -> Path:
    """Write ``report.md``, ``results.parquet`` and the figures into the protocol's results folder.

    ``protocol``: a protocol name, a ``.toml`` path (only its ``name`` is read) or anything with a ``name``.
    Everything else comes from the folder's records: ``irlbench run`` writes them. ``calibration``: the
    speed calibration the hours are scaled by (None: not scaled).

    Raises:
        ConfigError: no finished runs, or no (or an old) protocol record; the message names the command.
    """
    name = protocol.name if hasattr(protocol, "name") else protocol_name(protocol)
    folder = results_folder(out, name, profile)
    curves = curves_frame(out, name, profile)
    rec = read_protocol_record(folder, out)
    curves.to_parquet(folder / "results.parquet", index=False)
    finals = finals_frame(curves)
    metric = rec.metric
    published = PUBLISHED.get(rec.published, {})
    if rec.figure == "embodiment_grid":
        figures = embodiment_grid_figure(curves, folder, profile, metric, order=rec.tasks)
    elif rec.figure == "demo_count":
        figures = demo_count_figure(finals, folder, profile, metric, order=rec.tasks)
    else:
        figures = curve_figure(curves, folder, profile, metric, reference=published, order=rec.tasks)
    results = list(iter_results(out, name, profile))
    drawn = {f.stem for f in figures}  # the figures this report shows: any other drawing in the folder is stale

    lines = [f"# {rec.name} — profile `{profile}`", "",
             rec.description, "",
             f"Protocol file `{rec.file}` version {rec.version} (fingerprint `{rec.fingerprint}`); "
             f"{len(results)} of {rec.expected_runs} runs finished; generated {datetime.now(UTC):%Y-%m-%d %H:%M} UTC."
             + _reused_note(results), "",
             f"## Final {metric} (last evaluation)", "",
             *final_table_head(metric, profile, bool(published))]
    task_rank = {t: i for i, t in enumerate(in_order(finals.task, rec.tasks))}
    method_rank = {m: i for i, m in enumerate(rec.methods)}
    cells = sorted(finals.groupby(["task", "method", "n_demos"]), key=lambda kv: (
        task_rank[kv[0][0]], method_rank.get(kv[0][1], len(method_rank)), kv[0][1], kv[0][2]))
    for (task, method, n_demos), g in cells:
        s = summarize(g[metric].to_numpy())
        paper = f" {published[method]:.3f} |" if method in published else (" - |" if published else "")
        lines.append(f"| {task} | {method} | {n_demos or '-'} | {s['n']} | {int(g.step.max())} | {_fmt(s, 'mean')} "
                     f"| {s['interval']} | {_iqm_cell(s)} | {g.env_return.mean():.1f} |{paper}")
    if rec.published in CLAIMS or rec.name in CLAIMS:
        lines += ["", f"The paper's claim: {CLAIMS.get(rec.published) or CLAIMS[rec.name]}"]
    ordering = ORDERINGS.get(rec.published) or ORDERINGS.get(rec.name)
    zero_rows = zero_action_rows(folder, results)
    chance = chance_levels(zero_rows, metric)
    verdicts = []
    if ordering:
        table = check_ordering(finals, metric, ordering, chance=chance)
        verdicts.append(table)
        lines += ["", "## The paper's ordering of methods", "",
                  f"Final {metric} per method (profile `{profile}`, n = seeds); Mann–Whitney U over seeds, one-sided "
                  "for `>` and `>=`, two-sided for `~` (comparable). The verdict is read from Holm's adjusted p "
                  "(`p (Holm)`, of the claim's embodiments in one panel: the task and environment, as the paper draws "
                  "them): one claim over several embodiments is one family of tests, so a lucky embodiment does "
                  "not make it hold; the raw p is beside it. A comparison is *not "
                  "testable* where both are at the floor, where it has too few seeds for its test ever to reach "
                  "p < 0.05 after the correction (a grid still running seed by seed), or where neither method "
                  "beats the zero-action policy on the task (one-sided test against its runs, below, "
                  "uncorrected): this budget has not taken either off the chance level (see "
                  "`reports/ordering.py` for the verdicts).",
                  "", *ordering_markdown(table, metric)]
        if (table.verdict == "differs").any():
            lines += ["", "Where ours differs from the paper, the deviations listed at the end of this report "
                      "(budgets far below the paper's, our own task and demo renderings, randomly initialised "
                      "encoders) are the first suspects; no claim about the methods follows from a differing row "
                      "at this profile."]
        if (table.verdict == AT_CHANCE).any():
            lines += ["", "A row *not testable* here neither supports nor contradicts the paper: at this profile's "
                      "budget (the env steps column above) neither method's runs are above the zero-action "
                      "policy's; the offline reward check is this profile's evidence on the rewards themselves."]
        if (table.verdict == AT_FLOOR).any():
            lines += ["", f"A row *at the floor* has both methods' mean final {metric} below {FLOOR:g}: at this "
                      "profile's budget (the env steps column above) neither method has been taken off zero, so "
                      "the row neither supports nor contradicts the paper; the budgets are in the deviations "
                      "below, and the offline reward check is this profile's evidence on the rewards themselves."]
    trends = TRENDS.get(rec.published) or TRENDS.get(rec.name)
    if trends:
        table = check_trend(finals, metric, trends, chance=chance)
        verdicts.append(table)
        lines += ["", "## The paper's trend over demo counts", "",
                  f"Final {metric} of one method at the most demos against the fewest (profile `{profile}`, n = "
                  "seeds); `degrades`: one-sided Mann–Whitney U (the most above the fewest), `flat`: two-sided (no "
                  "difference); the verdict from Holm's adjusted p over the trend's embodiments in one panel. Not "
                  "testable where the method beats the zero-action policy at neither count, or where too few seeds "
                  "are in for the test ever to reach p < 0.05 after the correction.", "",
                  *trend_markdown(table, metric)]
    if verdicts:
        pd.concat(verdicts, ignore_index=True).assign(protocol=rec.name, profile=profile).to_json(
            folder / "verdicts.json", orient="records", indent=1)
    lines += aggregate_markdown(finals, metric, profile, rec.methods)
    lines += secondary_markdown(finals, cells, profile, ordering)
    lines += zero_action_markdown(zero_rows, rec.tasks, metric, profile)
    lines += ["", f"![{metric}]({figures[0].name})", ""]

    # The offline reward check: one measurement record per fitted reward (task, method, demo count), made by
    # `irlbench run` from the model in the cache; a record outlives the cache, so clearing it loses no row.
    heldout = rec.budgets.get("measure", {}).get("heldout_demos", 16)
    rows = offline_rows(folder, results, heldout)
    if rows:
        lines += ["## Offline reward check", "",
                  f"One row per fitted reward (the first fit seed of each task, method, demo count and box source), "
                  "kept as records in `measurements/offline/`: `irlbench run` measures a row once, from the model "
                  "in the results' cache, and the row is shown while its fit is in the results (the `measured` "
                  f"column says when). *τ demos*: Kendall's τ between the learned reward and time on {heldout} "
                  "fresh successful demos of the demonstrator (seeds disjoint from training; in the demos' own "
                  "domain, so it says little about RL). On the robot RL trains (where RL uses the reward): *τ robot* "
                  "along the scripted expert's successful episodes; *separation*: how often a successful episode's "
                  "last reward beats a failed (slowed-expert) one's; *goal specificity*: how often an expert episode "
                  "ending at the true goal gets a higher last reward than one ending at a decoy goal as far from the "
                  "start (the env, its goal marker and boxes unchanged), with its 95 % Wilson interval over the "
                  "pairs: 0.5 is a reward that does not depend on where the goal is (**≈ chance** where the "
                  "interval holds 0.5, **below chance** where the reward prefers the decoys; - where the task has no "
                  "decoy check). *spread*: the embedding's mean "
                  "per-dimension standard deviation over the demos' frames ÷ its mean norm (near 0: collapsed); "
                  "*centred spread*: the share of the embeddings' variance (mean removed) within episodes, near 1 "
                  "moving with progress, near 0 telling episodes apart (- where not measured). Below it, reward "
                  "along two successful and one failed episode (per method, the reward fitted on the most demos; "
                  "records in `measurements/episodes/`).", "", *offline_markdown(rows, rec.tasks, rec.methods), ""]
        tasks = in_order({r["task"] for r in rows}, rec.tasks)
        for task in tasks:
            slug = re.sub(r"[^a-z0-9]+", "-", task).strip("-")
            stem = "reward_curves" if len(tasks) == 1 else f"reward_curves_{slug}"
            episodes = episode_curves(folder, results, task, rec.methods)
            if episodes:
                reward_curve_figure(episodes, folder, stem=stem, title=f"learned reward along episodes of {task}")
            elif not (folder / f"{stem}.png").exists():
                continue  # no episodes record and no earlier drawing
            drawn.add(stem)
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
              speed_summary(results, read_calibration(calibration))]
    lines += presets_markdown(rec)
    lines += engines_markdown(results)
    lines += boxes_markdown(results)
    lines += ["", "## Deviations from the paper's protocol", ""]
    lines += [f"- {d}" for d in rec.deviations]
    if profile == "paper" and not rec.deviations:
        lines.append("- none")
    if profile != "paper":
        lines.append(f"- {budgets_line(rec)}")
    lines += ["", *versions_markdown(results), ""]
    path = folder / "report.md"
    path.write_text("\n".join(lines))
    remove_stale_figures(folder, drawn)
    return path


def versions_markdown(results: Sequence[Any]) -> list[str]:
    """The package versions the runs were made with: one line where they agree; else what they share, then each
    set of differing versions with its number of runs (a reused run counts with the versions it was made with)."""
    groups = Counter(json.dumps(r.versions, sort_keys=True) for r in results)
    if len(groups) == 1:
        return [f"Versions (all {len(results)} runs): `{json.dumps(results[0].versions)}`"]
    sets = [(json.loads(k), n) for k, n in groups.most_common()]
    shared = {k: v for k, v in sets[0][0].items() if all(s.get(k) == v for s, _ in sets)}
    return [f"Versions differ between the runs (their numbers may depend on them): shared `{json.dumps(shared)}`; "
            "then per set of runs:",
            *(f"- {n} run(s): `{json.dumps({k: v for k, v in vs.items() if k not in shared})}`" for vs, n in sets)]


def remove_stale_figures(folder: Path, drawn: set[str]) -> list[Path]:
    """Delete the PNG and PDF drawings in ``folder`` (its top level: the report's own) whose stem is not in
    ``drawn``: a figure of a task, method layout or metric the protocol no longer has (an earlier version's) would
    otherwise stay beside the report that no longer shows it. Returns what it removed."""
    stale = sorted(f for f in folder.iterdir() if f.suffix in (".png", ".pdf") and f.stem not in drawn)
    for f in stale:
        f.unlink()
    return stale


def final_table_head(metric: str, profile: str, published: bool) -> list[str]:
    """The text and header of the "## Final <metric>" table (``make_report``): what its intervals are."""

    return [f"Profile `{profile}`; n = seeds per cell. The mean over seeds with its interval, which the `interval` "
            f"column names: the 95% percentile-bootstrap CI where n >= {MIN_RUNS}, and the range [min, max] where n < "
            f"{MIN_RUNS} (the bootstrap of so few seeds is their range, or nearly: not a 95% interval). The "
            f"interquartile mean (IQM) with its 95% bootstrap CI only where n >= {MIN_RUNS}: below that it is the "
            "mean, or close to it." + (" `paper` = the paper's published number." if published else ""), "",
            f"| task | method | demos | n | env steps | {metric} mean [interval] | interval | {metric} IQM [95% CI] "
            "| env return |" + (" paper |" if published else ""),
            "|---|---|---|---|---|---|---|---|---|" + ("---|" if published else "")]


def _iqm_cell(s: dict) -> str:
    """The IQM column of the final table: the IQM and its interval, or why there is none (``summarize``)."""
    return s["iqm_note"] or _fmt(s, "iqm")
