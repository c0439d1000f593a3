"""Pieces shared by the reward-learning methods: losses, frame samplers, encoders' reward heads.

* ``tcc`` — the Temporal Cycle-Consistency loss as pure functions (spec §2.2);
* ``samplers`` — frame samplers with an explicit ``np.random.Generator`` (spec §2.3);
* ``goal_reward`` — ``EmbeddingRewardModel``, the distance-to-goal reward (spec §1.4–1.5);
* ``encoders`` — the image encoders the vision methods share (the ResNet-18 trunk, and the small CNN of the smoke
  and small profiles);
* ``frames`` — frame checks, view selection, resizing and video-consistent augmentation.
"""

from irlbench.methods.nets.goal_reward import EmbeddingRewardModel, goal_and_scale
from irlbench.methods.nets.samplers import SAMPLERS, FrameSampler, make_sampler
from irlbench.methods.nets.tcc import LOSS_TYPES, SIMILARITIES, tcc_loss

__all__ = ["LOSS_TYPES", "SAMPLERS", "SIMILARITIES", "EmbeddingRewardModel", "FrameSampler", "goal_and_scale",
           "make_sampler", "tcc_loss"]
