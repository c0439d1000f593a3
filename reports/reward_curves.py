"""Learned reward along episodes (appendix Figures 7–12) and offline reward checks.

Episodes come from the task itself: successful ones from the scripted expert, a failed one
from the same expert slowed down so that it approaches the goal but runs out of time (the
failure of appendix Figure 12).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from irlbench.methods.base import ObsBatch, RewardModel
from irlbench.tasks import get_task
from irlbench.tasks.demos import DemoRequest, collect_demos
from scipy.stats import kendalltau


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


def rollout(spec: str, policy, seed: int, views: tuple[str, ...] = (), image_size: int = 84) -> Episode:
    """One episode of ``policy`` on ``spec``, with the observations a reward model reads."""
    task = get_task(spec)
    env = task.make_env(task.resolve(spec), frame_views=views, image_size=image_size)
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
    env.close()
    batch = ObsBatch(frames=np.stack(frames) if frames else None, boxes=np.stack(boxes),
                     states=np.stack(states).astype(np.float32), env_rewards=np.asarray(rews, np.float32))
    return Episode(batch, bool(info["success"]), "")


def example_episodes(spec: str, seed: int = 1000, views: tuple[str, ...] = (), image_size: int = 84,
                     slow_factors: tuple[float, ...] = (0.2, 0.1, 0.05)) -> list[Episode]:
    """Two successful expert episodes and one failed (slowed-expert) episode.

    The failure is the expert slowed down until it runs out of time before reaching the goal
    (the first factor of ``slow_factors`` that fails on some seed).
    """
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


def kendall_tau_on_demos(model: RewardModel, spec: str, demonstrator: str, n: int = 16, seed: int = 100_000,
                         views: tuple[str, ...] = (), image_size: int = 84) -> dict[str, float]:
    """Kendall's τ between reward and time on ``n`` fresh successful demos (seeds disjoint from training).

    Returns ``tau_mean``, ``tau_min`` and ``n``; for a model with an embedding (``embed``) also
    ``spread``: the embedding's mean per-dimension standard deviation over all the demos' frames divided
    by its mean norm. Near 0 the embedding has collapsed to a point, and its distance-to-goal reward is
    the scale times noise (a pull-only loss such as LIFS's can do that); scale-free, so methods compare.
    """
    demos = collect_demos(DemoRequest(spec=spec, n=n, seed=seed, demonstrator=demonstrator, views=views,
                                      image_size=image_size))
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
    return out


def embedding_spread(embs: np.ndarray) -> float:
    """Mean per-dimension standard deviation of embeddings (N, E) over their mean L2 norm (0 when all are 0)."""
    norm = float(np.linalg.norm(embs, axis=1).mean())
    return float(embs.std(0).mean() / norm) if norm > 0 else 0.0
