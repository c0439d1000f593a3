"""GraphIRL: a reward from an object-centric graph encoder trained with TCC.

Kumar et al., "Graph Inverse Reinforcement Learning from Diverse Videos", CoRL 2022,
arXiv:2207.14299 (https://arxiv.org/abs/2207.14299). Implemented from
``reference/methods_and_tasks_spec.md``:

* §1.1 — per-frame object boxes → node features (4 box coordinates + the N centroid distances),
  and the xArm box augmentation (vertical flip, scalar shift);
* §1.2 — the Spatial Interaction Encoder (self, relation and affector residual blocks, mean readout);
* §1.3, §2.2 — training with the deterministic TCC loss (``irlbench.methods.nets.tcc``), Adam;
* §1.4, §1.5 — goal embedding g, distance scale, and reward −scale·‖φ(s) − g‖₂
  (``irlbench.methods.nets.goal_reward``).

Defaults are the paper's Table 3 (appendix): 90 frames, batch 2, lr 1e-5, weight decay 1e-5,
12000 iterations, embedding 128, temperature 0.1. The released code does not ship these values,
nor its TCC options; we use XIRL's X-MAGICAL choices (deterministic, ``regression_mse``, ``l2``).

Deviations from the reference code, on purpose:

1. **One self block per object.** The reference's X-MAGICAL model shares one self block among
   the three debris, and its xArm models feed the *puck* features to the goal's self block
   (§9 item 6, a bug). Here object i's self block reads object i.
2. **Goal from unaugmented boxes** (``goal_augment=False``). The reference computes the xArm goal
   embedding and distance scale on randomly flipped and shifted boxes (§9 item 10); set
   ``goal_augment=True`` to reproduce that.
3. **``normalize_embeddings`` is honoured** (the reference accepts and ignores it); the default,
   False, is what the reference does.
4. **Augmentation in normalised coordinates.** The reference scales boxes to a 224×224 canvas,
   transforms and divides back; doing it on [0, 1] coordinates is the same up to rounding.
5. ``centroid_distances=True`` everywhere by default; the reference's X-MAGICAL loader uses the
   4 coordinates only (set it False there). No history frames (the reference's H = 1 default).
6. ``iterations`` counts optimizer steps (the reference's ``src/train_reward.py`` counts epochs, §1.3).
7. Videos shorter than ``num_frames`` get repeated frame indices (``UniformSampler``), where the
   reference would index past their end.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from irlbench.methods.base import PAPER, LogFn, ObsBatch, Preset, RewardLearner, check_config_types, fit_device
from irlbench.methods.nets.goal_reward import EmbeddingRewardModel
from irlbench.methods.nets.optim import adam_step
from irlbench.methods.nets.samplers import SAMPLERS, make_sampler, sample_videos
from irlbench.methods.nets.tcc import LOSS_TYPES, SIMILARITIES, tcc_loss
from irlbench.tasks.demos import DemoSet
from irlbench.tasks.errors import ConfigError, CorruptFileError, ShapeError

# xArm box augmentation (§1.1): drawn once per sampled video, applied to all its frames.
FLIP_PROB = 0.3
SHIFT_PROB = 0.7
SHIFT_RANGE = (-0.4, 0.2)


@dataclass(frozen=True)
class GraphIRLConfig:
    """GraphIRL hyperparameters; defaults are the paper's Table 3 (and §1.1–1.3 for the rest)."""

    num_frames: int = 90
    """Frames sampled per video for each TCC step (Table 3)."""
    batch_size: int = 2
    """Videos per TCC step; TCC compares every ordered pair, so at least 2 (Table 3)."""
    learning_rate: float = 1e-5
    """Adam learning rate (Table 3)."""
    weight_decay: float = 1e-5
    """Adam weight decay (Table 3)."""
    iterations: int = 12000
    """Optimizer steps (Table 3)."""
    embedding_size: int = 128
    """Width E of the encoder's residual blocks and of the embedding (Table 3)."""
    temperature: float = 0.1
    """TCC softmax temperature τ (Table 3)."""
    loss: str = "regression_mse"
    """TCC loss variant: regression_mse, regression_mse_var, regression_huber or classification (§2.2)."""
    similarity: str = "l2"
    """TCC similarity: l2 or cosine (§2.2)."""
    normalize_embeddings: bool = False
    """L2-normalise the embedding (then TCC does not divide similarities by E); the reference does not."""
    centroid_distances: bool = True
    """Append each object's centroid distances to the N objects to its 4 coordinates (xArm loaders, §1.1)."""
    augment: bool = True
    """xArm box augmentation at training: vertical flip p=0.3, scalar shift p=0.7 (§1.1)."""
    goal_augment: bool = False
    """Also augment the demos the goal and scale are computed on, as the reference's xArm code does (§9.10)."""
    frame_sampler: str = "uniform"
    """How training frames are picked from each video: uniform, window or variable_strided (§2.3)."""
    log_every: int = 100
    """Report ``fit/loss`` through the log callback every this many steps."""

    def __post_init__(self) -> None:
        check_config_types(self, "graphirl")  # types first: a range check must never see "abc"
        if self.loss not in LOSS_TYPES:
            raise ConfigError(f"unknown graphirl loss {self.loss!r}; known: {', '.join(LOSS_TYPES)}")
        if self.similarity not in SIMILARITIES:
            raise ConfigError(f"unknown graphirl similarity {self.similarity!r}; known: {', '.join(SIMILARITIES)}")
        trainable = sorted(set(SAMPLERS) - {"all"})
        if self.frame_sampler not in trainable:
            raise ConfigError(f"unknown graphirl frame_sampler {self.frame_sampler!r}; known: {', '.join(trainable)}")
        for name, low in (("batch_size", 2), ("num_frames", 2), ("iterations", 0), ("embedding_size", 1),
                          ("log_every", 1)):
            if getattr(self, name) < low:
                raise ConfigError(f"graphirl {name} must be >= {low}, got {getattr(self, name)}")
        for name in ("learning_rate", "temperature"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"graphirl {name} must be > 0, got {getattr(self, name)}")
        if self.weight_decay < 0:
            raise ConfigError(f"graphirl weight_decay must be >= 0, got {self.weight_decay}")


# --- graph input (§1.1) ---------------------------------------------------------------------------


def feature_dim(num_objects: int, centroid_distances: bool) -> int:
    """F, the features per object: 4 box coordinates (+ N centroid distances)."""
    return 4 + num_objects if centroid_distances else 4


def check_boxes(boxes: np.ndarray, num_objects: int) -> None:
    """Raise ShapeError unless ``boxes`` is (B, num_objects, 4)."""
    if boxes.ndim != 3 or boxes.shape[1:] != (num_objects, 4):
        raise ShapeError(f"graphirl expects boxes of shape (B, {num_objects}, 4) — {num_objects} objects in the "
                         f"task's order, (x1, y1, x2, y2) each — got {tuple(boxes.shape)}; score observations "
                         "of the task the model was fitted on")


def box_features(boxes: torch.Tensor, centroid_distances: bool = True) -> torch.Tensor:
    """Node features from object boxes (§1.1).

    Args:
        boxes: (..., N, 4) normalised (x1, y1, x2, y2).
        centroid_distances: append row i of the N×N centroid distance matrix to object i.

    Returns:
        (..., N, F), F = 4 + N (or 4).
    """
    if boxes.ndim < 2 or boxes.shape[-1] != 4:
        raise ShapeError(f"box_features needs boxes (..., N, 4), got {tuple(boxes.shape)}")
    if not centroid_distances:
        return boxes
    centroids = (boxes[..., :2] + boxes[..., 2:]) / 2  # (..., N, 2)
    dists = torch.linalg.vector_norm(centroids[..., :, None, :] - centroids[..., None, :, :], dim=-1)  # (..., N, N)
    return torch.cat([boxes, dists], dim=-1)


def augment_boxes(boxes: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The xArm box augmentation (§1.1): one random transform applied to every frame of a video.

    Vertical flip with p = 0.3 (y → 1 − y, so y1 and y2 swap to keep y1 <= y2), then with
    p = 0.7 one scalar offset c ~ U[−0.4, 0.2) added to all four coordinates (x and y alike).
    Centroid distances are computed from the result, so they follow the transform.

    Args:
        boxes: (T, N, 4) one video's boxes.
        rng: source of the transform.

    Returns:
        (T, N, 4) float32, a new array.
    """
    out = np.array(boxes, dtype=np.float32, copy=True)
    if rng.random() < FLIP_PROB:
        out[..., [1, 3]] = 1.0 - out[..., [3, 1]]
    if rng.random() < SHIFT_PROB:
        out += np.float32(rng.uniform(*SHIFT_RANGE))
    return out


# --- the Spatial Interaction Encoder (§1.2) -------------------------------------------------------


class ResidualBlock(nn.Module):
    """RB(x) = L2(u) + u with u = ReLU(L1 x); no activation after the sum (§1.2)."""

    def __init__(self, in_dim: int, out_dim: int):
        super().__init__()
        self.l1 = nn.Linear(in_dim, out_dim)
        self.l2 = nn.Linear(out_dim, out_dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        u = torch.relu(self.l1(x))
        return self.l2(u) + u


class SpatialInteractionEncoder(nn.Module):
    """Graph encoder over N objects: φ = mean_i RB_aff(RB_self,i(o_i) + Σ_{j≠i} RB_rel([o_i; o_j])) (§1.2).

    Args:
        num_objects: N.
        feature_dim: F, features per object.
        embedding_size: E.
    """

    def __init__(self, num_objects: int, feature_dim: int, embedding_size: int):
        super().__init__()
        self.num_objects, self.feature_dim, self.embedding_size = num_objects, feature_dim, embedding_size
        self.self_blocks = nn.ModuleList(ResidualBlock(feature_dim, embedding_size) for _ in range(num_objects))
        self.relation = ResidualBlock(2 * feature_dim, embedding_size)  # shared by every ordered pair
        self.affector = ResidualBlock(embedding_size, embedding_size)  # shared by every node
        senders, receivers = torch.where(~torch.eye(num_objects, dtype=torch.bool))  # N(N−1) ordered pairs
        self.register_buffer("senders", senders, persistent=False)
        self.register_buffer("receivers", receivers, persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, N, F) node features → (B, E) embeddings."""
        s = torch.stack([block(x[:, i]) for i, block in enumerate(self.self_blocks)], dim=1)  # (B, N, E)
        r = self.relation(torch.cat([x[:, self.senders], x[:, self.receivers]], dim=-1))  # (B, P, E)
        # Node i sums the relations where it is the first (sender) element of the pair (§1.2 step 3).
        e = s.index_add(1, self.senders, r)  # (B, N, E)
        return self.affector(e).mean(dim=1)


class NumpyEncoder:
    """The Spatial Interaction Encoder's forward in numpy, from a snapshot of a net's weights.

    For the few observations of an RL step, where torch's per-operation overhead is most of the cost (a reward
    call on one observation: ~400 us through the torch net, ~110 us through this, one thread): the N self blocks
    run as one batched product.
    The same arithmetic in float32; products round differently, so embeddings agree with the torch forward to
    about 1e-6, not bit for bit (``tests/methods/test_graphirl.py``).
    """

    def __init__(self, net: SpatialInteractionEncoder):
        p = {k: v.detach().cpu().numpy() for k, v in net.state_dict().items()}

        def block(names: list[str]) -> tuple[np.ndarray, ...]:  # (in, out) weights, stacked over ``names``
            return tuple(np.stack([p[f"{n}.{k}"].T if k.endswith("weight") else p[f"{n}.{k}"][None] for n in names])
                         for k in ("l1.weight", "l1.bias", "l2.weight", "l2.bias"))

        self.n = net.num_objects
        self.self_blocks = block([f"self_blocks.{i}" for i in range(self.n)])  # (N, F, E), (N, 1, E), ...
        self.relation = tuple(w[0] for w in block(["relation"]))
        self.affector = tuple(w[0] for w in block(["affector"]))
        self.senders, self.receivers = net.senders.cpu().numpy(), net.receivers.cpu().numpy()
        # torch.where(~eye) lists the ordered pairs sender by sender, N - 1 each: the sum over a node's pairs
        # is a sum over one axis of the (B, N, N - 1, E) relations.
        assert (self.senders == np.repeat(np.arange(self.n), self.n - 1)).all()

    @staticmethod
    def _block(w: tuple[np.ndarray, ...], x: np.ndarray) -> np.ndarray:
        u = np.maximum(x @ w[0] + w[1], 0)
        return u @ w[2] + w[3] + u

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """(B, N, F) float32 node features -> (B, E) float32 embeddings."""
        s = self._block(self.self_blocks, x.transpose(1, 0, 2)).transpose(1, 0, 2)  # (B, N, E)
        r = self._block(self.relation, np.concatenate([x[:, self.senders], x[:, self.receivers]], axis=-1))
        e = s + r.reshape(len(x), self.n, self.n - 1, -1).sum(axis=2)
        return self._block(self.affector, e).mean(axis=1)


def box_features_np(boxes: np.ndarray, centroid_distances: bool = True) -> np.ndarray:
    """``box_features`` in numpy, for ``NumpyEncoder``: (B, N, 4) float32 -> (B, N, F) float32."""
    if not centroid_distances:
        return boxes
    centroids = (boxes[..., :2] + boxes[..., 2:]) / 2
    diff = centroids[..., :, None, :] - centroids[..., None, :, :]
    return np.concatenate([boxes, np.sqrt((diff * diff).sum(-1))], axis=-1)


# --- the reward model -----------------------------------------------------------------------------


class GraphIRLModel(EmbeddingRewardModel):
    """GraphIRL's reward: −scale · ‖φ(graph(boxes)) − g‖₂ (§1.5).

    Reads ``batch.boxes`` (B, N, 4), N objects in the task's order. ``meta`` holds ``num_objects``
    and ``feature_dim``, which with the config rebuild the encoder on load.
    """

    method = "graphirl"

    @property
    def embedding_size(self) -> int:
        return self.config.embedding_size

    @property
    def num_objects(self) -> int:
        return int(self.meta["num_objects"])

    def build_net(self) -> SpatialInteractionEncoder:
        try:
            n, f = int(self.meta["num_objects"]), int(self.meta["feature_dim"])
        except (KeyError, TypeError, ValueError) as e:
            raise CorruptFileError(f"a graphirl model needs meta num_objects and feature_dim (fit writes them to "
                                   f"model.json), got meta {self.meta}; fit the model again") from e
        if f != feature_dim(n, self.config.centroid_distances):
            raise CorruptFileError(f"graphirl meta feature_dim={f} does not match {n} objects with "
                                   f"centroid_distances={self.config.centroid_distances}; fit the model again")
        return SpatialInteractionEncoder(n, f, self.config.embedding_size)

    def preprocess(self, batch: ObsBatch) -> torch.Tensor:
        """``batch.boxes`` (B, N, 4) → node features (B, N, F) float32."""
        boxes = np.asarray(batch.require("boxes", self.method))
        check_boxes(boxes, self.num_objects)
        x = torch.as_tensor(boxes, dtype=torch.float32, device=self.device)
        return box_features(x, self.config.centroid_distances)

    NUMPY_MAX_BATCH = 64
    """``rewards`` on at most this many observations runs ``NumpyEncoder`` (an RL step's batch); larger batches
    (offline checks, goal setting, reports) and every fit run the torch net."""

    def rewards(self, batch: ObsBatch) -> np.ndarray:
        if not 0 < len(batch) <= self.NUMPY_MAX_BATCH or self.device.type != "cpu" or self.net.training:
            return super().rewards(batch)
        boxes = np.asarray(batch.require("boxes", self.method), dtype=np.float32)
        check_boxes(boxes, self.num_objects)
        z = self._numpy_encoder()(box_features_np(boxes, self.config.centroid_distances))
        if self.config.normalize_embeddings:  # as nn.functional.normalize
            z = z / np.maximum(np.sqrt((z * z).sum(-1, keepdims=True)), 1e-12)
        d = z - self.goal.numpy()
        return (-self.scale * np.sqrt((d * d).sum(-1))).astype(np.float32)

    def _numpy_encoder(self) -> NumpyEncoder:
        """The numpy snapshot of the net, taken again whenever a weight changed (an optimizer step or a load
        bumps each changed tensor's version counter)."""
        cached = getattr(self, "_numpy_cache", None)
        if cached is None or cached[0] is not self.net:
            cached = (self.net, list(self.net.parameters()), None, None)
        versions = [t._version for t in cached[1]]
        if cached[2] != versions:
            cached = (cached[0], cached[1], versions, NumpyEncoder(self.net))
        self._numpy_cache = cached
        return cached[3]

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """Node features (..., N, F) → embeddings (..., E)."""
        lead = x.shape[:-2]
        z = self.net(x.reshape(-1, *x.shape[-2:])).reshape(*lead, -1)
        if self.config.normalize_embeddings:
            z = nn.functional.normalize(z, dim=-1)
        return z


# --- the learner ----------------------------------------------------------------------------------


class GraphIRLLearner(RewardLearner):
    """Fits a GraphIRLModel on object-box demos with TCC (§1.3), then sets its goal (§1.4)."""

    name = "graphirl"
    consumes = frozenset({"boxes"})
    config_cls = GraphIRLConfig
    model_cls = GraphIRLModel
    presets = {
        "paper": PAPER,
        "short": Preset("short", {"num_frames": 30}, (
            "30 frames per video per TCC step instead of the paper's 90, for smoke checks on short X-MAGICAL "
            "demos (TCC's cost grows with the square of it); not a setting to report results with")),
    }

    def check_demos(self, demos: DemoSet, config: GraphIRLConfig | None = None) -> None:
        super().check_demos(demos, config)
        counts = sorted({t.boxes.shape[1] for t in demos})
        if len(counts) > 1:
            raise ShapeError(f"graphirl needs the same objects in every demo, but these demos have {counts} objects; "
                             "fit on demos of one task")

    def _fit(self, demos: DemoSet, config: GraphIRLConfig, rng: np.random.Generator, log: LogFn) -> GraphIRLModel:
        videos = [np.asarray(t.boxes, dtype=np.float32) for t in demos]  # each (L, N, 4)
        num_objects = videos[0].shape[1]
        model = GraphIRLModel(config, meta={"num_objects": num_objects,
                                            "feature_dim": feature_dim(num_objects, config.centroid_distances)})
        dev = fit_device()
        model.to(dev).net.train()
        sampler = make_sampler(config.frame_sampler, config.num_frames)
        optimizer = torch.optim.Adam(model.net.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay)
        tcc_options = dict(loss_type=config.loss, similarity=config.similarity, temperature=config.temperature,
                           normalize_embeddings=config.normalize_embeddings)

        for step in range(1, config.iterations + 1):
            # 1. A batch of videos (distinct when there are enough) and sorted frames of each (§2.3).
            picks, idxs = sample_videos([len(v) for v in videos], config.batch_size, sampler, rng)
            clips = [videos[v][i] for v, i in zip(picks, idxs)]  # each (T, N, 4)
            # 2. One augmentation per video, the same on all its frames (§1.1).
            if config.augment:
                clips = [augment_boxes(c, rng) for c in clips]
            # 3. Encode: boxes → node features (distances after augmentation) → φ.
            x = box_features(torch.from_numpy(np.stack(clips)).to(dev), config.centroid_distances)  # (B, T, N, F)
            embs = model.encode(x)  # (B, T, E)
            # 4. TCC over all ordered pairs of the batch (§2.2), one Adam step.
            loss = tcc_loss(embs, torch.from_numpy(np.stack(idxs)).to(dev),
                            torch.tensor([len(videos[v]) for v in picks], device=dev), **tcc_options)
            adam_step(optimizer, loss, step, log, config.log_every)

        # 5. Goal embedding and distance scale from the training demos, every frame (§1.4);
        #    unaugmented unless goal_augment (deviation 2 in the module docstring).
        model.net.eval()
        model.set_goal(demos, transform=(lambda b: augment_boxes(b, rng)) if config.goal_augment else None)
        return model
