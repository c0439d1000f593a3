"""The environment's own reward, as a "method": the reference every learned reward is compared with.

Nothing is learned: ``fit`` returns a model whose ``rewards(batch)`` is ``batch.env_rewards``,
the reward the task itself gave for the step into each observation (the learned-reward wrapper
keeps it in ``info["env_reward"]``, spec §1.5). The model saves like any other, so protocols
treat it the same way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from irlbench.methods.base import LogFn, ObsBatch, RewardLearner, RewardModel
from irlbench.tasks.demos import DemoSet
from irlbench.tasks.errors import ShapeError


@dataclass(frozen=True)
class EnvRewardConfig:
    """No hyperparameters: the env reward is used as it is."""


class EnvRewardModel(RewardModel):
    """Returns the env reward carried by the batch."""

    method = "env_reward"

    def rewards(self, batch: ObsBatch) -> np.ndarray:
        """``batch.env_rewards`` as (B,) float32.

        Raises:
            ShapeError: the batch carries no env rewards, or they are not (B,).
        """
        r = np.asarray(batch.require("env_rewards", self.method), dtype=np.float32)
        if r.ndim != 1:
            raise ShapeError(f"env_rewards must have shape (B,), got {r.shape}")
        return r


class EnvRewardLearner(RewardLearner):
    """Consumes nothing beyond the env reward, and trains nothing."""

    name = "env_reward"
    consumes = frozenset()
    config_cls = EnvRewardConfig
    model_cls = EnvRewardModel

    def _fit(self, demos: DemoSet, config: EnvRewardConfig, rng: np.random.Generator, log: LogFn) -> EnvRewardModel:
        return EnvRewardModel(config)
