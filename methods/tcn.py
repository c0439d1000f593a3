"""TCN: a reward from an image encoder trained with a single-view time-contrastive loss.

Sermanet et al., "Time-Contrastive Networks: Self-Supervised Learning from Video", ICRA 2018,
arXiv:1704.06888 (https://arxiv.org/abs/1704.06888), in the single-view squared-hinge form XIRL
uses as a baseline. Implemented from ``reference/methods_and_tasks_spec.md``:

* §3.1 — windows of 40 consecutive frames (``window`` sampler), 4 videos per batch; for every frame
  t of a window, 2 positives at t ± 1 (sign at random, clamped to the window) and 2 negatives
  drawn uniformly, with replacement, among the window's frames more than 4 away; all from the
  same video. Distances d = ‖e_t − e_k‖² / τ with τ = 0.1, and
  loss = [Σ_pos d + Σ_neg max(0, 1 − d)²] / (B·T);
* §2.1 — the same ResNet-18 + Linear(512, 32) encoder as XIRL, and §2.4 its augmentations;
* §2.5 — goal embedding, distance scale and reward −scale·‖φ(I) − g‖₂ as XIRL and GraphIRL.

Defaults: Adam lr 1e-5, weight decay 1e-4, 4000 iterations, embedding 32 (§3.1).

Deviations from the reference, on purpose:

1. Random initialisation unless ``pretrained_weights`` names a local ResNet-18 file (as XIRL, deviation 1).
2. The hinge margin is the constant 1 (``MARGIN``), as in the reference, which ignores its
   ``margin`` config key (§9 item 9); there is no config field for it.
3. ``pos_radius`` > 1 draws each positive's offset uniformly from 1 … pos_radius (the reference
   uses radius 1, where this is exactly t ± 1).
4. Videos shorter than the window are an error before training starts (the reference would fail
   inside its sampler).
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
from irlbench.methods.nets.samplers import make_sampler, sample_videos
from irlbench.tasks.demos import DemoSet
from irlbench.tasks.errors import ConfigError, ShapeError

MARGIN = 1.0
"""Hinge margin on the negatives' scaled distance; hard-coded in the reference (§3.1, §9 item 9)."""


@dataclass(frozen=True)
class TCNConfig(VisionConfig):
    """TCN hyperparameters; defaults are XIRL's TCN baseline config (spec §3.1)."""

    method: ClassVar[str] = "tcn"

    num_frames: int = 40
    """Length of the window of consecutive frames sampled from each video (§3.1)."""
    iterations: int = 4000
    """Optimizer steps (§3.1)."""
    temperature: float = 0.1
    """τ dividing the squared distances (§3.1)."""
    pos_radius: int = 1
    """Positives lie within this many frames of the anchor (§3.1)."""
    neg_radius: int = 4
    """Negatives lie more than this many frames from the anchor (§3.1)."""
    num_pairs: int = 2
    """Positives, and negatives, per anchor frame (§3.1)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("pos_radius", "num_pairs"):
            if getattr(self, name) < 1:
                raise ConfigError(f"tcn {name} must be >= 1, got {getattr(self, name)}")
        if self.neg_radius < self.pos_radius:
            raise ConfigError(f"tcn neg_radius ({self.neg_radius}) must be >= pos_radius ({self.pos_radius})")
        # Every anchor needs a frame more than neg_radius away inside the window.
        if self.num_frames < self.min_window:
            raise ConfigError(f"tcn num_frames={self.num_frames} is too short a window for negatives more than "
                              f"{self.neg_radius} frames away; use num_frames >= {self.min_window} "
                              f"(2 * neg_radius + 2)")
        if not self.temperature > 0:
            raise ConfigError(f"tcn temperature must be > 0, got {self.temperature}")

    @property
    def min_window(self) -> int:
        return 2 * self.neg_radius + 2


# --- pairs and loss (§3.1) -----------------------------------------------------------------------


def sample_pairs(window: int, rng: np.random.Generator, pos_radius: int = 1, neg_radius: int = 4,
                 num_pairs: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Positive and negative frame positions for every anchor of one window.

    Args:
        window: T, the window length; needs T >= 2·neg_radius + 2.
        rng: the only source of randomness.

    Returns:
        ``(pos, neg)``, each (T, num_pairs) int64 positions in [0, T): positives at t ± (1 … pos_radius)
        clamped to the window, negatives uniform with replacement among |k − t| > neg_radius.
    """
    t = np.arange(window)[:, None]
    sign = rng.choice((-1, 1), size=(window, num_pairs))
    offset = rng.integers(1, pos_radius + 1, size=(window, num_pairs))
    pos = np.clip(t + sign * offset, 0, window - 1)
    # Negatives: the candidates of anchor t are [0, t − r) ∪ (t + r, T); draw an index into them.
    low = np.maximum(t - neg_radius, 0)  # count of candidates before the anchor
    high = np.maximum(window - 1 - neg_radius - t, 0)  # after it
    count = low + high
    if (count == 0).any():
        raise ShapeError(f"a window of {window} frames has anchors with no frame more than {neg_radius} away; "
                         f"use windows of at least {2 * neg_radius + 2} frames")
    u = np.floor(rng.random((window, num_pairs)) * count).astype(np.int64)
    neg = np.where(u < low, u, t + neg_radius + 1 + (u - low))
    return pos.astype(np.int64), neg.astype(np.int64)


def tcn_loss(embs: torch.Tensor, pos: torch.Tensor, neg: torch.Tensor, temperature: float = 0.1,
             margin: float = MARGIN) -> torch.Tensor:
    """Single-view time-contrastive loss, squared-hinge form (§3.1).

    Args:
        embs: (B, T, D) embeddings of B windows.
        pos: (B, T, P) positions of each anchor's positives in its window.
        neg: (B, T, P) positions of its negatives.
        temperature: τ dividing the squared distances.
        margin: the hinge margin on the negatives' scaled distance.

    Returns:
        [Σ_pos d + Σ_neg max(0, margin − d)²] / (B·T), with d = ‖e_t − e_k‖² / τ.
    """
    B, T, D = embs.shape
    if tuple(pos.shape[:2]) != (B, T) or pos.shape != neg.shape:
        raise ShapeError(f"tcn_loss got embeddings {tuple(embs.shape)}, so pos and neg must be ({B}, {T}, P); "
                         f"got {tuple(pos.shape)} and {tuple(neg.shape)}")

    def scaled_distance(idx: torch.Tensor) -> torch.Tensor:  # (B, T, P)
        other = torch.gather(embs, 1, idx.reshape(B, -1, 1).expand(-1, -1, D)).reshape(B, T, -1, D)
        return ((embs[:, :, None] - other) ** 2).sum(-1) / temperature

    d_pos, d_neg = scaled_distance(pos), scaled_distance(neg)
    return (d_pos.sum() + torch.relu(margin - d_neg).pow(2).sum()) / (B * T)


# --- model and learner --------------------------------------------------------------------------


class TCNModel(FrameEmbeddingModel):
    """TCN's reward: −scale · ‖φ(frame) − g‖₂ (§3.1, §2.5). Reads ``batch.frames`` (B, V, H, W, 3) uint8."""

    method = "tcn"


class TCNLearner(RewardLearner):
    """Fits a TCNModel on windows of demo videos with the time-contrastive loss, then sets its goal."""

    name = "tcn"
    consumes = frozenset({"frames"})
    config_cls = TCNConfig
    presets = vision_presets(cpu_preset(1e-5, 1e-4, (
        "the reference's optimizer on the small CNN: no setting measured gives TCN a reward that ranks the "
        "robot's progress (τ robot <= 0.09 in every cell), so the rule takes the one closest to the reference; "
        "its 1000 iterations at ``small`` are 1/4 of the reference's")))
    budget_fields = VISION_BUDGETS
    model_cls = TCNModel

    def check_demos(self, demos: DemoSet, config: TCNConfig | None = None) -> None:
        """Also raise ShapeError if a demo is shorter than the window, before any training."""
        super().check_demos(demos, config)
        config = config if config is not None else self.config_cls()
        short = [len(t) for t in demos if len(t) < config.num_frames]
        if short:
            raise ShapeError(f"tcn samples windows of {config.num_frames} consecutive frames, but {len(short)} of "
                             f"{len(demos)} demos are shorter (shortest: {min(short)} frames); lower num_frames "
                             f"(>= {config.min_window}) or use longer demos")

    def _fit(self, demos: DemoSet, config: TCNConfig, rng: np.random.Generator, log: LogFn) -> TCNModel:
        videos, meta = demo_videos(demos, config.view, self.name)  # each (L, H, W, 3) uint8
        model = TCNModel(config, meta)
        model.meta.update(init_encoder(model.net, config.encoder, config.pretrained_weights))
        dev = fit_device()
        model.to(dev).net.train()
        sampler = make_sampler("window", config.num_frames)
        optimizer = torch.optim.Adam(model.net.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay)
        B, T = config.batch_size, config.num_frames

        for step in range(1, config.iterations + 1):
            # 1. A window of T consecutive frames from each of B videos (§3.1).
            picks, idxs = sample_videos([len(v) for v in videos], B, sampler, rng)
            x = video_batch([videos[v] for v in picks], idxs, config.image_size, rng, config.augmentations,
                            config.crop_scale, device=dev)  # (B, T, 3, S, S), one augmentation per video (§2.4)
            # 2. Positives and negatives of every anchor, inside its own window.
            pairs = [sample_pairs(T, rng, config.pos_radius, config.neg_radius, config.num_pairs) for _ in range(B)]
            pos = torch.from_numpy(np.stack([p for p, _ in pairs])).to(dev)
            neg = torch.from_numpy(np.stack([n for _, n in pairs])).to(dev)
            # 3. Embed, time-contrastive loss, one Adam step.
            embs = model.encode(x.flatten(0, 1)).reshape(B, T, -1)
            loss = tcn_loss(embs, pos, neg, config.temperature)
            adam_step(optimizer, loss, step, log, config.log_every)

        # 4. Goal embedding and distance scale from the training demos' first and last frames (§2.5).
        model.net.eval()
        model.set_goal(demos, rng if config.goal_augment else None, config.augmentations, config.crop_scale)
        return model
