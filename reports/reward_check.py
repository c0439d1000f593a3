"""The offline reward check: how well learned rewards track progress, before any RL is spent on them.

``reward_check(["xirl", "graphirl"], "xarm/reach", "smoke", out=...)`` is a thin front on the protocol
runner: it builds a one-task protocol in memory (``irlbench.protocols.measure.reward_check_protocol``) whose
profiles are ``PROFILES``, runs it without RL — fit (or load, through the results' model cache) one reward
per method on the same demos, then the ``reward_check`` measurement of each — and writes the summary from
the measurement records. The measures (``irlbench.protocols.measure``), on data none of the rewards was
fitted on:

* **held-out demos** (fresh seeds of the same demonstrator): Kendall's τ of reward against time per demo
  (1 = the reward rises monotonically along the demo), and the reference's alignment τ (spec §8);
* **rollouts on the task's own env** (the RL embodiment, where the reward will be used): τ along successful
  scripted-expert episodes, and the gap between the reward at the end of successful episodes and at the end
  of failed ones (the expert slowed until it runs out of time; appendix Figure 12's failure).
  ``separation`` is the fraction of (success, failure) pairs whose success ends higher.

It writes ``summary.json``, ``summary.md`` and ``reward_curves.png``/``.pdf`` (every method on the same axes,
one panel per episode: a held-out demo, two successes and a failure, like appendix Figures 7–12) into
``out/reward-check/<task>/<demonstrator>/<profile>/``, beside the protocol and measurement records.

Vision methods read the task's first camera view unless ``views`` says otherwise. On xArm Reach the
egocentric ``first_person`` view, where the goal marker grows and centres as the gripper nears it,
gave XIRL a much higher τ than ``third_person`` (0.83 against 0.56 at ``small``, xarm demos).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from irlbench.protocols.records import MeasureRecord, jsonable, measurement_path
from irlbench.reports.figures import reward_curve_figure
from irlbench.tasks.errors import ConfigError, CorruptFileError, UnknownNameError

VISION = ("xirl", "tcn", "lifs")
"""The vision methods: at smoke and small they run their ``cpu`` preset (the small CNN; methods/nets/encoders.py)."""


@dataclass(frozen=True)
class CheckProfile:
    """The budgets of one reward-check profile; what each method *is* comes from its preset."""

    name: str
    """One of the protocol profiles (smoke, small, paper): the check's protocol is run at it."""
    train_demos: int | str
    """Training demos, or ``"full"`` for the task's full demo count."""
    heldout_demos: int
    """Fresh demos (seeds from ``HELDOUT_SEED``) the τ values are measured on."""
    image_size: int
    """Side of rendered frames, and the resolution of the vision methods unless ``fit`` sets one."""
    rollouts: int
    """Successful expert rollouts, and failed slowed-expert rollouts, each."""
    presets: Mapping[str, str] = field(default_factory=dict)
    """Per-method preset (default: the paper's)."""
    fit: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    """Per-method fit budgets (iterations; image_size for vision methods), as in a protocol's ``fit`` tables."""

    def budgets(self) -> dict[str, Any]:
        return {"train_demos": self.train_demos, "heldout_demos": self.heldout_demos, "image_size": self.image_size,
                "rollouts": self.rollouts, "presets": dict(self.presets),
                "fit": {m: dict(v) for m, v in self.fit.items()}}


PROFILES: dict[str, CheckProfile] = {
    "smoke": CheckProfile("smoke", train_demos=16, heldout_demos=8, image_size=32, rollouts=4,
                          presets={m: "cpu" for m in VISION},
                          fit={"graphirl": {"iterations": 2000}, **{m: {"iterations": 300} for m in VISION}}),
    "small": CheckProfile("small", train_demos=64, heldout_demos=16, image_size=64, rollouts=8,
                          presets={m: "cpu" for m in VISION}, fit={m: {"iterations": 2000} for m in VISION}),
    "paper": CheckProfile("paper", train_demos="full", heldout_demos=16, image_size=112, rollouts=16),
}


@dataclass
class CheckResult:
    """What ``reward_check`` measured and where it wrote it."""

    folder: Path
    rows: list[dict]
    figures: list[Path]

    def table(self) -> str:
        """The summary as a markdown table (what ``summary.md`` and the CLI show)."""
        lines = ["| method | τ held-out demos (mean / min) | alignment τ (§8) | τ expert rollouts | end reward success "
                 "| end reward failure | gap | separation | encoder init | fit s |",
                 "|---|---|---|---|---|---|---|---|---|---|"]
        for r in self.rows:
            lines.append(f"| {r['method']} | {_f(r['tau_demos_mean'])} / {_f(r['tau_demos_min'])} "
                         f"| {_f(r['alignment_tau'])} | {_f(r['tau_rollouts_mean'])} | {_f(r['end_success'])} "
                         f"| {_f(r['end_failure'])} | {_f(r['gap'])} | {_f(r['separation'])} "
                         f"| {r.get('encoder_init', '-')} | {_f(r.get('fit_seconds'), 0)} |")
        return "\n".join(lines)


def _f(x: Any, digits: int = 3) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def parse_overrides(flat: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """``{"xirl.iterations": 100}`` → ``{"xirl": {"iterations": 100}}`` (the CLI's ``--set``)."""
    out: dict[str, dict[str, Any]] = {}
    for key, value in flat.items():
        method, _, name = key.partition(".")
        if not method or not name:
            raise ConfigError(f"reward-check overrides are METHOD.FIELD=VALUE (e.g. xirl.iterations=100), got {key!r}")
        out.setdefault(method, {})[name] = value
    return out


def reward_check(methods: Sequence[str], task: str, profile: str | CheckProfile = "smoke", *, out: Path,
                 demonstrator: str = "", views: Sequence[str] | None = None, fit_seed: int = 0,
                 overrides: Mapping[str, Mapping[str, Any]] | None = None,
                 model_dirs: Mapping[str, Path | str] | None = None,
                 progress: Callable[[str], None] | None = None, executor: Any = None,
                 boxes: str = "oracle") -> CheckResult:
    """Fit or load each method's reward on the same demos and measure it offline (module docstring).

    Args:
        methods: method names; each is fitted (or loaded from ``out/cache/models``) once.
        task: task spec, e.g. ``xarm/reach``.
        profile: a name in ``PROFILES`` or a ``CheckProfile`` (whose name is one of them).
        out: the results folder (its ``cache/`` is shared with protocols).
        demonstrator: who made the demos (the task's default if empty).
        views: camera views to render for methods that read frames (default: the task's first view).
        fit_seed: the fit seed.
        overrides: per-method config overrides, applied over the preset's and the profile's.
        model_dirs: per-method saved model folders to check instead of fitting.
        progress: called with a line of text per finished stage item.
        executor: the runner's executor (default: in this process, ``SerialExecutor``).
        boxes: the demos' box source, ``oracle`` or ``detector`` (``irlbench.tasks.detector``; hand demos only).

    Returns:
        The measured rows and the paths written.

    Raises:
        UnknownNameError: unknown method, task or profile.
        ConfigError: a method consumes an input the task does not provide, or a bad override.
    """
    # The runner fits and measures; imported here so that reading a check's records needs neither.
    from irlbench.protocols.measure import folder_digest, reward_check_protocol, reward_check_spec
    from irlbench.protocols.runner import RunSummary, SerialExecutor, measure_stage, run_protocol

    say = progress or (lambda line: None)
    out = Path(out)
    if isinstance(profile, str) and profile not in PROFILES:
        raise UnknownNameError("reward-check profile", profile, PROFILES)
    prof = PROFILES[profile] if isinstance(profile, str) else profile
    plan = reward_check_protocol(list(methods), task, prof.name, prof.budgets(), demonstrator=demonstrator,
                                 views=views, fit_seed=fit_seed, overrides={m: dict(v) for m, v in
                                                                            (overrides or {}).items()}, boxes=boxes)
    saved = {m: Path(f) for m, f in (model_dirs or {}).items()}
    unknown = sorted(set(saved) - set(methods))
    if unknown:
        raise ConfigError(f"--model for {', '.join(unknown)}, which is not among the checked methods "
                          f"{', '.join(methods)}")
    if saved:
        from irlbench.protocols.measure import saved_model_method

        for m, path in saved.items():  # a folder published under the wrong name is refused before any work
            if not path.is_dir():
                raise ConfigError(f"--model {m}={path}: {'not a folder' if path.exists() else 'no such folder'}; "
                                  "give the folder of a saved model (model.json, weights.pt)")
            found = saved_model_method(path)
            if found != m:
                raise CorruptFileError(f"--model {m}={path} holds a {found!r} model, not {m!r}; give a folder "
                                       f"saved by {m!r} (or check it as --model {found}={path})")
    fitted = [m for m in methods if m not in saved]
    executor = executor or SerialExecutor()

    def line(p) -> None:
        say(p.line())

    specs_by_method: dict[str, Any] = {}
    folder = out / plan.protocol.name / prof.name
    failures: list[tuple[str, str]] = []
    if fitted:
        summary = run_protocol(plan.protocol, prof.name, out, executor, progress=line, allow_mixed=True,
                               methods=fitted, seeds=[fit_seed], rl=False, measure=("reward_check",),
                               refit_missing=True)
        failures += summary.failures
        specs_by_method.update({m.labels["method"]: m for m in summary.measurements})
    if saved:
        model_specs = []
        for m, path in saved.items():
            model_specs.append(reward_check_spec(
                plan.task, plan.demonstrator, views=plan.views if m in plan.frame_methods else (),
                image_size=prof.image_size,
                heldout_n=prof.heldout_demos, rollouts_n=prof.rollouts,
                model={"folder": str(path.resolve()), "digest": folder_digest(path),
                       **({} if boxes == "oracle" else {"boxes": boxes, "detector": []})},
                labels={"task": plan.task, "method": m, "model": str(path)}))
        summary = RunSummary(plan.protocol.name, prof.name, folder, total=0, skipped=0, finished=0)
        folder.mkdir(parents=True, exist_ok=True)
        measure_stage(executor, model_specs, folder, out / "cache", line, summary)
        failures += summary.failures
        specs_by_method.update({m.labels["method"]: m for m in model_specs})
    if failures:
        what, err = failures[0]
        raise ConfigError(f"reward-check: {what} failed: {err}")
    records = {m: MeasureRecord.load(measurement_path(folder, "reward_check", specs_by_method[m].id))
               for m in methods}
    return write_summary(folder, records, prof, plan, out / "cache")


def write_summary(folder: Path, records: Mapping[str, MeasureRecord], prof: CheckProfile, plan: Any,
                  cache: Path) -> CheckResult:
    """``summary.json``, ``summary.md`` and the reward-curve figure of a check, from its records alone.

    ``plan``: the check's ``CheckPlan`` (task, demonstrator, views, training demos); ``cache``: where the
    fitted models are (named in the rows).
    """
    rows = []
    for m, rec in records.items():
        v = dict(rec.values)
        v.pop("episodes")
        fit = rec.spec.get("fit")
        model = rec.spec["labels"].get("model") or (str(Path(cache) / "models" / f"{m}-{fit['key']}") if fit else "")
        rows.append({"method": m, **v, "model": model, **({"config": dict(fit["config"])} if fit else {}),
                     "preset": rec.spec["labels"].get("preset", ""), "measurement": rec.id})
    first = next(iter(records.values())).values
    figures = reward_curve_figure({m: rec.values["episodes"] for m, rec in records.items()}, folder,
                                  title=f"reward along episodes: {plan.task}, {plan.demonstrator} demos, "
                                        f"profile {prof.name}")
    result = CheckResult(folder, rows, figures)
    params = next(iter(records.values())).spec["params"]
    doc = {"task": plan.task, "demonstrator": plan.demonstrator, "boxes": plan.boxes,
           "profile": dataclasses.asdict(prof),
           "views": list(plan.views), "train_demos": plan.train_demos, "heldout_seed": params["heldout_seed"],
           "rollout_seed": params["rollout_seed"], "successes": first["successes"], "failures": first["failures"],
           "rows": rows}
    (folder / "summary.json").write_text(json.dumps(doc, indent=1, default=jsonable))
    (folder / "summary.md").write_text(_markdown(result, doc))
    return result


def _markdown(result: CheckResult, doc: dict) -> str:
    prof = doc["profile"]
    return "\n".join([
        f"# Reward check: {doc['task']}, {doc['demonstrator']} demos"
        + (f" ({doc['boxes']} boxes)" if doc.get("boxes", "oracle") != "oracle" else "")
        + f", profile `{prof['name']}`", "",
        f"Fitted on {doc['train_demos']} demos (seeds 0…), measured on {prof['heldout_demos']} held-out demos "
        f"(seeds from {doc['heldout_seed']}) and on {doc['successes']} expert / {doc['failures']} slowed-expert "
        f"rollouts (env seeds from {doc['rollout_seed']}); frames: {', '.join(doc['views']) or 'none'} at "
        f"{prof['image_size']} px. Presets: "
        + ", ".join(f"{r['method']} `{r['preset'] or 'paper'}`" for r in result.rows if "config" in r) + ".", "",
        "τ: Kendall's τ of reward against time (mean over episodes). Alignment τ: spec §8 on the embeddings. "
        "Gap: mean end reward of successful minus failed rollouts; separation: fraction of (success, failure) "
        "pairs whose success ends higher.", "",
        result.table(), "",
        f"![reward curves]({result.figures[0].name})", ""])
