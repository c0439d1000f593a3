"""TEMPLATE: a minimal, working reward-learning method to copy when adding your own.

Copy this file to ``methods/<your_method>.py`` (or into your own package), rename the three
classes and ``name``/``method``, replace the training in ``_fit``, and register it (see
``methods/README.md``). This file is deliberately **not registered**: it is a starting point,
not a benchmark method. ``tests/methods/test_conformance.py`` runs the conformance kit on it, so
it keeps working as the contract evolves.

What it does (small enough to read in a minute, real enough to learn a usable reward):
**progress regression**. An MLP reads the task state s_t of each demo frame and is trained to
predict the frame's progress t / (T − 1) ∈ [0, 1] with a mean-squared error. The reward is
predicted progress − 1: about −1 at a demo's start and 0 at its end, the same scale as the
distance-to-goal rewards of GraphIRL and XIRL. (Reference: none; it is a teaching example. A real
adapter cites its paper and arXiv id here, the spec sections it implements, and its deviations.)

The contract in four lines (``methods/base.py`` has the details):

* a frozen ``Config`` dataclass: the paper's values as defaults, a one-line docstring per field;
* a ``RewardModel`` with ``method``, ``rewards(batch) -> (B,)``, ``embed(batch) -> (B, E)``, and
  ``tensors()`` / ``load_tensors()`` for everything learned (saved without pickle);
* a ``RewardLearner`` with ``name``, ``consumes``, ``config_cls``, ``model_cls`` and ``_fit``;
* one registry line: ``registry.register("<name>", "irlbench.methods.<file>:<Learner>")``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from irlbench.methods.base import LogFn, ObsBatch, RewardLearner, RewardModel, check_config_types
from irlbench.tasks.demos import DemoSet
from irlbench.tasks.errors import ConfigError, ShapeError

# --- 1. The config: every hyperparameter, with the paper's value as its default -------------------


@dataclass(frozen=True)
class TemplateConfig:
    """Progress-regression hyperparameters (a teaching example: no paper to take defaults from)."""

    hidden_size: int = 64
    """Width of the MLP's two hidden layers."""
    learning_rate: float = 1e-3
    """Adam learning rate."""
    iterations: int = 500
    """Optimizer steps."""
    batch_size: int = 256
    """Demo frames per step."""
    log_every: int = 100
    """Report ``fit/loss`` through the log callback every this many steps."""

    def __post_init__(self) -> None:
        # Validate here, so a bad protocol file fails when it is loaded, not an hour into a run:
        # types first (make_config checks them too; this covers TemplateConfig(...) built directly), then ranges.
        check_config_types(self, "template")
        for name in ("hidden_size", "batch_size", "log_every"):
            if getattr(self, name) < 1:
                raise ConfigError(f"template {name} must be >= 1, got {getattr(self, name)}")
        if self.iterations < 0 or not self.learning_rate > 0:
            raise ConfigError("template iterations must be >= 0 and learning_rate > 0, got "
                              f"{self.iterations} and {self.learning_rate}")


# --- 2. The model: scores a batch, embeds it, and lists what it learned ---------------------------


class TemplateModel(RewardModel):
    """Reward = MLP(standardised state) − 1, the predicted progress minus one.

    Reads ``batch.states`` (B, S) float32. ``meta["state_dim"]`` (written by ``fit``) lets ``load``
    rebuild the network before the saved tensors are put into it.
    """

    method = "template"  # must equal the learner's name: load() uses it to refuse other checkpoints

    def __init__(self, config: TemplateConfig, meta: dict | None = None):
        super().__init__(config, meta)
        # Build everything from config + meta alone: RewardModel.load calls this constructor.
        dim = int(self.meta.get("state_dim", 1))
        self.body = nn.Sequential(nn.Linear(dim, config.hidden_size), nn.ReLU(),
                                  nn.Linear(config.hidden_size, config.hidden_size), nn.ReLU())
        self.head = nn.Linear(config.hidden_size, 1)
        self.mean = torch.zeros(dim)
        self.std = torch.ones(dim)

    def _features(self, batch: ObsBatch) -> torch.Tensor:
        # require() raises a ShapeError naming the method when the batch lacks the input.
        states = np.asarray(batch.require("states", self.method), dtype=np.float32)
        if states.ndim != 2 or states.shape[1] != len(self.mean):
            raise ShapeError(f"template expects states (B, {len(self.mean)}), got {states.shape}; "
                             "score observations of the task the model was fitted on")
        return self.body((torch.from_numpy(states) - self.mean) / self.std)

    def embed(self, batch: ObsBatch) -> np.ndarray:
        """The MLP's last hidden layer, (B, hidden_size) float32."""
        with torch.no_grad():  # inference: no graph, and each row is scored independently of the others
            return self._features(batch).numpy().astype(np.float32)

    def rewards(self, batch: ObsBatch) -> np.ndarray:
        """Predicted progress − 1, (B,) float32: about −1 at a demo's start, 0 at its end."""
        with torch.no_grad():
            r = (self.head(self._features(batch))[:, 0] - 1.0).numpy().astype(np.float32)
        assert r.shape == (len(batch),), r.shape
        return r

    def tensors(self) -> dict[str, torch.Tensor]:
        """Everything learned, flat: what ``save`` writes to weights.pt (no pickle)."""
        out = {f"body.{k}": v.clone() for k, v in self.body.state_dict().items()}
        out.update({f"head.{k}": v.clone() for k, v in self.head.state_dict().items()})
        return {**out, "mean": self.mean.clone(), "std": self.std.clone()}

    def load_tensors(self, tensors: dict[str, torch.Tensor]) -> None:
        """Inverse of :meth:`tensors`; a missing or mis-shaped entry raises (load reports it as corrupt)."""
        self.body.load_state_dict({k[5:]: v for k, v in tensors.items() if k.startswith("body.")}, strict=True)
        self.head.load_state_dict({k[5:]: v for k, v in tensors.items() if k.startswith("head.")}, strict=True)
        self.mean, self.std = tensors["mean"], tensors["std"]


# --- 3. The learner: declares its inputs and fits a model ----------------------------------------


class TemplateLearner(RewardLearner):
    """Fits a TemplateModel: regress each demo frame's progress t / (T − 1) from its state."""

    name = "template"
    consumes = frozenset({"states"})  # any of "frames", "boxes", "states": protocols check the task provides them
    config_cls = TemplateConfig
    model_cls = TemplateModel

    def _fit(self, demos: DemoSet, config: TemplateConfig, rng: np.random.Generator, log: LogFn) -> TemplateModel:
        # RewardLearner.fit has already checked the demos and seeded torch; draw all other randomness from rng.
        states = np.concatenate([t.states for t in demos]).astype(np.float32)  # (N, S)
        progress = np.concatenate([np.linspace(0.0, 1.0, len(t)) for t in demos]).astype(np.float32)  # (N,)
        model = TemplateModel(config, meta={"state_dim": int(states.shape[1])})
        x = torch.from_numpy(states)
        model.mean, model.std = x.mean(0), x.std(0).clamp_min(1e-6)
        y = torch.from_numpy(progress)
        params = [*model.body.parameters(), *model.head.parameters()]
        optimizer = torch.optim.Adam(params, lr=config.learning_rate)

        for step in range(1, config.iterations + 1):
            # 1. A random batch of demo frames.
            idx = torch.from_numpy(rng.integers(0, len(x), size=config.batch_size))
            # 2. Predict their progress; mean-squared error; one Adam step.
            pred = model.head(model.body((x[idx] - model.mean) / model.std))[:, 0]
            loss = ((pred - y[idx]) ** 2).mean()
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            if step % config.log_every == 0:
                log(step, {"fit/loss": loss.item()})  # metrics go through log(), never print()
        return model
