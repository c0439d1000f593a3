"""The offline reward check: how well learned rewards track progress, before any RL is spent on them.

``reward_check(["xirl", "graphirl"], "xarm/reach", "smoke", out=...)`` fits (or loads, through the
protocols' model cache) one reward model per method on the same demos, then measures on data none
of them was fitted on:

* **held-out demos** (fresh seeds of the same demonstrator): Kendall's τ of reward against time
  per demo (1 = the reward rises monotonically along the demo), and the reference's alignment τ
  (spec §8: every 3rd frame, nearest neighbour in every other demo's embedding, Kendall's τ of the
  matched indices, averaged over ordered pairs);
* **rollouts on the task's own env** (the RL embodiment, where the reward will be used): τ along
  successful scripted-expert episodes, and the gap between the reward at the end of successful
  episodes and at the end of failed ones, the failures being the expert slowed until it runs out
  of time before reaching the goal (``irlbench.reports.reward_curves``; appendix Figure 12's failure).
  ``separation`` is the fraction of (success, failure) pairs whose success ends higher.

It writes ``summary.json``, ``summary.md`` and ``reward_curves.png``/``.pdf`` (every method on the same
axes, one panel per episode: a held-out demo, two successes and a failure, like appendix Figures 7–12)
into ``out/reward-check/<task>/<demonstrator>/<profile>/``.

Profiles live here, in ``PROFILES``, not in a protocol TOML: a protocol fixes one demo image size
for all its profiles, while this check renders smaller frames at ``smoke`` than at ``paper``.

Vision methods read the task's first camera view unless ``views`` says otherwise. On xArm Reach the
egocentric ``first_person`` view, where the goal marker grows and centres as the gripper nears it,
gave XIRL a much higher τ than ``third_person`` (0.83 against 0.56 at ``small``, xarm demos).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from irlbench.methods.base import ObsBatch, RewardModel  # noqa: E402
from irlbench.methods.fitting import FitSpec, fit_or_load, model_folder  # noqa: E402
from irlbench.methods.registry import get_learner, load_model  # noqa: E402
from irlbench.protocols.speed import reference_speed  # noqa: E402
from irlbench.reports.figures import COLORS, save_figure  # noqa: E402
from irlbench.reports.reward_curves import Episode, SlowedPolicy, rollout  # noqa: E402
from irlbench.tasks import get_task  # noqa: E402
from irlbench.tasks.demos import (  # noqa: E402
    DemoRequest,
    DemoSelection,  # noqa: E402
    DemoSet,
    load_or_collect,
)
from irlbench.tasks.errors import ConfigError, UnknownNameError  # noqa: E402
from scipy.stats import kendalltau  # noqa: E402

HELDOUT_SEED = 100_000
"""First seed of the held-out demos (training demos use seeds from 0; the same as ``kendall_tau_on_demos``)."""
ROLLOUT_SEED = 1000
"""First env seed of the expert and slowed-expert rollouts (as ``example_episodes``)."""
SLOW_FACTORS = (0.2, 0.1, 0.05)
"""How much the expert is slowed to make it fail (the first factor that fails on a seed is used)."""
ALIGNMENT_STRIDE = 3
"""Frame stride of the alignment τ (spec §8)."""

_VISION = {"encoder": "small_cnn", "learning_rate": 3e-4, "weight_decay": 0.0}
"""CPU-profile settings shared by the vision methods: the small CNN, from scratch, at a 30x learning rate.

From scratch, the paper's 1e-5 learns nothing in a CPU budget; 1e-3 converges in some seeds and
stalls in others (measured on Reach, see the issue-3 report); 3e-4 was the steadier of the two.
Weight decay is off: with the raised rate, Adam's L2 term at the paper's 1e-4 outweighs the losses'
small gradients at initialisation (as for GraphIRL's test config, ``tests/methods/conftest.py``).
"""


@dataclass(frozen=True)
class CheckProfile:
    """The budgets of one reward-check profile; methods keep their paper defaults except ``fit``."""

    name: str
    train_demos: int | str
    """Training demos, or ``"full"`` for the task's full demo count."""
    heldout_demos: int
    """Fresh demos (seeds from ``HELDOUT_SEED``) the τ values are measured on."""
    image_size: int
    """Side of rendered frames, and the resolution of the vision methods unless ``fit`` sets one."""
    rollouts: int
    """Successful expert rollouts, and failed slowed-expert rollouts, each."""
    fit: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    """Per-method config overrides (budgets and the CPU encoder), as in a protocol's ``fit`` tables."""


PROFILES: dict[str, CheckProfile] = {
    "smoke": CheckProfile("smoke", train_demos=16, heldout_demos=8, image_size=32, rollouts=4, fit={
        "graphirl": {"iterations": 2000},
        "xirl": {**_VISION, "iterations": 300},
        "tcn": {**_VISION, "iterations": 300},
        "lifs": {**_VISION, "iterations": 300},
    }),
    "small": CheckProfile("small", train_demos=64, heldout_demos=16, image_size=64, rollouts=8, fit={
        "xirl": {**_VISION, "iterations": 2000},
        "tcn": {**_VISION, "iterations": 2000},
        "lifs": {**_VISION, "iterations": 2000},
    }),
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


# --- the measures --------------------------------------------------------------------------------


def reward_time_tau(rewards: np.ndarray) -> float:
    """Kendall's τ between a reward sequence and time (NaN for a constant reward)."""
    if len(rewards) < 2 or np.ptp(rewards) == 0:
        return float("nan")
    return float(kendalltau(np.arange(len(rewards)), rewards).statistic)


def alignment_tau(embeddings: Sequence[np.ndarray], stride: int = ALIGNMENT_STRIDE) -> float:
    """The reference's embedding alignment τ (spec §8), averaged over ordered pairs of videos.

    For videos i ≠ j, every ``stride``-th frame of i is matched to its nearest frame (squared
    Euclidean) among every ``stride``-th frame of j; τ is Kendall's between 0 … n−1 and the matches.
    """
    taus = []
    subs = [np.asarray(e, dtype=np.float64)[::stride] for e in embeddings]
    for i, a in enumerate(subs):
        for j, b in enumerate(subs):
            if i == j or len(a) < 2:
                continue
            nearest = ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1).argmin(1)
            if np.ptp(nearest) > 0:
                taus.append(kendalltau(np.arange(len(a)), nearest).statistic)
    return float(np.nanmean(taus)) if taus else float("nan")


def rollouts(spec: str, n: int, views: tuple[str, ...], image_size: int,
             seed: int = ROLLOUT_SEED) -> tuple[list[Episode], list[Episode]]:
    """``n`` successful expert episodes and ``n`` failed slowed-expert episodes on the task's env."""
    task = get_task(spec)
    tspec = task.resolve(spec)
    successes: list[Episode] = []
    s = seed
    while len(successes) < n and s < seed + 10 * n:
        ep = rollout(spec, task.expert(tspec), s, views, image_size)
        if ep.success:
            ep.label = f"expert success (seed {s})"
            successes.append(ep)
        s += 1
    failures: list[Episode] = []
    s = seed
    while len(failures) < n and s < seed + 10 * n:
        for factor in SLOW_FACTORS:  # the mildest slowdown that fails on this seed
            ep = rollout(spec, SlowedPolicy(task.expert(tspec), factor), s, views, image_size)
            if not ep.success:
                ep.label = f"failure: expert slowed ×{factor} (seed {s})"
                failures.append(ep)
                break
        s += 1
    return successes, failures


def measure(model: RewardModel, heldout: DemoSet, successes: Sequence[Episode],
            failures: Sequence[Episode]) -> dict[str, float]:
    """The check's numbers for one model (see the module docstring)."""
    demo_batches = [ObsBatch.from_trajectory(t) for t in heldout]
    demo_rewards = [model.rewards(b) for b in demo_batches]
    taus = np.array([reward_time_tau(r) for r in demo_rewards])
    embeddings = [model.embed(b) for b in demo_batches]
    succ_r = [model.rewards(e.batch) for e in successes]
    fail_r = [model.rewards(e.batch) for e in failures]
    succ_end = np.array([r[-1] for r in succ_r])
    fail_end = np.array([r[-1] for r in fail_r])
    nan = float("nan")
    return {
        "tau_demos_mean": float(np.nanmean(taus)) if np.isfinite(taus).any() else nan,
        "tau_demos_min": float(np.nanmin(taus)) if np.isfinite(taus).any() else nan,
        "tau_demos": [round(float(t), 4) for t in taus],
        "alignment_tau": alignment_tau(embeddings) if embeddings[0].shape[1] > 1 else nan,
        "demo_start": float(np.mean([r[0] for r in demo_rewards])),
        "demo_end": float(np.mean([r[-1] for r in demo_rewards])),
        "tau_rollouts_mean": float(np.nanmean([reward_time_tau(r) for r in succ_r])) if succ_r else nan,
        "end_success": float(succ_end.mean()) if len(succ_end) else nan,
        "end_failure": float(fail_end.mean()) if len(fail_end) else nan,
        "gap": float(succ_end.mean() - fail_end.mean()) if len(succ_end) and len(fail_end) else nan,
        "separation": float((succ_end[:, None] > fail_end[None, :]).mean()) if len(succ_end) and len(fail_end)
        else nan,
    }


# --- the check -----------------------------------------------------------------------------------


def reward_check(methods: Sequence[str], task: str, profile: str | CheckProfile = "smoke", *, out: Path,
                 demonstrator: str = "", views: Sequence[str] | None = None, fit_seed: int = 0,
                 overrides: Mapping[str, Mapping[str, Any]] | None = None,
                 model_dirs: Mapping[str, Path | str] | None = None,
                 progress: Callable[[str], None] | None = None) -> CheckResult:
    """Fit or load each method's reward on the same demos and measure it offline (module docstring).

    Args:
        methods: method names; each is fitted (or loaded from ``out/cache/models``) once.
        task: task spec, e.g. ``xarm/reach``.
        profile: a name in ``PROFILES`` or a ``CheckProfile``.
        out: the results folder (its ``cache/`` is shared with protocols).
        demonstrator: who made the demos (the task's default if empty).
        views: camera views to render for methods that read frames (default: the task's first view).
        fit_seed: the fit seed.
        overrides: per-method config overrides, applied over the profile's.
        model_dirs: per-method saved model folders to check instead of fitting.
        progress: called with a line of text at each stage.

    Returns:
        The measured rows and the paths written.

    Raises:
        UnknownNameError: unknown method, task or profile.
        ConfigError: a method consumes an input the task does not provide, or a bad override.
    """
    say = progress or (lambda msg: None)
    out = Path(out)
    cache = out / "cache"
    prof = profile if isinstance(profile, CheckProfile) else _profile(profile)
    task_obj = get_task(task)
    tspec = task_obj.resolve(task)
    spec = str(tspec)
    demonstrator = task_obj.check_demonstrator(demonstrator)
    learners = {m: get_learner(m) for m in methods}
    if not learners:
        raise ConfigError("reward-check needs at least one method")
    for m, learner in learners.items():
        missing = set(learner.consumes) - set(task_obj.inputs)
        if missing:
            raise ConfigError(f"method {m!r} consumes {sorted(missing)}, which task {spec} does not provide")
    wants_frames = any("frames" in learner.consumes for learner in learners.values())
    views = task_obj.check_views(tuple(views) if views else (task_obj.views[0],)) if wants_frames else ()
    n_train = task_obj.full_demo_count if prof.train_demos == "full" else int(prof.train_demos)
    overrides = {m: dict(v) for m, v in (overrides or {}).items()}
    unknown = sorted(set(overrides) - set(learners))
    if unknown:
        raise ConfigError(f"overrides for {', '.join(unknown)}, which is not among the checked methods "
                          f"{', '.join(learners)}")

    # 1. One reward model per method, all from the same demo seeds, through the protocols' cache.
    models: dict[str, RewardModel] = {}
    rows_meta: dict[str, dict] = {}
    for m, learner in learners.items():
        t0 = time.perf_counter()
        if model_dirs and m in model_dirs:
            say(f"loading {m} from {model_dirs[m]}")
            models[m] = load_model(Path(model_dirs[m]))
            rows_meta[m] = {"model": str(model_dirs[m])}
            continue
        config = dict(prof.fit.get(m, {}))
        if "frames" in learner.consumes:
            config.setdefault("image_size", prof.image_size)
        config.update(overrides.get(m, {}))
        learner.make_config(config)  # a bad override fails here, before any demo is made
        demos = None
        if learner.consumes:
            demos = DemoSelection(specs=(spec,), demonstrator=demonstrator, n=n_train, seed=0,
                                  views=views if "frames" in learner.consumes else (), image_size=prof.image_size)
        fit = FitSpec(method=m, config=tuple(sorted(config.items())), demos=demos, fit_seed=fit_seed,
                      code_version=learner.code_version)
        folder = model_folder(fit, cache)
        say(f"{'loading' if (folder / 'model.json').exists() else 'fitting'} {m} "
            f"({n_train} {demonstrator} demos of {spec}) -> {folder}")
        models[m] = fit_or_load(fit, cache, speed=reference_speed)
        rows_meta[m] = {"model": str(folder), "config": config,
                        "fit_seconds": models[m].meta.get("fit_seconds", time.perf_counter() - t0)}

    # 2. Held-out demos and rollouts, with frames if any method reads them.
    say(f"held-out demos: {prof.heldout_demos} {demonstrator} demos from seed {HELDOUT_SEED}")
    heldout = load_or_collect(DemoRequest(spec=spec, n=prof.heldout_demos, seed=HELDOUT_SEED,
                                          demonstrator=demonstrator, views=views, image_size=prof.image_size),
                              cache / "demos")
    say(f"rollouts: {prof.rollouts} expert successes and {prof.rollouts} slowed-expert failures")
    successes, failures = rollouts(spec, prof.rollouts, views, prof.image_size)

    # 3. Measures, figure, summary.
    rows = []
    for m, model in models.items():
        say(f"measuring {m}")
        meta = {k: v for k, v in model.meta.items() if isinstance(v, str | int | float | bool)}
        rows.append({"method": m, **measure(model, heldout, successes, failures), **rows_meta[m],
                     "encoder_init": meta.get("encoder_init", "-"), "meta": meta})
    folder = out / "reward-check" / spec.replace("/", "_").replace(":", "_") / demonstrator / prof.name
    folder.mkdir(parents=True, exist_ok=True)
    episodes = [_demo_episode(heldout[0]), *successes[:2], *failures[:1]]
    figures = reward_curve_figure(models, episodes, folder, title=f"{spec}, {demonstrator} demos, profile {prof.name}")
    result = CheckResult(folder, rows, figures)
    doc = {"task": spec, "demonstrator": demonstrator, "profile": dataclasses.asdict(prof), "views": list(views),
           "train_demos": n_train, "heldout_seed": HELDOUT_SEED, "rollout_seed": ROLLOUT_SEED,
           "successes": len(successes), "failures": len(failures), "rows": rows}
    (folder / "summary.json").write_text(json.dumps(doc, indent=1, default=_jsonable))
    (folder / "summary.md").write_text(_markdown(result, doc))
    return result


def _profile(name: str) -> CheckProfile:
    if name not in PROFILES:
        raise UnknownNameError("reward-check profile", name, PROFILES)
    return PROFILES[name]


def _demo_episode(traj) -> Episode:
    return Episode(ObsBatch.from_trajectory(traj), bool(traj.success), f"held-out {traj.demonstrator} demo "
                                                                      f"(seed {traj.seed})")


def _jsonable(x: object) -> object:
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, Path):
        return str(x)
    return str(x)


def reward_curve_figure(models: Mapping[str, RewardModel], episodes: Sequence[Episode], folder: Path,
                        title: str = "") -> list[Path]:
    """Each method's reward along each episode, every method on the same axes (appendix Figures 7–12)."""
    fig, axes = plt.subplots(1, len(episodes), figsize=(4.2 * len(episodes), 3.2), squeeze=False)
    for ax, ep in zip(axes[0], episodes):
        for method, model in models.items():
            ax.plot(np.arange(len(ep.batch)), model.rewards(ep.batch), label=method, color=COLORS.get(method))
        ax.set(title=ep.label, xlabel="step", ylabel="reward")
        ax.title.set_fontsize(9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    if title:
        fig.suptitle(f"reward along episodes: {title}", fontsize=10, y=1.03)
    return save_figure(fig, folder, "reward_curves")


def _markdown(result: CheckResult, doc: dict) -> str:
    prof = doc["profile"]
    return "\n".join([
        f"# Reward check: {doc['task']}, {doc['demonstrator']} demos, profile `{prof['name']}`", "",
        f"Fitted on {doc['train_demos']} demos (seeds 0…), measured on {prof['heldout_demos']} held-out demos "
        f"(seeds from {doc['heldout_seed']}) and on {doc['successes']} expert / {doc['failures']} slowed-expert "
        f"rollouts (env seeds from {doc['rollout_seed']}); frames: {', '.join(doc['views']) or 'none'} at "
        f"{prof['image_size']} px.", "",
        "τ: Kendall's τ of reward against time (mean over episodes). Alignment τ: spec §8 on the embeddings. "
        "Gap: mean end reward of successful minus failed rollouts; separation: fraction of (success, failure) "
        "pairs whose success ends higher.", "",
        result.table(), "",
        f"![reward curves]({result.figures[0].name})", ""])
