"""Measurements: the numbers a report shows besides the runs, each a stage of the runner with its own record.

Four kinds (``irlbench.protocols.records.MEASURE_CODE``), each planned from a protocol's runs by
:func:`plan_measurements` and computed by :func:`measure` in a worker:

* ``zero_action`` — per task and RL seed: a policy that never acts, on the episodes that seed's runs are
  evaluated on (``irlbench.protocols.rl.zero_action_evaluation``): the chance level of the runs' numbers;
* ``offline`` — per fitted reward (task, method, demo count, box source; its first fit seed): Kendall's τ
  between the reward and time on fresh successful demos (seeds from ``HELDOUT_SEED``, disjoint from training,
  in the demonstrator's domain), the embedding's relative spread (:func:`embedding_spread`) and its centred
  spread (:func:`centred_spread`); and on the robot RL trains (:func:`robot_measures`): τ along the scripted
  expert's successful episodes, the end reward of successes against slowed-expert failures, and the goal
  specificity (:func:`goal_specificity`: an episode ending at the true goal against one ending at a decoy goal
  as far from the start; 0.5 is a goal-blind reward);
* ``episodes`` — per task and method, the reward fitted on the most demos, along two successful expert
  episodes and one failed (slowed-expert) episode: the reward-curve figure (appendix Figures 7–12), kept
  as arrays so the figure is drawn without the model;
* ``reward_check`` — ``irlbench reward-check``'s measures of one reward: τ on held-out demos, the
  reference's alignment τ (spec §8), τ along expert rollouts, the end-reward gap between successful and
  failed rollouts and their separation, plus the episodes of its figure.

A measurement needs the reward model it measures; the runner skips those whose model is no longer in the
cache (unless told to fit it again), so a cleared cache never silently costs hours.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.stats import kendalltau

from irlbench.protocols.records import MeasureRecord, MeasureSpec, utc_now

if TYPE_CHECKING:
    from irlbench.methods.base import ObsBatch, RewardModel
    from irlbench.protocols.protocol import Protocol
    from irlbench.protocols.spec import RunSpec
    from irlbench.tasks.base import GoalDecoy
    from irlbench.tasks.demos import DemoSet

HELDOUT_SEED = 100_000
"""First seed of held-out demos: training demos use seeds from 0, so none of these was trained on."""
ROLLOUT_SEED = 1000
"""First env seed of the expert and slowed-expert rollouts."""
SLOW_FACTORS = (0.2, 0.1, 0.05)
"""How much the expert is slowed to make it fail (the first factor that fails on a seed is used)."""
ALIGNMENT_STRIDE = 3
"""Frame stride of the alignment τ (spec §8)."""
PROTOCOL_MEASURES = ("zero_action", "offline", "episodes")
"""What ``irlbench run`` measures after a protocol's runs (``reward_check`` is ``irlbench reward-check``'s)."""


# --- episodes on the task's env ------------------------------------------------------------------


@dataclass
class Episode:
    batch: ObsBatch
    success: bool
    label: str


class SlowedPolicy:
    """A policy whose actions are ``factor`` × another's: the same expert, moving slower (a worse demo)."""

    def __init__(self, policy, factor: float):
        self.policy, self.factor = policy, factor

    def reset(self, env) -> None:
        self.policy.reset(env)

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.factor * np.asarray(self.policy.act(obs))


def rollout(spec: str, policy, seed: int, views: tuple[str, ...] = (), image_size: int = 84, env=None) -> Episode:
    """One episode of ``policy`` on ``spec``, with the observations a reward model reads; in ``env`` when given
    (one made with these ``views`` and ``image_size``, left open: a reset on a seed starts the same episode as a
    fresh env would, ``tests/protocols/test_measure.py`` checks it), else in a fresh env."""
    from irlbench.methods.base import ObsBatch
    from irlbench.tasks import get_task

    own = env is None
    if own:
        task = get_task(spec)
        env = task.make_env(task.resolve(spec), frame_views=views, image_size=image_size)
    try:
        obs, info = env.reset(seed=seed)
        policy.reset(env.unwrapped)
        boxes, states, rews, frames = [], [], [], []
        done = False
        while not done:
            obs, r, term, trunc, info = env.step(policy.act(obs))
            done = term or trunc
            boxes.append(info["boxes"])
            states.append(obs)
            rews.append(r)
            if "frames" in info:
                frames.append(info["frames"])
    finally:
        if own:
            env.close()
    batch = ObsBatch(frames=np.stack(frames) if frames else None, boxes=np.stack(boxes),
                     states=np.stack(states).astype(np.float32), env_rewards=np.asarray(rews, np.float32))
    return Episode(batch, bool(info["success"]), "")


def _keep_last(fn):
    """Memoise ``fn``'s last call only: a worker checking several rewards on one task rolls its episodes out
    once, without keeping every task's episodes it ever made. ``fn.cache_clear()`` forgets it."""
    import functools
    import inspect

    sig = inspect.signature(fn)
    last: dict[tuple, Any] = {}

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        bound = sig.bind(*args, **kwargs)
        bound.apply_defaults()
        key = tuple(tuple(v) if isinstance(v, list) else v for v in bound.arguments.values())
        if key not in last:
            value = fn(*args, **kwargs)
            last.clear()
            last[key] = value
        return last[key]

    wrapper.cache_clear = last.clear
    return wrapper


def example_episodes(spec: str, seed: int = ROLLOUT_SEED, views: tuple[str, ...] = (), image_size: int = 84,
                     slow_factors: tuple[float, ...] = SLOW_FACTORS) -> list[Episode]:
    """Two successful expert episodes and one failed (slowed-expert) episode.

    The failure is the expert slowed down until it runs out of time before reaching the goal
    (the first factor of ``slow_factors`` that fails on some seed).
    """
    from irlbench.tasks import get_task

    task = get_task(spec)
    tspec = task.resolve(spec)
    out: list[Episode] = []
    s = seed
    while sum(e.success for e in out) < 2 and s < seed + 50:
        ep = rollout(spec, task.expert(tspec), s, views, image_size)
        if ep.success:
            ep.label = f"success {sum(e.success for e in out) + 1} (expert, seed {s})"
            out.append(ep)
        s += 1
    for factor in slow_factors:
        for s in range(seed, seed + 10):
            ep = rollout(spec, SlowedPolicy(task.expert(tspec), factor), s, views, image_size)
            if not ep.success:
                ep.label = f"failure (expert slowed ×{factor}, seed {s})"
                return [*out, ep]
    return out


class RedirectedPolicy:
    """A policy steered to ``goal``: it sees ``goal`` in the observation's ``where`` slot, while the env (its goal
    marker, boxes, reward and success) keeps the true goal. The goal-specificity check's decoy episodes."""

    def __init__(self, policy, goal: np.ndarray, where: slice):
        self.policy, self.goal, self.where = policy, np.asarray(goal, dtype=np.float64), where

    def reset(self, env) -> None:
        self.policy.reset(env)

    def act(self, obs: np.ndarray) -> np.ndarray:
        seen = np.array(obs, dtype=np.float64, copy=True)
        seen[self.where] = self.goal
        return self.policy.act(seen)


def decoy_goal(goal: np.ndarray, anchor: np.ndarray, decoy: GoalDecoy) -> np.ndarray | None:
    """The true ``goal`` turned about the ``anchor``'s start by the smallest angle (5-degree steps, either way) that
    puts it inside ``decoy``'s region and at least its ``min_separation`` from the goal: the same distance from the
    start, another place. None if no turn does."""
    goal, anchor = np.asarray(goal, dtype=np.float64), np.asarray(anchor, dtype=np.float64)
    r = goal - anchor
    low, high = np.asarray(decoy.low), np.asarray(decoy.high)
    for deg in range(5, 181, 5):
        for sign in (1, -1):
            a = np.radians(sign * deg)
            p = anchor + np.array([np.cos(a) * r[0] - np.sin(a) * r[1], np.sin(a) * r[0] + np.cos(a) * r[1]])
            if np.all(p >= low) and np.all(p <= high) and np.linalg.norm(p - goal) >= decoy.min_separation:
                return p
    return None


@_keep_last
def goal_pairs(spec: str, n: int, views: tuple[str, ...], image_size: int, seed: int = ROLLOUT_SEED
               ) -> list[tuple[Episode, Episode]]:
    """Up to ``n`` pairs of expert episodes on one env seed each: to the true goal (a success) and to a decoy goal
    as far from the start (:func:`decoy_goal`), the scene unchanged. Seeds whose decoy the expert does not reach,
    or whose true episode fails, are skipped (at most ``10 n`` seeds are tried); [] for a task without a
    ``goal_decoy``. One env serves every episode."""
    from irlbench.tasks import get_task

    task = get_task(spec)
    tspec = task.resolve(spec)
    d = task.goal_decoy
    if d is None:
        return []
    pairs: list[tuple[Episode, Episode]] = []
    env = task.make_env(tspec, frame_views=views, image_size=image_size)
    try:
        for s in range(seed, seed + 10 * n):
            if len(pairs) >= n:
                break
            obs, _ = env.reset(seed=s)
            fake = decoy_goal(obs[d.goal], obs[d.anchor], d)
            if fake is None:
                continue
            true = rollout(spec, task.expert(tspec), s, views, image_size, env=env)
            other = rollout(spec, RedirectedPolicy(task.expert(tspec), fake, d.goal), s, views, image_size, env=env)
            reached = np.linalg.norm(other.batch.states[-1][d.anchor] - fake) < d.reached
            if true.success and reached:
                true.label, other.label = f"expert to the goal (seed {s})", f"expert to a decoy goal (seed {s})"
                pairs.append((true, other))
    finally:
        env.close()
    return pairs


def goal_specificity(model: RewardModel, pairs: Sequence[tuple[Episode, Episode]]) -> dict[str, float]:
    """How often the reward at the last step of an episode that ends at the true goal beats the one of an episode
    that ends at a decoy goal as far from the start (ties count half): 0.5 is a reward blind to where the goal
    is, 1 one that always prefers the goal. With its 95 % Wilson interval over the pairs."""
    if not pairs:  # no decoy check on this task: nothing to report (not a NaN a record would carry)
        return {"goal_pairs": 0}
    wins = []
    for true, other in pairs:
        a, b = float(model.rewards(true.batch)[-1]), float(model.rewards(other.batch)[-1])
        wins.append(1.0 if a > b else 0.5 if a == b else 0.0)
    k, n = float(np.sum(wins)), len(wins)
    lo, hi = wilson_interval(k, n)
    return {"goal_specificity": k / n, "goal_pairs": n, "goal_specificity_lo": lo, "goal_specificity_hi": hi}


def wilson_interval(k: float, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval of a proportion ``k / n`` (95 % by default)."""
    if n == 0:
        return float("nan"), float("nan")
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return float(centre - half), float(centre + half)


def robot_measures(model: RewardModel, successes: Sequence[Episode], failures: Sequence[Episode],
                   pairs: Sequence[tuple[Episode, Episode]]) -> dict[str, Any]:
    """The offline check on the robot (the embodiment RL trains): τ of reward vs time along the scripted expert's
    successful episodes, the end reward of successes against failures (gap, and how often a success ends above
    a failure: ``separation``), and :func:`goal_specificity`."""
    succ_r = [model.rewards(e.batch) for e in successes]
    fail_r = [model.rewards(e.batch) for e in failures]
    succ_end = np.array([r[-1] for r in succ_r])
    fail_end = np.array([r[-1] for r in fail_r])
    nan = float("nan")
    taus = [reward_time_tau(r) for r in succ_r]
    both = len(succ_end) and len(fail_end)
    return {
        "tau_robot": float(np.nanmean(taus)) if np.isfinite(taus).any() else nan,
        "robot_successes": len(succ_r), "robot_failures": len(fail_r),
        "gap_robot": float(succ_end.mean() - fail_end.mean()) if both else nan,
        "separation_robot": float((succ_end[:, None] > fail_end[None, :]).mean()) if both else nan,
        **goal_specificity(model, pairs),
    }


@_keep_last
def rollouts(spec: str, n: int, views: tuple[str, ...], image_size: int,
             seed: int = ROLLOUT_SEED) -> tuple[list[Episode], list[Episode]]:
    """``n`` successful expert episodes and ``n`` failed slowed-expert episodes on the task's env (one env serves
    every episode)."""
    from irlbench.tasks import get_task

    task = get_task(spec)
    tspec = task.resolve(spec)
    env = task.make_env(tspec, frame_views=views, image_size=image_size)
    successes: list[Episode] = []
    failures: list[Episode] = []
    try:
        s = seed
        while len(successes) < n and s < seed + 10 * n:
            ep = rollout(spec, task.expert(tspec), s, views, image_size, env=env)
            if ep.success:
                ep.label = f"expert success (seed {s})"
                successes.append(ep)
            s += 1
        s = seed
        while len(failures) < n and s < seed + 10 * n:
            for factor in SLOW_FACTORS:  # the mildest slowdown that fails on this seed
                ep = rollout(spec, SlowedPolicy(task.expert(tspec), factor), s, views, image_size, env=env)
                if not ep.success:
                    ep.label = f"failure: expert slowed ×{factor} (seed {s})"
                    failures.append(ep)
                    break
            s += 1
    finally:
        env.close()
    return successes, failures


# --- the measures --------------------------------------------------------------------------------


def heldout_demos(spec: str, demonstrator: str, n: int, views: tuple[str, ...] = (), image_size: int = 84,
                  cache: Path | None = None, seed: int = HELDOUT_SEED) -> DemoSet:
    """``n`` fresh successful demos from ``seed`` (cached under ``cache/demos`` when a cache is given)."""
    from irlbench.tasks.demos import DemoRequest, collect_demos, load_or_collect

    req = DemoRequest(spec=spec, n=n, seed=seed, demonstrator=demonstrator, views=views, image_size=image_size)
    return load_or_collect(req, Path(cache) / "demos") if cache is not None else collect_demos(req)


def kendall_tau_on_demos(model: RewardModel, spec: str, demonstrator: str, n: int = 16, seed: int = HELDOUT_SEED,
                         views: tuple[str, ...] = (), image_size: int = 84, cache: Path | None = None,
                         boxes: Callable[[DemoSet], DemoSet] | None = None) -> dict[str, float]:
    """Kendall's τ between reward and time on ``n`` fresh successful demos (seeds disjoint from training).

    Returns ``tau_mean``, ``tau_min`` and ``n``; for a model with an embedding (``embed``) also
    ``spread``: the embedding's mean per-dimension standard deviation over all the demos' frames divided
    by its mean norm. Near 0 the embedding has collapsed to a point, and its distance-to-goal reward is
    the scale times noise (a pull-only loss such as LIFS's can do that); scale-free, so methods compare.
    """
    from irlbench.methods.base import ObsBatch

    demos = heldout_demos(spec, demonstrator, n, views, image_size, cache, seed)
    if boxes is not None:  # the box source the model was fitted on (``_boxed``)
        demos = boxes(demos)
    taus, embs = [], []
    for traj in demos:
        batch = ObsBatch.from_trajectory(traj)
        r = model.rewards(batch)
        taus.append(kendalltau(np.arange(len(r)), r).statistic)
        if hasattr(model, "embed"):
            embs.append(model.embed(batch))
    taus_arr = np.asarray(taus, dtype=float)
    out = {"tau_mean": float(np.nanmean(taus_arr)), "tau_min": float(np.nanmin(taus_arr)), "n": len(taus)}
    if embs:
        out["spread"] = embedding_spread(np.concatenate(embs))
        out["spread_centred"] = centred_spread(embs)
    return out


def embedding_spread(embs: np.ndarray) -> float:
    """Mean per-dimension standard deviation of embeddings (N, E) over their mean L2 norm (0 when all are 0)."""
    norm = float(np.linalg.norm(embs, axis=1).mean())
    return float(embs.std(0).mean() / norm) if norm > 0 else 0.0


def centred_spread(episodes: Sequence[np.ndarray]) -> float:
    """The share of the embeddings' variance, their mean removed, that lies within episodes: the mean squared
    distance of each frame's embedding from its own episode's mean over the mean squared distance from the mean
    of all frames (law of total variance: within / total, in [0, 1]).

    Near 1 the embedding moves along an episode (progress) more than it differs between episodes; near 0 it
    mostly says which episode (scene, colours) a frame is from. Unlike :func:`embedding_spread` it does not
    depend on where the embeddings sit (a common offset), only on how they vary. NaN when nothing varies.
    """
    allf = np.concatenate(episodes)
    total = float(((allf - allf.mean(0)) ** 2).sum(1).mean())
    within = float(np.mean(np.concatenate([((e - e.mean(0)) ** 2).sum(1) for e in episodes])))
    return within / total if total > 0 else float("nan")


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


def reward_measures(model: RewardModel, heldout: DemoSet, successes: Sequence[Episode],
                    failures: Sequence[Episode]) -> dict[str, Any]:
    """The reward check's numbers for one model (see the module docstring)."""
    from irlbench.methods.base import ObsBatch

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


def _curves(model: RewardModel, episodes: Iterable[Episode]) -> list[dict[str, Any]]:
    """Each episode's learned reward as a list, with its label and outcome (what a reward-curve figure draws)."""
    return [{"label": e.label, "success": e.success, "rewards": [float(v) for v in model.rewards(e.batch)]}
            for e in episodes]


# --- planning: which measurements a protocol's runs call for -------------------------------------


def _fit_params(run: RunSpec) -> dict[str, Any]:
    return {"fit_key": run.fit.key, "task": run.task}


def _box_params(run: RunSpec) -> dict[str, Any]:
    """The held-out demos' box source where it is not the recorded one (oracle measurements keep their ids)."""
    if run.demos is None or run.demos.boxes == "oracle":
        return {}
    return {"boxes": run.demos.boxes, "detector": [list(kv) for kv in run.demos.detector]}


def _boxed(demos: DemoSet, p: dict[str, Any]) -> DemoSet:
    """Held-out ``demos`` with the boxes the model was fitted on (``_box_params``)."""
    from irlbench.tasks.detector import with_boxes

    return with_boxes(demos, p.get("boxes", "oracle"), tuple((k, v) for k, v in p.get("detector", ())))


def _first_fits(runs: Iterable[RunSpec]) -> dict[tuple[str, str, int, str], RunSpec]:
    """Per (task, method, demo count, box source), the run of the lowest fit seed (runs that learn from demos)."""
    best: dict[tuple[str, str, int, str], RunSpec] = {}
    for r in runs:
        if r.demos is None:
            continue
        key = (r.task, r.method, r.demos.n, r.demos.boxes)
        if key not in best or r.fit_seed < best[key].fit_seed:
            best[key] = r
    return best


def _labels(run: RunSpec) -> dict[str, Any]:
    return {"task": run.task, "method": run.method, "demos": run.demos.n if run.demos else 0,
            "demonstrator": run.demos.demonstrator if run.demos else "", "fit_seed": run.fit_seed,
            "preset": run.preset, "boxes": run.demos.boxes if run.demos else ""}


def _reads_frames(method: str) -> bool:
    from irlbench.methods.registry import get_learner

    return "frames" in get_learner(method).consumes


def offline_spec(r: RunSpec, budgets: dict[str, int]) -> MeasureSpec:
    """The ``offline`` measurement of run ``r``'s fitted reward, at a profile's measurement ``budgets``."""
    assert r.demos is not None
    return MeasureSpec("offline", {
        **_fit_params(r), "demonstrator": r.demos.demonstrator, "views": list(r.demos.views),
        "image_size": r.demos.image_size, "heldout_demos": budgets.get("heldout_demos", 16),
        "heldout_seed": HELDOUT_SEED, "rollouts": budgets.get("rollouts", 8), "rollout_seed": ROLLOUT_SEED,
        "goal_pairs": budgets.get("goal_pairs", 16),
        "robot_views": list(r.demos.views) if _reads_frames(r.method) else [], **_box_params(r)},
        fit=r.fit.to_json(), labels=_labels(r))


def plan_measurements(proto: Protocol, profile: str, runs: Sequence[RunSpec], kinds: Iterable[str]
                      ) -> list[MeasureSpec]:
    """The measurements of ``kinds`` that ``runs`` (a protocol's finished or selected runs) call for, in order."""
    budgets = proto.profile(profile).measure
    heldout_n, rollouts_n = budgets.get("heldout_demos", 16), budgets.get("rollouts", 8)
    kinds = tuple(kinds)
    specs: list[MeasureSpec] = []
    if "zero_action" in kinds:
        seen: set[tuple[str, int]] = set()
        for r in runs:
            if (r.task, r.seed) in seen:
                continue
            seen.add((r.task, r.seed))
            specs.append(MeasureSpec("zero_action", {
                "task": r.task, "seed": r.seed, "eval_episodes": r.rl.eval_episodes,
                "eval_seed_offset": r.rl.eval_seed_offset}, labels={"task": r.task, "seed": r.seed}))
    firsts = _first_fits(runs)
    if "offline" in kinds:
        specs += [offline_spec(r, budgets) for r in firsts.values()]
    if "episodes" in kinds:
        most: dict[tuple[str, str, str], RunSpec] = {}
        for (task, method, n, boxes), r in firsts.items():
            if (task, method, boxes) not in most or n > most[(task, method, boxes)].demos.n:  # type: ignore[union-attr]
                most[(task, method, boxes)] = r
        for r in most.values():
            assert r.demos is not None
            vision = _reads_frames(r.method)
            specs.append(MeasureSpec("episodes", {
                **_fit_params(r), "views": list(r.demos.views) if vision else [],
                "image_size": r.demos.image_size if vision else 84, "rollout_seed": ROLLOUT_SEED,
                "slow_factors": list(SLOW_FACTORS)}, fit=r.fit.to_json(), labels=_labels(r)))
    if "reward_check" in kinds:
        from irlbench.tasks import get_task

        cells: dict[tuple[str, str, str], RunSpec] = {}
        for r in runs:  # every method, env_reward included: its env reward is the check's reference
            key = (r.task, r.method, r.demos.boxes if r.demos else "")
            if key not in cells or r.fit_seed < cells[key].fit_seed:
                cells[key] = r
        size = proto.profile(profile).image_size or proto.demo_image_size
        for r in cells.values():
            vision = r.demos is not None and _reads_frames(r.method)
            demonstrator = r.demos.demonstrator if r.demos else get_task(r.task).check_demonstrator(
                proto.demonstrator)
            specs.append(reward_check_spec(
                r.task, demonstrator, views=tuple(r.demos.views) if vision else (),
                image_size=r.demos.image_size if r.demos else size, heldout_n=heldout_n, rollouts_n=rollouts_n,
                model={"fit_key": r.fit.key, **_box_params(r)}, fit=r.fit.to_json(), labels=_labels(r)))
    return specs


def reward_check_spec(task: str, demonstrator: str, *, views: tuple[str, ...], image_size: int, heldout_n: int,
                      rollouts_n: int, model: dict[str, Any], fit: dict | None = None,
                      labels: dict[str, Any] | None = None) -> MeasureSpec:
    """A ``reward_check`` measurement of one reward: ``model`` is ``{"fit_key": ...}`` for a fitted one or
    ``{"folder": ..., "digest": ...}`` for a saved model folder (``folder_digest``)."""
    return MeasureSpec("reward_check", {
        **model, "task": task, "demonstrator": demonstrator, "views": list(views), "image_size": image_size,
        "heldout_demos": heldout_n, "heldout_seed": HELDOUT_SEED, "rollouts": rollouts_n,
        "rollout_seed": ROLLOUT_SEED, "slow_factors": list(SLOW_FACTORS), "alignment_stride": ALIGNMENT_STRIDE},
        fit=fit, labels=labels or {})


def folder_digest(folder: Path) -> str:
    """A hash of a saved model's files: a measurement of a changed model gets a new id."""
    import hashlib

    h = hashlib.sha256()
    for p in sorted(Path(folder).rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(folder)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()[:16]


def saved_model_method(folder: Path) -> str:
    """The method a saved model folder was saved by (its ``model.json``); CorruptFileError if it is not one."""
    from irlbench.methods.base import read_model_json

    return read_model_json(folder)["method"]


def needs_model(spec: MeasureSpec) -> bool:
    """Whether the measurement reads a fitted model from the cache (``spec.fit``)."""
    return spec.fit is not None


# --- computing one measurement (in a worker) -----------------------------------------------------


def _model(spec: MeasureSpec, cache: Path) -> RewardModel:
    from irlbench.methods.fitting import FitSpec, fit_or_load
    from irlbench.methods.registry import load_model
    from irlbench.protocols.speed import reference_speed

    if spec.fit is not None:
        return fit_or_load(FitSpec.from_json(spec.fit), cache, speed=reference_speed)
    return load_model(Path(spec.params["folder"]), method=spec.labels.get("method"))


def _values(spec: MeasureSpec, cache: Path) -> dict[str, Any]:
    p = spec.params
    if spec.kind == "zero_action":
        from irlbench.protocols.rl import zero_action_evaluation
        from irlbench.protocols.spec import RLConfig
        from irlbench.tasks import get_task

        task = get_task(p["task"])
        tspec = task.resolve(p["task"])
        rl = RLConfig(total_steps=1, eval_every=1, eval_episodes=p["eval_episodes"],
                      eval_seed_offset=p["eval_seed_offset"])
        return zero_action_evaluation(lambda: task.make_env(tspec), rl, p["seed"])
    model = _model(spec, cache)
    if spec.kind == "offline":
        out = kendall_tau_on_demos(model, p["task"], p["demonstrator"], n=p["heldout_demos"], seed=p["heldout_seed"],
                                   views=tuple(p["views"]), image_size=p["image_size"], cache=cache,
                                   boxes=lambda demos: _boxed(demos, p))
        robot_views = tuple(p["robot_views"])
        successes, failures = rollouts(p["task"], p["rollouts"], robot_views, p["image_size"], p["rollout_seed"])
        pairs = goal_pairs(p["task"], p["goal_pairs"], robot_views, p["image_size"], p["rollout_seed"])
        return {**out, **robot_measures(model, successes, failures, pairs)}
    if spec.kind == "episodes":
        eps = example_episodes(p["task"], seed=p["rollout_seed"], views=tuple(p["views"]),
                               image_size=p["image_size"], slow_factors=tuple(p["slow_factors"]))
        return {"episodes": _curves(model, eps)}
    if spec.kind == "reward_check":
        views = tuple(p["views"])
        held = _boxed(heldout_demos(p["task"], p["demonstrator"], p["heldout_demos"], views, p["image_size"], cache,
                                    p["heldout_seed"]), p)
        successes, failures = rollouts(p["task"], p["rollouts"], views, p["image_size"], p["rollout_seed"])
        from irlbench.methods.base import ObsBatch

        demo = held[0]
        first = Episode(ObsBatch.from_trajectory(demo), bool(demo.success),
                        f"held-out {demo.demonstrator} demo (seed {demo.seed})")
        meta = {k: v for k, v in model.meta.items() if isinstance(v, str | int | float | bool)}
        return {**reward_measures(model, held, successes, failures), "successes": len(successes),
                "failures": len(failures), "episodes": _curves(model, [first, *successes[:2], *failures[:1]]),
                "fit_seconds": meta.get("fit_seconds"), "encoder_init": meta.get("encoder_init", "-"), "meta": meta}
    raise ValueError(f"unknown measurement kind {spec.kind!r}")


def measure(spec: MeasureSpec, cache: Path) -> MeasureRecord:
    """Compute one measurement and return its record (the driver saves it)."""
    from irlbench.protocols.spec import versions

    t0 = time.perf_counter()
    values = _values(spec, Path(cache))
    return MeasureRecord(kind=spec.kind, id=spec.id, spec=spec.to_json(), values=values, versions=versions(),
                         measured=utc_now(), seconds=time.perf_counter() - t0)


# --- irlbench reward-check: a protocol built in memory -------------------------------------------


@dataclass(frozen=True)
class CheckPlan:
    """What ``reward_check_protocol`` built: the protocol, and the resolved task, demonstrator and views."""

    protocol: Protocol
    profile: str
    task: str
    demonstrator: str
    views: tuple[str, ...]
    fit_seed: int
    frame_methods: frozenset[str]
    """The checked methods that read frames (the others are measured without rendering)."""
    train_demos: int
    boxes: str = "oracle"
    """The demos' box source (``irlbench.tasks.detector.BOX_SOURCES``)."""


def reward_check_protocol(methods: Sequence[str], task: str, profile: str, budgets: dict[str, Any], *,
                          demonstrator: str = "", views: Sequence[str] | None = None, fit_seed: int = 0,
                          overrides: dict[str, dict[str, Any]] | None = None, boxes: str = "oracle") -> CheckPlan:
    """The protocol ``irlbench reward-check`` runs: one task, ``methods``, one profile, no RL (``boxes``: the
    demos' box source; a detector check is a protocol, and a results folder, of its own).

    Args:
        budgets: the check's budgets at ``profile``: ``train_demos`` (a count or "full"), ``heldout_demos``,
            ``image_size`` (frames rendered, and the vision methods' resolution), ``rollouts``, and per method
            ``presets`` and ``fit`` budgets.
        overrides: per-method config over the preset's (``--set``): budgets go to the profile's fit table,
            anything else to the protocol's ``method_config``, so an override always wins.

    Raises:
        UnknownNameError: unknown method or task.
        ConfigError: no method, an override for a method not checked, or anything ``parse_protocol`` and
            ``Protocol.expand`` refuse (a bad field, a task that lacks a method's input).
    """
    from irlbench.methods.registry import get_learner
    from irlbench.protocols.protocol import parse_protocol
    from irlbench.tasks import get_task
    from irlbench.tasks.errors import ConfigError

    if not methods:
        raise ConfigError("reward-check needs at least one method")
    learners = {m: get_learner(m) for m in methods}
    task_obj = get_task(task)
    spec = str(task_obj.resolve(task))
    demonstrator = task_obj.check_demonstrator(demonstrator)
    wants_frames = any("frames" in learner.consumes for learner in learners.values())
    views_t = task_obj.check_views(tuple(views) if views else (task_obj.views[0],)) if wants_frames else ()
    overrides = {m: dict(v) for m, v in (overrides or {}).items()}
    unknown = sorted(set(overrides) - set(learners))
    if unknown:
        raise ConfigError(f"overrides for {', '.join(unknown)}, which is not among the checked methods "
                          f"{', '.join(learners)}")
    size = int(budgets["image_size"])
    fit: dict[str, dict[str, Any]] = {}
    method_config: dict[str, dict[str, Any]] = {}
    for m, learner in learners.items():
        table = dict(budgets.get("fit", {}).get(m, {}))
        if "frames" in learner.consumes:
            table.setdefault("image_size", size)
        for k, v in overrides.get(m, {}).items():
            (table if k in learner.budget_fields else method_config.setdefault(m, {}))[k] = v
        if table:
            fit[m] = table
    slug = spec.replace("/", "_").replace(":", "_")
    task_obj.check_boxes(boxes, demonstrator)
    doc = {"name": f"reward-check/{slug}/{demonstrator}" + ("" if boxes == "oracle" else f"-{boxes}"), "version": 1,
           "description": f"irlbench reward-check of {', '.join(methods)} on {spec} ({demonstrator} demos)",
           "tasks": [spec], "methods": list(methods), "reward_seeds": "per_seed",
           "demos": {"demonstrator": demonstrator, "views": list(views_t), "image_size": size,
                     **({} if boxes == "oracle" else {"boxes": boxes})},
           "method_config": method_config,
           "profiles": {profile: {
               "seeds": fit_seed + 1, "demos": budgets["train_demos"], "image_size": size,
               "rl": {"total_steps": 1, "eval_every": 1, "eval_episodes": 1},  # no RL is trained
               "fit": fit, "presets": {m: p for m, p in budgets.get("presets", {}).items() if m in learners},
               "measure": {"heldout_demos": int(budgets["heldout_demos"]), "rollouts": int(budgets["rollouts"])}}}}
    proto = parse_protocol(doc, f"reward-check profile {profile!r}")
    runs = proto.expand(profile)  # a bad override or a missing input fails here, before any demo is made
    n_train = next((r.demos.n for r in runs if r.demos), 0)
    frame_methods = frozenset(m for m, learner in learners.items() if "frames" in learner.consumes)
    return CheckPlan(proto, profile, spec, demonstrator, views_t, fit_seed, frame_methods, n_train, boxes)


# --- migrating the report's old offline_check.json -----------------------------------------------


def migrate_offline_check(proto: Protocol, profile: str, folder: Path) -> list[MeasureRecord]:
    """Turn ``folder/offline_check.json`` (the τ rows older reports kept) into ``offline`` records, then delete it.

    Each row becomes the record the measurement stage would write for its fit (same id), so a later
    ``irlbench run`` skips it; its values, time stamp and fit are the row's. A row whose fit none of the
    folder's finished runs uses is refused, and nothing is written or deleted.

    Raises:
        ConfigError: a row's fit is not among the finished runs' first fits, or the file is malformed.
    """
    import json

    from irlbench.tasks.errors import ConfigError

    path = Path(folder) / "offline_check.json"
    try:
        rows = json.loads(path.read_text())["rows"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ConfigError(f"{path} is not an offline check file ({e})") from e
    finished = [r for r in proto.expand(profile) if (Path(folder) / "runs" / f"{r.run_id}.json").exists()]
    specs = {s.params["fit_key"]: s for s in plan_measurements(proto, profile, finished, ("offline",))}
    lost = [f"{r['task']} {r['method']} {r['demos']} ({r['fit_key']})" for r in rows if r["fit_key"] not in specs]
    if lost:
        raise ConfigError(f"{path}: rows whose fit is no finished run's first fit: {', '.join(lost)}; nothing "
                          "was migrated")
    records = []
    for row in rows:
        spec = specs[row["fit_key"]]
        values = {"tau_mean": row["tau_mean"], "tau_min": row["tau_min"], "n": row["n"]}
        if row.get("spread") is not None:
            values["spread"] = row["spread"]
        records.append(MeasureRecord(kind="offline", id=spec.id, spec=spec.to_json(), values=values, versions={},
                                     measured=row["measured"], seconds=None,
                                     note=f"migrated from offline_check.json (check: {row['check']})"))
    for rec in records:
        rec.save(folder)
    path.unlink()
    return records
