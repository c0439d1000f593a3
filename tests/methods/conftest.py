"""Fixtures for the method tests: synthetic box demos built directly, without any simulator.

(One-thread torch and ``rng`` come from ``tests/conftest.py``.)

The demos are the ones irlbench ships for method authors (``irlbench.methods.testing.tiny_demos``,
``reach_trajectory``): a "reach" episode has 2 objects in a fixed order, [effector, goal]; the
effector's box moves along a noisy straight path to the static goal box over 40–120 steps.
"""

from __future__ import annotations

from collections.abc import Callable

import pytest

from irlbench.methods.graphirl import GraphIRLLearner, GraphIRLModel
from irlbench.methods.testing import reach_trajectory as make_reach_trajectory
from irlbench.methods.testing import tiny_demos
from irlbench.tasks.demos import DemoSet, Trajectory

TEST_GRAPHIRL = {"iterations": 200, "learning_rate": 1e-3, "weight_decay": 0.0, "embedding_size": 32,
                 "num_frames": 32, "batch_size": 4, "log_every": 50}
"""A tiny GraphIRL fit (under a second of CPU) that still learns the synthetic task.

The learning rate is 100x the paper's so that 200 steps suffice. Weight decay is off because Adam's L2
term at the paper's 1e-5, with that raised rate, outweighs TCC's tiny gradients at initialisation and
shrinks the net to a constant (loss stuck at Var(y) ~ 1/12); at the paper's own lr it learns.
"""


def make_reach_demos(n: int, seed: int = 0) -> DemoSet:
    """``n`` box-and-state episodes: ``irlbench.methods.testing.tiny_demos("boxes", n, seed)``."""
    return tiny_demos("boxes", n, seed)


@pytest.fixture(scope="session")
def reach_trajectory() -> Callable[[int], Trajectory]:
    """``make_reach_trajectory`` (the shipped ``irlbench.methods.testing.reach_trajectory``), for tests that
    build their own episodes."""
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
