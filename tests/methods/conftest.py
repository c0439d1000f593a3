"""Fixtures for the method tests: synthetic box demos built directly, without any simulator.

(One-thread torch and ``rng`` come from ``tests/conftest.py``.)

A "reach" episode has 2 objects in a fixed order, [effector, goal]. The effector's box moves
along a noisy straight path from a random start to the (static) goal box over a random length of
40–120 steps; the env reward of each step is minus the effector-to-goal distance after it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from irlbench.methods.graphirl import GraphIRLLearner, GraphIRLModel
from irlbench.tasks.demos import DemoSet, Trajectory

EFFECTOR_HALF = 0.04
GOAL_HALF = 0.08
TEST_GRAPHIRL = {"iterations": 200, "learning_rate": 1e-3, "weight_decay": 0.0, "embedding_size": 32,
                 "num_frames": 32, "batch_size": 4, "log_every": 50}
"""A tiny GraphIRL fit (under a second of CPU) that still learns the synthetic task.

The learning rate is 100x the paper's so that 200 steps suffice. Weight decay is off because Adam's L2
term at the paper's 1e-5, with that raised rate, outweighs TCC's tiny gradients at initialisation and
shrinks the net to a constant (loss stuck at Var(y) ~ 1/12); at the paper's own lr it learns.
"""


def square_boxes(centres: np.ndarray, half: float) -> np.ndarray:
    """(..., 2) centres → (..., 4) boxes (x1, y1, x2, y2)."""
    return np.concatenate([centres - half, centres + half], axis=-1)


def make_reach_trajectory(seed: int) -> Trajectory:
    """One synthetic reach episode; the same seed gives the same episode."""
    rng = np.random.default_rng(seed)
    length = int(rng.integers(40, 121))
    goal = rng.uniform(0.2, 0.8, size=2)
    start = rng.uniform(0.1, 0.9, size=2)
    while np.linalg.norm(start - goal) < 0.3:
        start = rng.uniform(0.1, 0.9, size=2)
    s = np.linspace(0.0, 1.0, length)[:, None]
    wobble = rng.normal(0.0, 0.015, size=(length, 2)) * np.sin(np.pi * s)  # zero at both ends
    path = start + (goal - start) * s + wobble  # (T, 2)
    boxes = np.stack([square_boxes(path, EFFECTOR_HALF),
                      np.broadcast_to(square_boxes(goal, GOAL_HALF), (length, 4))], axis=1).astype(np.float32)
    dist = np.linalg.norm(path - goal, axis=-1)
    return Trajectory(
        frames=np.zeros((length, 0, 8, 8, 3), np.uint8),
        boxes=boxes,
        states=np.concatenate([path, np.broadcast_to(goal, (length, 2))], axis=1).astype(np.float32),
        actions=np.diff(path, axis=0).astype(np.float32),
        env_rewards=(-dist[1:]).astype(np.float32),
        scores=np.clip(1.0 - dist / dist[0], 0.0, 1.0).astype(np.float32),
        success=True, spec="synthetic/reach", demonstrator="scripted", seed=seed)


def make_reach_demos(n: int, seed: int = 0) -> DemoSet:
    return DemoSet([make_reach_trajectory(seed + i) for i in range(n)])


@pytest.fixture(scope="session")
def reach_trajectory() -> Callable[[int], Trajectory]:
    """``make_reach_trajectory``, for tests that build their own episodes."""
    return make_reach_trajectory


@pytest.fixture(scope="session")
def graphirl_overrides() -> dict:
    """``TEST_GRAPHIRL``: config overrides for a tiny GraphIRL fit."""
    return dict(TEST_GRAPHIRL)


@pytest.fixture(scope="session")
def reach_demos() -> DemoSet:
    """16 episodes: the first 12 train, the last 4 are held out."""
    return make_reach_demos(16, seed=100)


@pytest.fixture(scope="session")
def train_demos(reach_demos: DemoSet) -> DemoSet:
    return reach_demos.split(4)[0]


@pytest.fixture(scope="session")
def heldout_demos(reach_demos: DemoSet) -> DemoSet:
    return reach_demos.split(4)[1]


@pytest.fixture(scope="session")
def fitted_graphirl(train_demos: DemoSet) -> GraphIRLModel:
    """GraphIRL fitted once per session on the training demos with the tiny test config."""
    learner = GraphIRLLearner()
    model = learner.fit(train_demos, learner.make_config(TEST_GRAPHIRL), seed=0)
    assert isinstance(model, GraphIRLModel)
    return model
