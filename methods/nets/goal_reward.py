"""Distance-to-goal rewards from a learned embedding, shared by GraphIRL, XIRL and TCN (spec §1.4, §1.5, §2.5).

A subclass supplies the embedding network φ and how an ``ObsBatch`` becomes its input; this base
holds the goal embedding g and the distance scale, and turns embeddings into rewards::

    r(s) = −scale · ‖φ(s) − g‖₂                                       (§1.5)
    g = mean over demos of φ(last frame)                               (§1.4)
    scale = 1 / mean over demos of ‖φ(first frame) − g‖₂

so the reward is about −1 at a typical demo start and reaches 0 at the goal.
"""

from __future__ import annotations

import dataclasses
from abc import abstractmethod
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np
import torch
from torch import nn

from irlbench.methods.base import ObsBatch, RewardModel
from irlbench.tasks.demos import Trajectory
from irlbench.tasks.errors import ConfigError, ShapeError


def goal_and_scale(first: np.ndarray | torch.Tensor, last: np.ndarray | torch.Tensor) -> tuple[torch.Tensor, float]:
    """Goal embedding and distance scale from the first- and last-frame embeddings of the demos (§1.4).

    Args:
        first: (n, E) embeddings of each demo's first frame.
        last: (n, E) embeddings of each demo's last frame.

    Returns:
        ``(g, scale)``: g (E,) float32 = mean of ``last``; scale = 1 / mean_i ‖first_i − g‖₂.

    Raises:
        ShapeError: the two arrays are not the same (n, E) shape with n >= 1.
        ConfigError: every demo starts at the goal embedding, so no scale can be set.
    """
    first = torch.as_tensor(first, dtype=torch.float32)
    last = torch.as_tensor(last, dtype=torch.float32)
    if first.ndim != 2 or first.shape != last.shape or len(first) == 0:
        raise ShapeError(f"goal_and_scale needs first- and last-frame embeddings of the same shape (n, E), "
                         f"got {tuple(first.shape)} and {tuple(last.shape)}")
    goal = last.mean(0)
    start_distance = torch.linalg.vector_norm(first - goal, dim=-1).mean().item()
    if not start_distance > 0:
        raise ConfigError("the demos' first frames embed exactly at the goal embedding, so the distance scale "
                          "1/D0 is undefined; the encoder has collapsed: train longer or check the demos")
    return goal, 1.0 / start_distance


def slice_batch(batch: ObsBatch, start: int, stop: int) -> ObsBatch:
    """Observations ``start:stop`` of a batch (fields that are None stay None)."""
    return dataclasses.replace(batch, **{f.name: None if getattr(batch, f.name) is None
                                         else getattr(batch, f.name)[start:stop]
                                         for f in dataclasses.fields(batch)})


class EmbeddingRewardModel(RewardModel):
    """A reward model r = −scale · ‖φ(obs) − g‖₂ over a torch embedding network φ.

    Subclasses implement ``build_net`` (from ``config`` and ``meta`` alone, so ``load`` can rebuild
    it) and ``preprocess`` (an ``ObsBatch`` chunk → the net's input tensor). ``embed`` and
    ``rewards`` run the net in eval mode under ``torch.no_grad`` in chunks of ``chunk_size``
    observations, so a long video or a large vec-env batch never builds one huge tensor.

    Attributes:
        net: the embedding network φ, mapping ``preprocess`` output (B, ...) to (B, E).
        goal: (E,) float32 goal embedding g.
        scale: the distance scale, 1 / D0.
        device: where the net runs.
        chunk_size: observations per forward pass at inference.
    """

    chunk_size: int = 2048

    def __init__(self, config: Any, meta: dict | None = None):
        super().__init__(config, meta)
        self.device = torch.device("cpu")
        self.net: nn.Module = self.build_net().eval()  # inference by default; fits switch it to train()
        self.goal = torch.zeros(self.embedding_size)
        self.scale = 1.0

    # --- what a subclass provides ---------------------------------------------------------------

    @property
    @abstractmethod
    def embedding_size(self) -> int:
        """E, the width of φ's output."""

    @abstractmethod
    def build_net(self) -> nn.Module:
        """The (untrained) network φ, built from ``self.config`` and ``self.meta``."""

    @abstractmethod
    def preprocess(self, batch: ObsBatch) -> torch.Tensor:
        """The network's input for a chunk of observations, as a float tensor on ``self.device``.

        Raises:
            ShapeError: the batch lacks the model's input or has the wrong shape.
        """

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """φ on a preprocessed input (B, ...) → (B, E); with gradients, in the net's current mode.

        ``fit`` calls this on training batches; override to add e.g. a normalisation of the output.
        """
        return self.net(x)

    # --- inference ------------------------------------------------------------------------------

    def to(self, device: str | torch.device) -> EmbeddingRewardModel:
        """Move the net and goal to ``device``; returns self."""
        self.device = torch.device(device)
        self.net.to(self.device)
        self.goal = self.goal.to(self.device)
        return self

    def embed(self, batch: ObsBatch) -> np.ndarray:
        """Embeddings φ(obs) of a batch.

        Args:
            batch: B observations with the fields ``preprocess`` reads.

        Returns:
            (B, E) float32.
        """
        was_training = self.net.training
        if was_training:  # toggling walks every module: about half of a small net's call at RL time
            self.net.eval()
        out = []
        try:
            with torch.inference_mode():
                for start in range(0, len(batch), self.chunk_size):
                    chunk = slice_batch(batch, start, start + self.chunk_size)
                    out.append(self.encode(self.preprocess(chunk)).float().cpu())
        finally:
            if was_training:
                self.net.train()
        if not out:
            return np.zeros((0, self.embedding_size), np.float32)
        embs = torch.cat(out).numpy()
        assert embs.shape == (len(batch), self.embedding_size), embs.shape
        return embs

    def rewards(self, batch: ObsBatch) -> np.ndarray:
        """r = −scale · ‖φ(obs) − g‖₂ (§1.5): about −1 at a demo start, 0 at the goal.

        Args:
            batch: B observations with the fields ``preprocess`` reads.

        Returns:
            (B,) float32.
        """
        embs = torch.from_numpy(self.embed(batch))
        r = (-self.scale * torch.linalg.vector_norm(embs - self.goal.cpu(), dim=-1)).numpy().astype(np.float32)
        assert r.shape == (len(batch),), r.shape
        return r

    # --- goal ----------------------------------------------------------------------------------

    def set_goal(self, demos: Iterable[Trajectory],
                 transform: Callable[[np.ndarray], np.ndarray] | None = None) -> None:
        """Set g and the scale from the demos' first and last frames (§1.4).

        Each demo is embedded whole (every frame, as the reference's ``AllSampler`` does, so a
        net with temporal context sees the same input as at training).

        Args:
            demos: the training demos.
            transform: optional per-trajectory transform of its ``boxes`` (T, N, 4) before
                embedding, e.g. GraphIRL's xArm augmentation when reproducing §9 item 10.
        """
        first, last = [], []
        for traj in demos:
            batch = ObsBatch.from_trajectory(traj)
            if transform is not None:
                batch.boxes = transform(np.asarray(traj.boxes))
            embs = self.embed(batch)
            first.append(embs[0])
            last.append(embs[-1])
        if not first:
            raise ConfigError("cannot set a goal embedding from zero demos")
        goal, self.scale = goal_and_scale(np.stack(first), np.stack(last))
        self.goal = goal.to(self.device)

    # --- persistence ----------------------------------------------------------------------------

    def tensors(self) -> dict[str, torch.Tensor]:
        """``net.<param>`` for each state-dict entry, plus ``goal`` (E,) and ``scale`` ()."""
        out = {f"net.{k}": v.detach().cpu().clone() for k, v in self.net.state_dict().items()}
        out["goal"] = self.goal.detach().cpu().clone()
        out["scale"] = torch.tensor(self.scale, dtype=torch.float64)
        return out

    def load_tensors(self, tensors: dict[str, torch.Tensor]) -> None:
        """Inverse of :meth:`tensors`; missing, extra or mis-shaped entries raise."""
        tensors = dict(tensors)
        goal, scale = tensors.pop("goal"), tensors.pop("scale")
        if tuple(goal.shape) != (self.embedding_size,):
            raise ShapeError(f"saved goal embedding has shape {tuple(goal.shape)}, "
                             f"but the model's embedding size is {self.embedding_size}")
        state = {}
        for k, v in tensors.items():
            if not k.startswith("net."):
                raise KeyError(f"unexpected entry {k!r} in the saved tensors")
            state[k.removeprefix("net.")] = v
        self.net.load_state_dict(state, strict=True)
        self.goal = goal.to(torch.float32).to(self.device)
        self.scale = float(scale)
