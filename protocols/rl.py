"""RL on a learned reward: SAC (stable-baselines3), a batched reward wrapper, and evaluation.

The policy observes the task's state; the reward model sees what it consumes (boxes, frames,
state), which the task env puts into ``info`` at step time. Evaluation follows the reference:
deterministic actions, env seed = run seed + 42, success latched over the episode, read from
``info`` at the episode's last step.

Evaluation also keeps secondary measures where a task's ``info`` has them (``SECONDARY``): the
distance to the goal and the 5 / 15 cm indicators at each episode's last step (not latched). They
are not the paper's metric; they tell methods apart at budgets that leave every success at zero.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper

from irlbench.methods.base import ObsBatch, RewardModel
from irlbench.protocols.spec import RLConfig

SECONDARY = {"distance": "final_distance", "success_05": "success_05", "success_15": "success_15"}
"""``info`` key at an episode's last step -> name of its mean in an evaluation's results."""


def _stack(infos: list[dict], key: str) -> np.ndarray | None:
    if key not in infos[0]:
        return None
    return np.stack([info[key] for info in infos])


class LearnedRewardVecEnv(VecEnvWrapper):
    """Replaces the env reward with a learned one, scoring all envs in one model call per step.

    The env's own reward stays in ``info['env_reward']``; the learned one is also written to
    ``info['learned_reward']``.
    """

    def __init__(self, venv: VecEnv, model: RewardModel):
        super().__init__(venv)
        self.model = model

    def reset(self) -> np.ndarray:
        return self.venv.reset()

    def step_wait(self):  # type: ignore[override]
        obs, env_rewards, dones, infos = self.venv.step_wait()
        states = np.array(obs, copy=True)
        for i, done in enumerate(dones):
            # CRUCIAL: an auto-reset env already returns the *next* episode's first observation;
            # the reward belongs to the terminal one (boxes/frames in info are pre-reset too).
            if done and "terminal_observation" in infos[i]:
                states[i] = infos[i]["terminal_observation"]
        batch = ObsBatch(frames=_stack(infos, "frames"), boxes=_stack(infos, "boxes"), states=states,
                         env_rewards=np.asarray(env_rewards, dtype=np.float32))
        rewards = self.model.rewards(batch).astype(np.float32)
        if rewards.shape != (self.num_envs,):
            raise RuntimeError(f"{self.model.method} returned rewards of shape {rewards.shape}, "
                               f"expected ({self.num_envs},)")
        for info, r in zip(infos, rewards):
            info["learned_reward"] = float(r)
        return obs, rewards, dones, infos


def evaluate(policy: Any, make_env: Callable[[], Any], model: RewardModel | None, episodes: int,
             seed: int) -> dict[str, float]:
    """Mean success, score, env return and learned return over ``episodes`` deterministic episodes.

    The env is reset with ``seed`` once, so every evaluation sees the same sequence of starts.
    """
    env = make_env()
    success, score, env_ret, steps_per_ep = [], [], [], []
    secondary: dict[str, list[float]] = {}
    frames, boxes, states, rews = [], [], [], []
    try:
        obs, _ = env.reset(seed=seed)
        for _ in range(episodes):
            done, ret, n = False, 0.0, 0
            info: dict = {}
            while not done:
                action, _ = policy.predict(obs, deterministic=True)
                obs, r, terminated, truncated, info = env.step(action)
                done = terminated or truncated
                ret += float(r)
                n += 1
                boxes.append(info["boxes"])
                states.append(obs)
                rews.append(r)
                if "frames" in info:
                    frames.append(info["frames"])
            success.append(float(info["success"]))
            for key, name in SECONDARY.items():
                if key in info:
                    secondary.setdefault(name, []).append(float(info[key]))
            score.append(float(info["score"]))
            env_ret.append(ret)
            steps_per_ep.append(n)
            obs, _ = env.reset()
    finally:
        env.close()
    learned = float("nan")
    if model is not None:
        batch = ObsBatch(frames=np.stack(frames) if frames else None, boxes=np.stack(boxes),
                         states=np.stack(states).astype(np.float32), env_rewards=np.asarray(rews, np.float32))
        r = model.rewards(batch)
        learned = float(np.mean([seg.sum() for seg in np.split(r, np.cumsum(steps_per_ep)[:-1])]))
    return {"success": float(np.mean(success)), "score": float(np.mean(score)),
            "env_return": float(np.mean(env_ret)), "learned_return": learned,
            **{name: float(np.mean(v)) for name, v in secondary.items() if len(v) == episodes}}


class ZeroActionPolicy:
    """Always the zero action (clipped into the action space): the arm or agent never moves on its own.

    Evaluated on a run's own evaluation episodes it gives the chance level of that run's numbers: what a
    task scores when the object starts at the goal, or drifts there, without any policy.
    """

    def __init__(self, action_space: Any):
        self.action = np.clip(np.zeros(action_space.shape, action_space.dtype), action_space.low, action_space.high)

    def predict(self, obs: Any, deterministic: bool = True) -> tuple[np.ndarray, None]:
        return self.action, None


def zero_action_evaluation(make_env: Callable[[], Any], rl: RLConfig, seed: int) -> dict[str, float]:
    """``evaluate`` of ``ZeroActionPolicy`` on the episodes a run of ``seed`` is evaluated on."""
    env = make_env()
    policy = ZeroActionPolicy(env.action_space)
    env.close()
    return evaluate(policy, make_env, None, rl.eval_episodes, seed + rl.eval_seed_offset)


class EvalCurveCallback(BaseCallback):
    """Evaluates every ``eval_every`` env steps (and before training) and keeps the curve."""

    def __init__(self, eval_fn: Callable[[], dict[str, float]], eval_every: int,
                 on_eval: Callable[[dict], None] | None = None):
        super().__init__()
        self.eval_fn, self.eval_every, self.on_eval = eval_fn, eval_every, on_eval
        self.curve: list[dict] = []
        self._next = 0

    def _evaluate(self) -> None:
        row = {"step": int(self.num_timesteps), **self.eval_fn()}
        self.curve.append(row)
        for k, v in row.items():
            if k != "step":
                self.logger.record(f"eval/{k}", v)
        if self.on_eval:
            self.on_eval(row)
        self._next = self.num_timesteps + self.eval_every

    def _on_training_start(self) -> None:
        self._evaluate()

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._evaluate()
        return True

    def _on_training_end(self) -> None:
        if not self.curve or self.curve[-1]["step"] < self.num_timesteps:
            self._evaluate()


def train_sac(make_env: Callable[[], Any], model: RewardModel, rl: RLConfig, seed: int,
              on_eval: Callable[[dict], None] | None = None,
              on_trained: Callable[[SAC], None] | None = None) -> tuple[list[dict], dict[str, float]]:
    """Train SAC on ``model``'s reward; returns the evaluation curve and timings.

    ``on_trained`` receives the trained agent (e.g. to save its actor as an expert).
    """
    t0 = time.perf_counter()
    venv = DummyVecEnv([make_env for _ in range(rl.n_envs)])
    venv.seed(seed)
    env = LearnedRewardVecEnv(venv, model)
    agent = SAC("MlpPolicy", env, learning_rate=rl.learning_rate, buffer_size=min(rl.buffer_size, rl.total_steps),
                learning_starts=rl.learning_starts, batch_size=rl.batch_size, tau=rl.tau, gamma=rl.gamma,
                train_freq=rl.train_freq, gradient_steps=rl.gradient_steps,
                policy_kwargs={"net_arch": list(rl.net_arch),
                               "optimizer_kwargs": {"fused": True} if rl.adam_fused else {}},
                seed=seed, device="cpu", verbose=0)
    eval_time = [0.0]

    def eval_fn() -> dict[str, float]:
        t = time.perf_counter()
        out = evaluate(agent, make_env, model, rl.eval_episodes, seed + rl.eval_seed_offset)
        eval_time[0] += time.perf_counter() - t
        return out

    callback = EvalCurveCallback(eval_fn, rl.eval_every, on_eval)
    agent.learn(total_timesteps=rl.total_steps, callback=callback)
    env.close()
    if on_trained:
        on_trained(agent)
    total = time.perf_counter() - t0
    return callback.curve, {"rl_s": total - eval_time[0], "eval_s": eval_time[0],
                            "env_steps_per_s": rl.total_steps / max(total - eval_time[0], 1e-9)}
