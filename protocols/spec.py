"""RunSpec and RunResult: one cell of a protocol's grid, and what running it produced."""

from __future__ import annotations

import dataclasses
import json
import os
import platform
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from irlbench.tasks.demos import DemoSelection, content_hash
from irlbench.tasks.errors import CorruptFileError

if TYPE_CHECKING:
    from irlbench.methods.fitting import FitSpec

__all__ = ["DemoSelection", "FitSpec", "RLConfig", "RunResult", "RunSpec", "content_hash", "versions"]

RUN_CODE_VERSION = 1
"""Bump when a change to RL, evaluation or execution changes what a RunSpec produces."""


@dataclass(frozen=True)
class RLConfig:
    """SAC (stable-baselines3) and evaluation budgets. Profiles scale these; methods never see them."""

    total_steps: int
    eval_every: int
    eval_episodes: int
    learning_starts: int = 1000
    n_envs: int = 1
    batch_size: int = 256
    learning_rate: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    train_freq: int = 1
    gradient_steps: int = 1
    buffer_size: int = 1_000_000
    net_arch: tuple[int, ...] = (256, 256)
    eval_seed_offset: int = 42
    """Evaluation env seed = run seed + this (the reference's convention)."""
    adam_fused: bool = False
    """Adam's fused CPU kernel for SAC's actor and critic: the same update rule in one kernel per step,
    about 20% faster on a 256x256 MLP and 30% on 128x128; rounding differs, so a run differs from an
    unfused one."""


RL_FIELDS_ADDED = {"adam_fused": False}
"""RLConfig fields added after runs were first stored, with the value runs had before them: left out of
a run's hash at that value, so stored runs keep their ids."""


@dataclass(frozen=True)
class RunSpec:
    """One run: learn (or load) a reward on ``demos`` and train SAC with it on ``task``.

    ``profile`` is a label only: the run id hashes what the run *does*, so two profiles with
    the same budgets share their results.
    """

    protocol: str
    task: str
    method: str
    seed: int
    rl: RLConfig
    demos: DemoSelection | None = None
    method_config: tuple[tuple[str, Any], ...] = ()
    fit_seed: int = 0
    method_code: int = 1
    """The method's ``RewardLearner.code_version``: a new version of a method is a new run (and a new fit)."""
    profile: str = field(default="", compare=False)
    preset: str = field(default="", compare=False)
    """The method preset ``method_config`` was resolved from: a label, like ``profile``."""

    def content(self) -> dict:
        d = asdict(self)
        d.pop("profile")
        d.pop("preset")
        if d["method_code"] == 1:  # as before versions existed: stored runs keep their ids
            del d["method_code"]
        for key, before in RL_FIELDS_ADDED.items():
            if d["rl"][key] == before:
                del d["rl"][key]
        d["code"] = RUN_CODE_VERSION
        return d

    @property
    def run_id(self) -> str:
        return content_hash(self.content())

    @property
    def work_id(self) -> str:
        """Hash of what the run computes, without the protocol's name.

        Two runs with the same ``work_id`` are the same computation (same task, reward, demos, RL budget and
        seed), so a result of one protocol stands for the other's: the runner reuses it instead of training again.
        A run that learns nothing (no demos) does not depend on its fit seed.
        """
        d = self.content()
        d.pop("protocol")
        if self.demos is None:
            d["fit_seed"] = 0
        return content_hash(d)

    @property
    def fit(self) -> FitSpec:
        """The reward fit this run uses, shared by runs that differ only in RL."""
        from irlbench.methods.fitting import FitSpec  # here: reading records must not import torch

        return FitSpec(method=self.method, config=self.method_config, demos=self.demos, fit_seed=self.fit_seed,
                       code_version=self.method_code, preset=self.preset)

    def label(self) -> str:
        return f"{self.method} on {self.task} seed {self.seed}"

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, d: dict) -> RunSpec:
        d = dict(d)
        rl = d.pop("rl")
        rl["net_arch"] = tuple(rl["net_arch"])
        demos = d.pop("demos")
        if demos is not None:
            demos = DemoSelection.from_json(demos)
        mc = tuple((k, v) for k, v in d.pop("method_config"))
        return cls(rl=RLConfig(**rl), demos=demos, method_config=mc, **d)


def versions() -> dict[str, str]:
    """Versions of the code that produced a result (for comparing runs across releases)."""
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version(), "run_code": str(RUN_CODE_VERSION)}
    for pkg in ("irlbench", "torch", "stable-baselines3", "gymnasium", "mujoco", "numpy", "ray"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = "absent"
    return out


@dataclass
class RunResult:
    """The evaluation curve and final numbers of one run, with versions and timings.

    ``curve`` rows: ``{"step", "success", "score", "env_return", "learned_return"}``, each the
    mean over the evaluation episodes at that env step. ``final`` is the last row.
    """

    run_id: str
    spec: dict
    curve: list[dict]
    timings: dict[str, float]
    versions: dict[str, str]
    reward_model: dict = field(default_factory=dict)
    host: str = field(default_factory=platform.node)
    reused_from: dict = field(default_factory=dict)
    """Where a reused result was computed (``protocol``, ``profile``, ``run_id``); empty when computed here."""

    @property
    def final(self) -> dict:
        return self.curve[-1] if self.curve else {}

    def to_json(self) -> dict:
        return {**dataclasses.asdict(self), "final": self.final}

    def save(self, path: Path) -> None:
        """Atomic: write a temporary file in the same folder, then rename it into place."""
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(self.to_json(), indent=1, default=str))
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: Path) -> RunResult:
        try:
            d = json.loads(Path(path).read_text())
            if not isinstance(d, dict):
                raise TypeError(f"it holds a JSON {type(d).__name__}, not a run record")
            d.pop("final", None)
            return cls(**d)
        except (OSError, ValueError, TypeError) as e:  # ValueError: JSON and Unicode decoding errors
            raise CorruptFileError(f"result file {path} is unreadable ({e}); delete it and rerun the protocol "
                                   "(finished runs are skipped)") from e
