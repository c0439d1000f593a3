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

__all__ = ["BACKENDS", "SAC_SETTINGS", "DemoSelection", "FitSpec", "RLConfig", "RunResult", "RunSpec", "content_hash",
           "rl_config", "versions"]

RUN_CODE_VERSION = 1
"""Bump when a change to RL, evaluation or execution changes what a RunSpec produces."""

SBX_NUMERICS = 2
"""Recorded in each run's ``versions`` (``sbx_numerics``): how the ``sbx`` backend's arithmetic is laid out. 2:
JAX's CPU pools of one thread, so a seeded run is the same whatever the cores its process sees. Records without
it (1) ran with pools sized by those cores (2 on this machine): the same algorithm, rounding that differs with
the core count, so their seeded runs are not reproduced bit for bit by version 2. Not part of run ids."""


BACKENDS = ("sbx", "sb3")
"""SAC implementations with one API: ``sbx`` (stable-baselines3's JAX SAC, jitted; package ``sbx-rl``) and
``sb3`` (stable-baselines3's torch SAC). Same hyperparameters, evaluation and run records."""


@dataclass(frozen=True)
class RLConfig:
    """SAC and evaluation. Profiles scale the budgets; methods never see any of it.

    The defaults are the xArm reference: GraphIRL's own SAC, ``sacv2`` (G:``src/arguments.py`` and
    ``src/algorithms/sacv2.py`` at commit 407f8f0; ``src/train.py`` for the update schedule), with a state
    policy as ours is: ``--lr 1e-3`` (one rate for actor and critic), ``--batch_size 128``, ``--tau 0.01``
    (every update), ``--update_freq 2`` (one update of critic, actor and temperature every 2 env steps),
    ``--init_temperature 0.1`` with ``--alpha_lr 1e-4`` and ``--alpha_beta 0.5`` (Adam's beta1 of the
    temperature), ``--buffer_size 500k``, ``--discount 0.99``, ``--init_steps 1000`` uniform-random steps then
    ``init_steps // update_freq`` = 500 updates at once (``train.py``), and ``--hidden_dim_state 128`` (the
    width of its state MLP) as both hidden layers. ``SAC_SETTINGS`` holds them with the other families'.
    """

    total_steps: int
    eval_every: int
    eval_episodes: int
    learning_starts: int = 1000
    """Uniform-random env steps before learning (sacv2 ``--init_steps 1000``)."""
    n_envs: int = 1
    batch_size: int = 128
    learning_rate: float = 1e-3
    """Actor and critic (sacv2 ``--lr``)."""
    gamma: float = 0.99
    tau: float = 0.01
    train_freq: int = 2
    """Env steps per round of ``gradient_steps`` updates (sacv2 ``--update_freq 2``)."""
    gradient_steps: int = 1
    buffer_size: int = 500_000
    net_arch: tuple[int, ...] = (128, 128)
    eval_seed_offset: int = 42
    """Evaluation env seed = run seed + this (the reference's convention)."""
    adam_fused: bool = False
    """Adam's fused CPU kernel for SAC's actor and critic (``sb3`` only: torch's): the same update rule in one
    kernel per step, about 20% faster on a 256x256 MLP and 30% on 128x128; rounding differs, so a run differs
    from an unfused one."""
    backend: str = "sbx"
    """``BACKENDS``: which SAC implementation trains (``reports/engines/sac-backends.md`` measured the choice)."""
    ent_coef_init: float = 0.1
    """SAC's temperature alpha at the start; learned towards the entropy target -|A| (sacv2
    ``--init_temperature 0.1``; stable-baselines3's ``auto`` starts at 1.0)."""
    ent_lr: float = 1e-4
    """Learning rate of the temperature (sacv2 ``--alpha_lr``); 0 means the actor's (stable-baselines3's)."""
    ent_beta1: float = 0.5
    """Adam's beta1 for the temperature (sacv2 ``--alpha_beta``; 0.9 elsewhere)."""
    initial_updates: int = 500
    """Updates made at once when learning starts, before one every ``train_freq`` steps (sacv2 ``train.py``:
    ``init_steps // update_freq``); 0 for none."""
    settings: str = "sacv2"
    """Which ``SAC_SETTINGS`` entry the values came from: a label for reports (not hashed), as a run's
    profile is; a protocol's ``rl`` table may set any field over it."""

    def __post_init__(self) -> None:
        from irlbench.tasks.errors import ConfigError, UnknownNameError

        if self.backend not in BACKENDS:
            raise UnknownNameError("RL backend (rl.backend)", self.backend, BACKENDS)
        if self.adam_fused and self.backend != "sb3":
            raise ConfigError(f"rl.adam_fused is torch's fused Adam: it needs rl.backend = 'sb3', not "
                              f"{self.backend!r} (its optax Adam has no such kernel); leave adam_fused out")


RL_FIELDS_ADDED: dict[str, Any] = {"adam_fused": False, "backend": "sb3", "ent_coef_init": 1.0, "ent_lr": 0.0,
                                   "ent_beta1": 0.9, "initial_updates": 0}
"""RLConfig fields added after runs were first stored, with the value runs had before them: a stored record
without the field reads as that value, and the field is left out of a run's hash at that value, so stored
runs keep their ids (they ran stable-baselines3's torch SAC with its own temperature defaults)."""

RL_LABELS = ("settings",)
"""RLConfig fields that label a config without changing what it computes: not part of a run's hash."""

SAC_SETTINGS: dict[str, dict[str, Any]] = {
    "sacv2": {},  # the RLConfig defaults: GraphIRL's xArm SAC (see RLConfig's docstring)
    "xirl": {
        # XIRL's state SAC for X-MAGICAL (X:``base_configs/rl.py``, ``configs/rl_default.py``,
        # ``sac/agent.py``): 2 x 1024 hidden, batch 1024, lr 1e-4 for actor, critic and temperature (Adam
        # betas 0.9, 0.999), tau 0.005, alpha 0.1 at the start, 1M buffer, 5000 random steps then one update
        # per env step. Its critic target moves every 2 steps and its actor every step; one tau per update
        # here (a named deviation). GraphIRL runs the same stack for the state Pusher (RLV's 500k steps).
        "net_arch": (1024, 1024), "batch_size": 1024, "learning_rate": 1e-4, "ent_lr": 1e-4, "ent_beta1": 0.9,
        "tau": 0.005, "ent_coef_init": 0.1, "buffer_size": 1_000_000, "learning_starts": 5000,
        "train_freq": 1, "gradient_steps": 1, "initial_updates": 0,
    },
    "sb3-defaults": {
        # What every run used before this engine: stable-baselines3's SAC defaults (256 x 256, batch 256, lr
        # 3e-4, tau 0.005, an update every step, alpha from 1.0 at the actor's rate), on torch.
        "backend": "sb3", **{k: v for k, v in RL_FIELDS_ADDED.items() if k != "adam_fused"},
        "net_arch": (256, 256), "batch_size": 256, "learning_rate": 3e-4, "tau": 0.005, "train_freq": 1,
        "buffer_size": 1_000_000,
    },
}
"""Named SAC settings a protocol's ``rl`` table starts from (``settings = "xirl"``); ``sacv2`` by default."""


def rl_config(settings: str = "sacv2", **fields: Any) -> RLConfig:
    """An RLConfig from the named ``SAC_SETTINGS`` entry, with ``fields`` over it."""
    if settings not in SAC_SETTINGS:
        from irlbench.tasks.errors import UnknownNameError

        raise UnknownNameError("SAC settings", settings, SAC_SETTINGS)
    return RLConfig(**{**SAC_SETTINGS[settings], **fields, "settings": settings})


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
        if self.demos is not None:
            d["demos"] = self.demos.content()
        if d["method_code"] == 1:  # as before versions existed: stored runs keep their ids
            del d["method_code"]
        for key, before in RL_FIELDS_ADDED.items():
            if d["rl"][key] == before:
                del d["rl"][key]
        for key in RL_LABELS:
            del d["rl"][key]
        d["code"] = RUN_CODE_VERSION
        from irlbench.tasks import task_code

        if task_code(self.task) != 1:  # the env's family changed what runs on it: another run (version 1: as before)
            d["task_code"] = task_code(self.task)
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
        return f"{self.method} on {self.task} seed {self.seed} ({self.rl.backend})"

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, d: dict) -> RunSpec:
        d = dict(d)
        rl = {**RL_FIELDS_ADDED, "settings": "", **d.pop("rl")}  # a record from before a field: its old value
        rl["net_arch"] = tuple(rl["net_arch"])
        demos = d.pop("demos")
        if demos is not None:
            demos = DemoSelection.from_json(demos)
        mc = tuple((k, v) for k, v in d.pop("method_config"))
        return cls(rl=RLConfig(**rl), demos=demos, method_config=mc, **d)


def versions() -> dict[str, str]:
    """Versions of the code that produced a result (for comparing runs across releases)."""
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version(), "run_code": str(RUN_CODE_VERSION), "sbx_numerics": str(SBX_NUMERICS)}
    for pkg in ("irlbench", "torch", "stable-baselines3", "sbx-rl", "jax", "gymnasium", "mujoco", "pymunk", "numpy",
                "ray"):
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
    worker: dict = field(default_factory=dict)
    """Where it ran: ``device`` (cpu or cuda) and, on Ray, ``node`` (the Ray node id), ``pid`` and ``gpus`` (the
    GPU ids Ray gave it); empty in records written before it existed."""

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
