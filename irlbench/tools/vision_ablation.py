"""The vision presets' ablation: which CPU settings of XIRL, TCN and LIFS give a reward RL can use (issue 20).

Each *cell* is one method fitted on one task's hand demos (as fig14 at ``small``: the full demo pool, the
third-person view, fit seed 0, oracle boxes: the vision methods read frames only) with one variation of the
``cpu`` preset, then measured by the offline check (``protocols.measure.offline_spec``: τ along the robot
expert's episodes, success/failure separation, goal specificity on Reach, the embedding's spreads) and timed.
A fractional design: the ``cpu`` preset (small CNN, 64 px, lr 3e-4, no weight decay, 1000 iterations), then one
factor at a time towards the reference (lr 1e-4 and 1e-5, weight decay 1e-4, 112 px, 2000 iterations,
ResNet-18), and corners with the reference's weight decay at lr 1e-4 (small CNN, ResNet-18) and at lr 1e-5 (the
reference's optimizer on the small CNN): at lr 3e-4 weight decay 1e-4 collapses the embedding, the question is
whether a lower rate keeps it. Every cell is a record under
``<out>/ablations/vision-presets/`` (resumable: a rerun measures only what is missing), and the table is
``reports/ablations/vision-presets.md`` (with its JSON). A cell's fit time is the model's own, with the machine's
speed reference at the time, so cells fitted on different days compare.

    python -m irlbench.tools.vision_ablation --out reports/results --methods xirl --tasks xarm/reach
    python -m irlbench.tools.vision_ablation --out reports/results --write reports/ablations   # the table only
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from irlbench.protocols.records import write_json
from irlbench.tasks.demos import content_hash

METHODS = ("xirl", "tcn", "lifs")
TASKS = ("xarm/reach", "xarm/peg-in-box")
BASE = {"encoder": "small_cnn", "learning_rate": 3e-4, "weight_decay": 0.0, "image_size": 64, "iterations": 1000}
"""The ``cpu`` preset at fig14's ``small`` budgets: the cell every variation starts from."""


@dataclass(frozen=True)
class Cell:
    name: str
    changes: tuple[tuple[str, Any], ...]

    @property
    def slug(self) -> str:
        return "base" if not self.changes else "-".join(f"{k}={v}" for k, v in self.changes).replace("_", "")


CELLS = (
    Cell("cpu preset (small CNN, 64 px, lr 3e-4, wd 0, 1000 it)", ()),
    Cell("lr 1e-4", (("learning_rate", 1e-4),)),
    Cell("lr 1e-5 (the reference's)", (("learning_rate", 1e-5),)),
    Cell("weight decay 1e-4 (the reference's)", (("weight_decay", 1e-4),)),
    Cell("112 px (the reference's)", (("image_size", 112),)),
    Cell("2000 iterations", (("iterations", 2000),)),
    Cell("lr 1e-4, wd 1e-4 (the reference's weight decay)", (("learning_rate", 1e-4), ("weight_decay", 1e-4))),
    Cell("lr 1e-5, wd 1e-4 (the reference's optimizer)", (("learning_rate", 1e-5), ("weight_decay", 1e-4))),
    Cell("ResNet-18 (the reference's encoder, random init)", (("encoder", "resnet18"),)),
    Cell("ResNet-18, lr 1e-4, wd 1e-4", (("encoder", "resnet18"), ("learning_rate", 1e-4), ("weight_decay", 1e-4))),
)
"""The fractional design, in the order a run measures them."""


def run_spec(method: str, task: str, cell: Cell, base: dict[str, Any] | None = None, demos: int = 0):
    """The RunSpec whose fit is the cell's (its RL settings are never used: no RL runs here); ``base`` and
    ``demos`` (0: the task's full pool) replace the design's for tests."""
    from irlbench.methods.registry import get_learner
    from irlbench.protocols.spec import DemoSelection, RunSpec, rl_config
    from irlbench.tasks import get_task

    t = get_task(task)
    config = {**(base or BASE), **dict(cell.changes)}
    n = demos or t.full_demo_count
    learner = get_learner(method)
    learner.make_config(config)  # validate
    selection = DemoSelection(specs=(str(t.resolve(task)),), demonstrator="hand", n=n, seed=0,
                              views=("third_person",), image_size=config["image_size"], pool=n)
    return RunSpec(protocol="vision-presets", task=str(t.resolve(task)), method=method, seed=0,
                   rl=rl_config("sacv2", total_steps=1, eval_every=1, eval_episodes=1), demos=selection,
                   method_config=tuple(sorted(config.items())), method_code=learner.code_version, preset="cpu")


def record_path(out: Path, method: str, task: str, cell: Cell) -> Path:
    return Path(out) / "ablations" / "vision-presets" / task.replace("/", "_") / method / f"{cell.slug}.json"


def measure_cell(out: Path, method: str, task: str, cell: Cell, base: dict[str, Any] | None = None,
                 demos: int = 0, budgets: dict[str, int] | None = None) -> dict[str, Any]:
    """Fit (or load) the cell's model and measure it; the record is written atomically (``base``, ``demos`` and
    the measurement ``budgets`` are the design's unless a test shrinks them)."""
    from irlbench.methods.fitting import fit_or_load
    from irlbench.protocols.measure import measure, offline_spec
    from irlbench.protocols.speed import reference_speed

    run = run_spec(method, task, cell, base, demos)
    cache = Path(out) / "cache"
    model = fit_or_load(run.fit, cache, speed=reference_speed)
    rec = measure(offline_spec(run, budgets or {}), cache)
    doc = {"method": method, "task": task, "cell": cell.name, "changes": dict(cell.changes),
           "config": dict(run.method_config), "fit_key": run.fit.key, "demos": run.demos.n,
           "fit_seconds": model.meta.get("fit_seconds"), "fit_speed_ref": model.meta.get("fit_speed_ref"),
           "measure_seconds": rec.seconds, "values": rec.values, "versions": rec.versions, "measured": rec.measured}
    write_json(record_path(out, method, task, cell), doc)
    return doc


def cost_path(out: Path, method: str, task: str, cell: Cell) -> Path:
    return record_path(out, method, task, cell).with_suffix(".cost.json")


def estimate_cell(out: Path, method: str, task: str, cell: Cell, base: dict[str, Any] | None = None,
                  demos: int = 0) -> dict[str, Any]:
    """A cell's fit cost without the fit: seconds per iteration timed on stand-in demos of the cell's shape
    (``protocols.plan.time_fit``) times its iterations. For cells whose cost alone rules them out (a ResNet-18
    fit on these cores); the record (``<slug>.cost.json``) has no measures, and a full measurement replaces it."""
    from irlbench.protocols.plan import time_fit

    run = run_spec(method, task, cell, base, demos)
    rates = time_fit(run.fit, run.task)
    iterations = dict(run.method_config)["iterations"]
    doc = {"method": method, "task": task, "cell": cell.name, "changes": dict(cell.changes),
           "config": dict(run.method_config), "fit_key": run.fit.key, "demos": run.demos.n, "estimated": True,
           "fit_seconds": rates["fit_iter_s"] * iterations, "fit_iter_s": rates["fit_iter_s"],
           "fit_speed_ref": rates["speed_ref"], "values": {},
           "measured": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    write_json(cost_path(out, method, task, cell), doc)
    return doc


def read_cells(out: Path) -> list[dict[str, Any]]:
    """Every cell's record: a full measurement where one exists, else a cost estimate (``estimated``)."""
    root = Path(out) / "ablations" / "vision-presets"
    if not root.exists():
        return []
    full = {p: json.loads(p.read_text()) for p in sorted(root.glob("*/*/*.json")) if not p.name.endswith(".cost.json")}
    cost = [json.loads(p.read_text()) for p in sorted(root.glob("*/*/*.cost.json"))
            if p.with_name(p.name.removesuffix(".cost.json") + ".json") not in full]
    return [*full.values(), *cost]


def _f(x: Any, fmt: str = ".2f") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)


def table(cells: list[dict[str, Any]]) -> list[str]:
    order = {c.name: i for i, c in enumerate(CELLS)}
    lines = ["| task | method | cell | fit s | fit s at 573 | τ robot | separation | goal specificity | τ demos "
             "| spread | centred spread |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in sorted(cells, key=lambda c: (c["task"], METHODS.index(c["method"]), order.get(c["cell"], 99))):
        v = c["values"]
        scaled = _scaled_seconds(c)
        g = v.get("goal_specificity")
        spec = "-" if g is None else (f"{g:.2f} [{v['goal_specificity_lo']:.2f}, {v['goal_specificity_hi']:.2f}]"
                                      + (" ≈ chance" if v["goal_specificity_lo"] <= 0.5 <= v["goal_specificity_hi"]
                                         else ""))
        est = "≈ " if c.get("estimated") else ""
        lines.append(f"| {c['task']} | {c['method']} | {c['cell']}{' (cost only)' if est else ''} "
                     f"| {est}{_f(c['fit_seconds'], '.0f')} | {est}{_f(scaled, '.0f')} | {_f(v.get('tau_robot'))} "
                     f"| {_f(v.get('separation_robot'))} | {spec} "
                     f"| {_f(v.get('tau_mean'))} | {_f(v.get('spread'), '.3f')} | {_f(v.get('spread_centred'))} |")
    return lines


REFERENCE = {"encoder": "resnet18", "learning_rate": 1e-5, "weight_decay": 1e-4}
"""The reference's preset fields (``VisionConfig``'s defaults); ``image_size`` and ``iterations`` are budgets,
set by the profile, and are measured here only for what they would cost and give."""
PRESET_FIELDS = tuple(REFERENCE)
MAX_FIT_SECONDS = 300.0
"""The time a ``small`` fit may take at the notes' machine speed: fig14 at ``small`` makes 180 vision fits (3
methods x 3 tasks x 4 demo counts x 5 seeds), about 8 h on 2 workers at this bound."""
MIN_CENTRED_SPREAD = 0.1
"""Below it an embedding has collapsed (the weight-decay cell at lr 3e-4 measured 0.04, every other cell >= 0.5)."""
MAX_LOSS = 0.15
"""How much worse than the ``cpu`` preset a cell may measure (τ robot or separation, mean over the tasks) and still
count as no worse: one fit per cell, so smaller differences are within a fit's luck (UNCONFIRMED: not measured
over fit seeds)."""


def _scaled_seconds(c: dict[str, Any]) -> float | None:
    return c["fit_seconds"] * c["fit_speed_ref"] / 573.0 if c.get("fit_speed_ref") else None


COST_FIELDS = ("encoder", "image_size", "iterations")
"""What a fit's arithmetic depends on (the learning rate and weight decay do not change it)."""


def cost(cells: list[dict[str, Any]], cell: dict[str, Any]) -> float:
    """A cell's fit time at the notes' machine speed: the fastest scaled time of the cells of its method and task
    that do the same arithmetic (``COST_FIELDS``), since a slower one shared the machine with other work that its
    speed reference (taken at the fit's start) did not see."""
    same = [_scaled_seconds(c) for c in cells if c["method"] == cell["method"] and c["task"] == cell["task"]
            and all(c["config"][k] == cell["config"][k] for k in COST_FIELDS)]
    return min((x for x in same if x is not None), default=math.inf)


def distance_to_reference(config: dict[str, Any]) -> tuple[int, float]:
    """How far a preset is from the reference's: the fields that differ, then the learning rate's decades."""
    differ = sum(config[k] != v for k, v in REFERENCE.items())
    return differ, abs(math.log10(config["learning_rate"] / REFERENCE["learning_rate"]))


@dataclass(frozen=True)
class Choice:
    method: str
    cell: str | None
    """The chosen cell's name (None: no cell qualifies, not even the ``cpu`` preset)."""
    config: dict[str, Any]
    rejected: tuple[tuple[str, str], ...]
    """The cells closer to the reference than the choice, each with why it was not chosen."""
    unmeasured: tuple[str, ...]
    """Preset cells not measured on every task (not candidates)."""


def choose_preset(cells: list[dict[str, Any]], method: str, tasks: tuple[str, ...] = TASKS,
                  max_fit_seconds: float = MAX_FIT_SECONDS) -> Choice:
    """The CPU preset of ``method``: of the cells that vary only preset fields (encoder, learning rate, weight
    decay: not the budgets) and were measured on every task, the one closest to the reference
    (:func:`distance_to_reference`) whose fit stays within ``max_fit_seconds`` at the notes' machine speed
    (:func:`cost`, median over the tasks), whose embedding does not collapse (centred spread >=
    ``MIN_CENTRED_SPREAD`` on every task), and which measures no worse than the ``cpu`` preset on the robot
    (τ robot and separation, each averaged over the tasks, at most ``MAX_LOSS`` below)."""
    by_cell: dict[str, dict[str, dict[str, Any]]] = {}
    for c in cells:
        if c["method"] == method and c["task"] in tasks and set(c["changes"]) <= set(PRESET_FIELDS):
            by_cell.setdefault(c["cell"], {})[c["task"]] = c
    complete = {name: per for name, per in by_cell.items() if set(per) == set(tasks)}
    unmeasured = tuple(c.name for c in CELLS if set(dict(c.changes)) <= set(PRESET_FIELDS)
                       and c.name not in complete)
    base_name = CELLS[0].name

    def mean(per: dict[str, dict[str, Any]], key: str) -> float:
        xs = [per[t]["values"].get(key) for t in tasks]
        xs = [x for x in xs if x is not None and not math.isnan(x)]
        return float(np.mean(xs)) if xs else float("nan")

    base = complete.get(base_name)
    order = sorted(complete, key=lambda name: distance_to_reference(
        {k: next(iter(complete[name].values()))["config"][k] for k in PRESET_FIELDS}))
    rejected: list[tuple[str, str]] = []
    unfitted: list[str] = []
    for name in order:
        per = complete[name]
        seconds = float(np.median([cost(cells, per[t]) for t in tasks]))
        if any(per[t].get("estimated") for t in tasks):  # a cost estimate only: it can rule a cell out, not in
            if seconds > max_fit_seconds:
                rejected.append((name, f"fit ≈ {seconds:.0f} s > {max_fit_seconds:.0f} s (estimated from timed "
                                       f"iterations; not fitted)"))
            else:
                unfitted.append(name)
            continue
        spreads = [per[t]["values"].get("spread_centred") or 0.0 for t in tasks]
        why = []
        if seconds > max_fit_seconds:
            why.append(f"fit {seconds:.0f} s > {max_fit_seconds:.0f} s")
        if min(spreads) < MIN_CENTRED_SPREAD:
            why.append(f"embedding collapses (centred spread {min(spreads):.2f})")
        if base is not None and name != base_name:
            for key, label in (("tau_robot", "τ robot"), ("separation_robot", "separation")):
                a, b = mean(per, key), mean(base, key)
                if not a >= b - MAX_LOSS:
                    why.append(f"{label} {_f(a)} vs the cpu preset's {_f(b)}")
        if not why:
            config = {k: next(iter(per.values()))["config"][k] for k in PRESET_FIELDS}
            return Choice(method, name, config, tuple(rejected), (*unmeasured, *unfitted))
        rejected.append((name, "; ".join(why)))
    return Choice(method, None, {}, tuple(rejected), (*unmeasured, *unfitted))


def choice_lines(cells: list[dict[str, Any]]) -> list[str]:
    lines = ["## The CPU presets chosen from it", "",
             f"Rule (`choose_preset`): of the cells that change only preset fields (encoder, learning rate, weight "
             f"decay; 64 px and 1000 iterations are ``small``'s budgets) and were measured on both tasks, the one "
             f"closest to the reference (ResNet-18, lr 1e-5, wd 1e-4: fewest fields different, then the learning "
             f"rate's decades) whose fit takes at most {MAX_FIT_SECONDS:.0f} s at the notes' machine speed (the "
             f"fastest cell doing the same arithmetic, median over the tasks; fig14 at ``small`` makes 180 "
             f"vision fits, about 8 h on 2 workers at this bound), "
             f"whose embedding does not collapse (centred spread >= {MIN_CENTRED_SPREAD} on both tasks) and which "
             f"measures no worse than the ``cpu`` preset on the robot (τ robot and separation, each averaged over "
             f"the tasks, at most {MAX_LOSS} below: one fit per cell, so smaller differences are within a fit's "
             f"luck). The chosen values are the ``cpu`` preset of each method (``methods/nets/encoders.py``); the "
             f"``paper`` profile runs the reference's settings exactly.", "",
             "| method | chosen | encoder | lr | wd | closer to the reference, not chosen "
             "| not measured on both tasks |",
             "|---|---|---|---|---|---|---|"]
    for m in METHODS:
        ch = choose_preset(cells, m)
        rej = "; ".join(f"{n}: {why}" for n, why in ch.rejected) or "-"
        if ch.cell is None:
            lines.append(f"| {m} | none qualifies yet | | | | {rej} | {', '.join(ch.unmeasured) or '-'} |")
            continue
        c = ch.config
        lines.append(f"| {m} | {ch.cell} | {c['encoder']} | {c['learning_rate']:g} | {c['weight_decay']:g} "
                     f"| {rej} | {', '.join(ch.unmeasured) or '-'} |")
    return lines + [""]


def write_report(out: Path, folder: Path) -> Path:
    cells = read_cells(out)
    folder.mkdir(parents=True, exist_ok=True)
    measured = {(c["task"], c["method"], c["cell"]) for c in cells if not c.get("estimated")}
    timed = {(c["task"], c["method"], c["cell"]) for c in cells if c.get("estimated")}
    estimated = len(timed)
    missing = [(t, m, c.name) for t in TASKS for m in METHODS for c in CELLS if (t, m, c.name) not in measured]
    lines = ["# Vision presets: a measured ablation (issue 20)", "", __doc__.split("\n\n")[1].replace("\n", " "), "",
             f"{len(measured)} of {len(TASKS) * len(METHODS) * len(CELLS)} cells measured"
             + (f", {estimated} more timed only (*cost only*: seconds per iteration timed on stand-in demos of the "
                f"cell's shape, `protocols.plan.time_fit`, times its iterations; ≈ marks the estimate)"
                if estimated else "") + " (profile `small`'s demos: the "
             "full hand-demo pool, 64 px unless the cell says otherwise; fit seed 0, one fit per cell: a cell's "
             "numbers carry that fit's luck). *fit s*: the fit's own seconds on this 2-core machine (other work "
             "beside it); *fit s at 573*: scaled to the environment notes' machine speed (573 reference updates/s, "
             "`irlbench speed`) by the speed the fit recorded. The measures are the offline check's "
             "(`irlbench.protocols.measure`): *τ robot* along the robot expert's successful episodes, "
             "*separation* of successful and failed episodes' last rewards, *goal specificity* (Reach only; 95 % "
             "Wilson interval; ≈ chance where it holds 0.5), *τ demos* on held-out hand demos, and the spreads.",
             "", *table(cells), "", *choice_lines(cells)]
    if missing:
        lines += ["Not measured yet (`python -m irlbench.tools.vision_ablation --out reports/results` resumes):", "",
                  *[f"- {t} / {m} / {c}{' (timed only)' if (t, m, c) in timed else ''}" for t, m, c in missing], ""]
    path = folder / "vision-presets.md"
    path.write_text("\n".join(lines))
    write_json(folder / "vision-presets.json", {"cells": cells, "missing": [list(x) for x in missing]})
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("reports/results"), help="results folder (records, cache)")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--tasks", default=",".join(TASKS))
    ap.add_argument("--cells", default="", help="comma-separated cell slugs (default: all), e.g. base")
    ap.add_argument("--write", type=Path, default=None, help="write the table into this folder and stop")
    ap.add_argument("--cost-only", action="store_true",
                    help="time a few fit iterations of each selected cell instead of fitting it (cells whose cost "
                         "alone rules them out); a full measurement later replaces the estimate")
    args = ap.parse_args(argv)
    if args.write is not None:
        print(f"table written to {write_report(args.out, args.write)}")
        return 0
    wanted = [c for c in CELLS if not args.cells or c.slug in args.cells.split(",")]
    if args.cost_only:
        todo = [(t, m, c) for t in args.tasks.split(",") for m in args.methods.split(",") for c in wanted
                if not record_path(args.out, m, t, c).exists() and not cost_path(args.out, m, t, c).exists()]
        for i, (task, method, cell) in enumerate(todo):
            doc = estimate_cell(args.out, method, task, cell)
            print(f"[{i + 1}/{len(todo)}] {task} {method} {cell.name}: {doc['fit_iter_s']:.2f} s per iteration, "
                  f"fit ≈ {doc['fit_seconds']:.0f} s (cost only)", flush=True)
        return 0
    todo = [(t, m, c) for t in args.tasks.split(",") for m in args.methods.split(",") for c in wanted
            if not record_path(args.out, m, t, c).exists()]
    print(f"vision presets: {len(todo)} cells to measure ({content_hash([x[2].slug for x in todo], 8)})", flush=True)
    t0 = time.perf_counter()
    for i, (task, method, cell) in enumerate(todo):
        doc = measure_cell(args.out, method, task, cell)
        el = time.perf_counter() - t0
        eta = el / (i + 1) * (len(todo) - i - 1)
        print(f"[{i + 1}/{len(todo)}] {task} {method} {cell.name}: fit {doc['fit_seconds']:.0f} s, τ robot "
              f"{_f(doc['values'].get('tau_robot'))}, goal specificity {_f(doc['values'].get('goal_specificity'))}; "
              f"elapsed {el / 60:.1f} min, ETA {eta / 60:.1f} min", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
