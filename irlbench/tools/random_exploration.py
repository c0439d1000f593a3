"""How often uniform-random actions ever earn a task's env reward: SAC's first ``learning_starts`` steps are such
actions, so a sparse reward they never meet gives SAC nothing to learn from until its policy stumbles on it.

    python -m irlbench.tools.random_exploration mujoco/state-pusher --episodes 2000

prints, over the episodes (env seeds 0, 1, ...; actions from ``--seed``): the share that succeed, the share with
any positive env reward, and the median over episodes of the closest the task's ``info['distance']`` came to
the goal, beside the same for the zero-action policy.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Exploration:
    spec: str
    policy: str
    episodes: int
    success: float
    rewarded: float
    """Share of episodes with a positive env reward at some step."""
    closest_median: float
    """Median over episodes of the smallest ``info['distance']`` within the episode (nan: the task logs none)."""

    def line(self) -> str:
        # none in n: the rule of three gives the 95 % upper bound 3 / n
        bound = f" (95% upper bound {3.0 / self.episodes:.4f})" if self.success == 0 else ""
        return (f"{self.spec}, {self.policy} actions, {self.episodes} episodes: success {self.success:.3f}{bound}, "
                f"any env reward {self.rewarded:.3f}, closest distance to the goal (median) {self.closest_median:.3f}")


def explore(spec: str, episodes: int, policy: str = "random", seed: int = 0) -> Exploration:
    """Roll out ``policy`` (``random``: uniform over the action box; ``zero``) for ``episodes`` episodes."""
    from irlbench.tasks import get_task
    from irlbench.tasks.errors import ConfigError

    if policy not in ("random", "zero"):
        raise ConfigError(f"unknown exploration policy {policy!r}; known: random, zero")
    if episodes < 1:
        raise ConfigError(f"--episodes must be at least 1, got {episodes}")
    task = get_task(spec)
    env = task.make_env(task.resolve(spec))
    rng = np.random.default_rng(seed)
    low, high = env.action_space.low, env.action_space.high
    success = rewarded = 0
    closest = []
    try:
        for ep in range(episodes):
            env.reset(seed=ep)
            done, won, paid, best = False, False, False, np.inf
            while not done:
                action = rng.uniform(low, high) if policy == "random" else np.zeros_like(low)
                _, r, term, trunc, info = env.step(action.astype(env.action_space.dtype))
                done = term or trunc
                won, paid = won or bool(info.get("success")), paid or float(info.get("env_reward", r)) > 0
                if "distance" in info:
                    best = min(best, float(info["distance"]))
            success, rewarded = success + won, rewarded + paid
            closest.append(best if np.isfinite(best) else np.nan)
    finally:
        env.close()
    median = float(np.nanmedian(closest)) if np.isfinite(closest).any() else float("nan")
    return Exploration(spec, policy, episodes, success / episodes, rewarded / episodes, median)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m irlbench.tools.random_exploration", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("task", help="task spec, e.g. mujoco/state-pusher")
    p.add_argument("--episodes", type=int, default=2000)
    p.add_argument("--seed", type=int, default=0, help="seed of the random actions")
    args = p.parse_args(argv)
    for policy in ("random", "zero"):
        print(explore(args.task, args.episodes, policy, args.seed).line())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
