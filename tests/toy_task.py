"""A tiny pure-numpy task for testing the pipeline without a simulator.

A point moves in the unit square toward a goal; boxes are small squares around both; success
when within 0.05, latched. It follows the task contract of ``tasks/base.py`` exactly.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import TimeLimit

from irlbench.tasks.base import Task, TaskSpec
from irlbench.tasks.demos import Trajectory

HALF = 0.03


def _box(p: np.ndarray) -> np.ndarray:
    return np.array([p[0] - HALF, p[1] - HALF, p[0] + HALF, p[1] + HALF], np.float32)


class ToyReachEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self, frame_views: tuple[str, ...] = (), image_size: int = 8, step_size: float = 0.05):
        self.observation_space = gym.spaces.Box(-2, 2, (5,), np.float32)
        self.action_space = gym.spaces.Box(-1, 1, (2,), np.float32)
        self.frame_views, self.image_size, self.step_size = tuple(frame_views), image_size, step_size

    def _obs(self) -> np.ndarray:
        d = np.linalg.norm(self.pos - self.goal)
        return np.array([*self.pos, *self.goal, d], np.float32)

    def _info(self, r: float) -> dict:
        info = {"success": self.latched, "is_success": self.latched, "score": float(self.latched),
                "env_reward": r, "boxes": np.stack([_box(self.pos), _box(self.goal)]),
                "distance": float(np.linalg.norm(self.pos - self.goal))}
        if self.frame_views:
            img = np.zeros((len(self.frame_views), self.image_size, self.image_size, 3), np.uint8)
            i, j = (np.clip(self.pos, 0, 0.999) * self.image_size).astype(int)
            img[:, j, i] = 255
            info["frames"] = img
        return info

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos = self.np_random.uniform(0.1, 0.3, 2)
        self.goal = self.np_random.uniform(0.6, 0.9, 2)
        self.latched = False
        return self._obs(), self._info(0.0)

    def step(self, action):
        a = np.clip(np.asarray(action, np.float64), -1, 1)
        self.pos = np.clip(self.pos + self.step_size * a, 0, 1)
        d = float(np.linalg.norm(self.pos - self.goal))
        self.latched = self.latched or d < 0.05
        r = -d
        return self._obs(), r, False, False, self._info(r)


class ToyExpert:
    def __init__(self, speed: float = 1.0):
        self.speed = speed

    def reset(self, env) -> None:
        pass

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.clip(self.speed * (obs[2:4] - obs[0:2]) / 0.05, -1, 1).astype(np.float32)


class ToyReachTask(Task):
    name = "toy/reach"
    embodiments = ("point", "slow")
    step_sizes = {"point": 0.05, "slow": 0.04}
    variants = ("standard",)
    demonstrators = ("scripted",)
    views = ("top",)
    objects = ("effector", "goal")
    full_demo_count = 32
    episode_steps = 25

    def gym_id(self, spec: TaskSpec) -> str:
        return "irlbench/ToyReach-v0"

    def make_env(self, spec, *, frame_views=(), image_size=8, **kwargs):
        step = self.step_sizes[spec.embodiment] if spec is not None else 0.05
        return TimeLimit(ToyReachEnv(frame_views, image_size, step), self.episode_steps)

    def expert(self, spec):
        return ToyExpert()

    def record_demo(self, spec, demonstrator, seed, *, views=(), image_size=8):
        env = self.make_env(spec, frame_views=views, image_size=image_size)
        rng = np.random.default_rng(seed)
        expert = ToyExpert(speed=float(rng.uniform(0.3, 1.0)))
        obs, info = env.reset(seed=seed)
        frames, boxes, states, actions, rewards, scores = [], [info["boxes"]], [obs], [], [], [0.0]
        if views:
            frames.append(info["frames"])
        for _ in range(self.episode_steps):
            a = expert.act(obs)
            obs, r, *_, info = env.step(a)
            for seq, value in ((boxes, info["boxes"]), (states, obs), (actions, a), (rewards, r),
                               (scores, info["score"])):
                seq.append(value)
            if views:
                frames.append(info["frames"])
            if info["success"]:
                break
        T = len(boxes)
        f = np.stack(frames) if views else np.zeros((T, 0, image_size, image_size, 3), np.uint8)
        return Trajectory(frames=f, boxes=np.stack(boxes).astype(np.float32), states=np.stack(states),
                          actions=np.stack(actions).astype(np.float32), env_rewards=np.array(rewards, np.float32),
                          scores=np.array(scores, np.float32), success=bool(info["success"]), spec=str(spec),
                          demonstrator=demonstrator, seed=seed, meta={"speed": expert.speed})


def register() -> None:
    """Register the toy task (a Ray ``worker_process_setup_hook`` for tests that use Ray)."""
    import irlbench.tasks

    if "toy/reach" not in irlbench.tasks.registry:
        irlbench.tasks.registry.register("toy/reach", "tests.toy_task:ToyReachTask")


def toy_protocol(name: str, methods: list[str], *, seeds: int = 1, demos: int = 6, total_steps: int = 200,
                 eval_every: int = 100, head: str = "", tail: str = "") -> str:
    """The text of a smoke protocol on the toy task (tiny SAC, scripted demos); ``head`` goes into its
    ``[demos]`` table, ``tail`` after its tables (method_config, presets, fit budgets ...)."""
    return f"""
name = "{name}"
version = 1
tasks = ["toy/reach"]
methods = {list(methods)!r}
[demos]
demonstrator = "scripted"
{head}[profiles.smoke]
seeds = {seeds}
demos = {demos}
[profiles.smoke.rl]
total_steps = {total_steps}
eval_every = {eval_every}
eval_episodes = 2
learning_starts = 100
batch_size = 32
net_arch = [16, 16]
initial_updates = 0
{tail}""".replace("'", '"')


def tiny_graphirl(iterations: int = 20) -> str:
    """A ``toy_protocol`` tail: GraphIRL small enough to fit in a second or two."""
    return f"""
[method_config.graphirl]
embedding_size = 8
num_frames = 8
[profiles.smoke.fit.graphirl]
iterations = {iterations}
"""


def on_sb3(text: str) -> str:
    """A ``toy_protocol`` text on the sb3 engine (no JIT compile to wait for)."""
    return text.replace("initial_updates = 0", 'initial_updates = 0\nbackend = "sb3"')
