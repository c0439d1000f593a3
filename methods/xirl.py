"""XIRL: a reward from an image encoder trained with Temporal Cycle-Consistency on demo videos.

Zakka et al., "XIRL: Cross-embodiment Inverse Reinforcement Learning", CoRL 2021,
arXiv:2106.03911 (https://arxiv.org/abs/2106.03911). Implemented from
``reference/methods_and_tasks_spec.md``:

* §2.1 — ResNet-18 trunk + Linear(512, 32) on 112×112 RGB in [0, 1], no mean/std normalisation
  (``irlbench.methods.nets.encoders``);
* §2.2 — the deterministic TCC loss, ``regression_mse``, ``l2`` similarity, softmax temperature 1.0
  (XIRL's X-MAGICAL config overrides the base 0.1, §9 item 1), shared with GraphIRL (``irlbench.methods.nets.tcc``);
* §2.3 — 40 frames per video from the ``uniform`` sampler, 4 videos per batch;
* §2.4 — random resized crop, colour jitter, grayscale, blur, one draw per video (``irlbench.methods.nets.frames``);
* §2.5 — goal embedding g, distance scale 1/D₀ and reward −scale·‖φ(I) − g‖₂, exactly as GraphIRL's
  (``irlbench.methods.nets.goal_reward``, ``FrameEmbeddingModel``).

Defaults are XIRL's X-MAGICAL pretraining config: Adam lr 1e-5, weight decay 1e-4, 4000 iterations,
embedding 32.

Deviations from the reference, on purpose:

1. **Random initialisation by default.** The reference starts from ImageNet weights, which cannot be
   downloaded here; ``pretrained_weights`` takes a local ResNet-18 state dict. Which one was used is
   recorded in the model's meta (``encoder_init``) and so in every run result.
2. **Goal from unaugmented frames** (``goal_augment=False``), as GraphIRL computes it; newer XIRL
   keeps its training augmentations there (§9 item 3): set ``goal_augment=True`` for that.
3. One camera view (``view``, an index into the demos' views); the reference reads one rendered view too.
4. Videos shorter than ``num_frames`` get repeated frame indices (``UniformSampler``), where the
   reference would index past their end. Context frames (``num_context_frames`` = 1 in the reference's
   X-MAGICAL config) are not implemented: each frame is embedded alone.
5. Resizing is antialiased bilinear, not cv2 bicubic (``irlbench.methods.nets.frames``, deviation 1).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import torch

from irlbench.methods.base import LogFn, RewardLearner, fit_device
from irlbench.methods.nets.encoders import (
    VISION_BUDGETS,
    FrameEmbeddingModel,
    VisionConfig,
    cpu_preset,
    init_encoder,
    vision_presets,
)
from irlbench.methods.nets.frames import demo_videos, video_batch
from irlbench.methods.nets.optim import adam_step
from irlbench.methods.nets.samplers import SAMPLERS, make_sampler, sample_videos
from irlbench.methods.nets.tcc import LOSS_TYPES, SIMILARITIES, tcc_loss
from irlbench.tasks.demos import DemoSet
from irlbench.tasks.errors import ConfigError


@dataclass(frozen=True)
class XIRLConfig(VisionConfig):
    """XIRL hyperparameters; defaults are XIRL's X-MAGICAL pretraining config (spec §2.1–2.4)."""

    method: ClassVar[str] = "xirl"

    num_frames: int = 40
    """Frames sampled per video for each TCC step (§2.2 table)."""
    iterations: int = 4000
    """Optimizer steps (§2.2 table)."""
    temperature: float = 1.0
    """TCC softmax temperature τ; XIRL's X-MAGICAL config sets 1.0 over the base 0.1 (§9 item 1)."""
    loss: str = "regression_mse"
    """TCC loss variant: regression_mse, regression_mse_var, regression_huber or classification (§2.2)."""
    similarity: str = "l2"
    """TCC similarity: l2 or cosine (§2.2)."""
    frame_sampler: str = "uniform"
    """How training frames are picked from each video: uniform, window or variable_strided (§2.3)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.loss not in LOSS_TYPES:
            raise ConfigError(f"unknown xirl loss {self.loss!r}; known: {', '.join(LOSS_TYPES)}")
        if self.similarity not in SIMILARITIES:
            raise ConfigError(f"unknown xirl similarity {self.similarity!r}; known: {', '.join(SIMILARITIES)}")
        trainable = sorted(set(SAMPLERS) - {"all"})
        if self.frame_sampler not in trainable:
            raise ConfigError(f"unknown xirl frame_sampler {self.frame_sampler!r}; known: {', '.join(trainable)}")
        if self.batch_size < 2 or self.num_frames < 2:
            raise ConfigError(f"xirl needs batch_size >= 2 and num_frames >= 2 for TCC, got batch_size="
                              f"{self.batch_size}, num_frames={self.num_frames}")
        if not self.temperature > 0:
            raise ConfigError(f"xirl temperature must be > 0, got {self.temperature}")


class XIRLModel(FrameEmbeddingModel):
    """XIRL's reward: −scale · ‖φ(frame) − g‖₂ (§2.5). Reads ``batch.frames`` (B, V, H, W, 3) uint8."""

    method = "xirl"


class XIRLLearner(RewardLearner):
    """Fits an XIRLModel on demo videos with TCC (§2.2), then sets its goal (§2.5)."""

    name = "xirl"
    consumes = frozenset({"frames"})
    config_cls = XIRLConfig
    presets = vision_presets(cpu_preset(1e-4, 0.0, (
        "with the reference's weight decay at this rate XIRL's embedding shrinks on Peg in Box (spread 0.001, "
        "τ on held-out demos 0.08) and measures worse on the robot; lr 1e-5 learns too little in 1000 "
        "iterations (τ robot -0.16, the mean over the two tasks)")))
    budget_fields = VISION_BUDGETS
    model_cls = XIRLModel

    def _fit(self, demos: DemoSet, config: XIRLConfig, rng: np.random.Generator, log: LogFn) -> XIRLModel:
        videos, meta = demo_videos(demos, config.view, self.name)  # each (L, H, W, 3) uint8
        model = XIRLModel(config, meta)
        model.meta.update(init_encoder(model.net, config.encoder, config.pretrained_weights))
        dev = fit_device()
        model.to(dev).net.train()
        sampler = make_sampler(config.frame_sampler, config.num_frames)
        optimizer = torch.optim.Adam(model.net.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay)
        tcc_options = dict(loss_type=config.loss, similarity=config.similarity, temperature=config.temperature,
                           normalize_embeddings=config.normalize_embeddings)
        B, T = config.batch_size, config.num_frames

        for step in range(1, config.iterations + 1):
            # 1. A batch of videos (distinct when there are enough) and sorted frames of each (§2.3).
            picks, idxs = sample_videos([len(v) for v in videos], B, sampler, rng)
            # 2. Those frames, one augmentation per video, at the method's resolution (§2.4).
            x = video_batch([videos[v] for v in picks], idxs, config.image_size, rng, config.augmentations,
                            config.crop_scale, device=dev)  # (B, T, 3, S, S)
            # 3. Embed every frame, then TCC over all ordered pairs of videos (§2.2), one Adam step.
            embs = model.encode(x.flatten(0, 1)).reshape(B, T, -1)
            loss = tcc_loss(embs, torch.from_numpy(np.stack(idxs)).to(dev),
                            torch.tensor([len(videos[v]) for v in picks], device=dev), **tcc_options)
            adam_step(optimizer, loss, step, log, config.log_every)

        # 4. Goal embedding and distance scale from the training demos' first and last frames (§2.5).
        model.net.eval()
        model.set_goal(demos, rng if config.goal_augment else None, config.augmentations, config.crop_scale)
        return model
