"""One reward fit as a first-class thing: :class:`FitSpec` and :func:`fit_or_load`.

A FitSpec names everything that fixes a fitted reward model: the method, its resolved config (the
preset's values with the protocol's and profile's overrides applied), the demos, the fit seed and
the method's own code version (``RewardLearner.code_version``). Its ``key`` is the hash of those, so
an edited method that bumps its version never reuses a stale model. The runner, the CLI's ``fit``
and the reward checks all go through :func:`fit_or_load`, which keeps one model per key under
``cache/models/<method>-<key>/``::

    model.json, weights.pt     the model (RewardModel.save; no pickle)
    fit.json                   the fit's loss curve, seconds, demo key and versions
"""

from __future__ import annotations

import json
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from irlbench.methods.base import RewardModel
from irlbench.tasks.demos import DemoSelection, content_hash


@dataclass(frozen=True)
class FitSpec:
    """One reward fit: ``method`` with ``config`` on ``demos`` (None: a method that learns nothing).

    ``preset`` is a label (the name of the method preset the config came from, printed by reports): the
    key hashes the resolved ``config``, so a preset renamed with the same values keeps its models.
    """

    method: str
    config: tuple[tuple[str, Any], ...] = ()
    demos: DemoSelection | None = None
    fit_seed: int = 0
    code_version: int = 1
    """The method's ``RewardLearner.code_version`` when the spec was made."""
    preset: str = field(default="", compare=False)

    @property
    def key(self) -> str:
        """Hash of what fixes the model. Version 1 of a method hashes as keys did before versions existed,
        so models and records made then keep their keys."""
        d: dict[str, Any] = {"method": self.method, "config": [list(kv) for kv in self.config],
                             "demos": self.demos.content() if self.demos else None, "fit_seed": self.fit_seed}
        if self.code_version != 1:
            d["method_code"] = self.code_version
        return content_hash(d)

    def label(self) -> str:
        demos = "no demos"
        if self.demos:
            boxes = f" ({self.demos.boxes} boxes)" if self.demos.boxes != "oracle" else ""
            demos = f"{self.demos.n} {self.demos.demonstrator} demos{boxes}"
        return f"fit {self.method}{f' ({self.preset})' if self.preset else ''} on {demos}, seed {self.fit_seed}"

    def to_json(self) -> dict:
        return {**asdict(self), "config": [list(kv) for kv in self.config], "key": self.key}

    @classmethod
    def from_json(cls, d: dict) -> FitSpec:
        d = {k: v for k, v in d.items() if k != "key"}
        demos = DemoSelection.from_json(d.pop("demos")) if d.get("demos") else None
        d.pop("demos", None)
        return cls(demos=demos, config=tuple((k, v) for k, v in d.pop("config")), **d)


def _versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for pkg in ("irlbench", "torch", "numpy"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = "absent"
    return out


def model_folder(fit: FitSpec, cache: Path) -> Path:
    """Where ``fit``'s model lives in a results cache (``cache/models/<method>-<key>``)."""
    return Path(cache) / "models" / f"{fit.method}-{fit.key}"


def is_fitted(fit: FitSpec, cache: Path) -> bool:
    return (model_folder(fit, cache) / "model.json").exists()


def fit_or_load(fit: FitSpec, cache: Path, *, speed: Callable[[], float] | None = None,
                device: str = "cpu") -> RewardModel:
    """``fit``'s model: loaded from ``cache``, or fitted once and saved there atomically.

    Args:
        fit: what to fit.
        cache: a results cache folder (``<out>/cache``): demos under ``demos/``, models under ``models/``.
        speed: measures the machine's reference speed (``irlbench.protocols.speed.reference_speed``), recorded in the
            model's meta as ``fit_speed_ref`` so reports can scale its time; None records none.
        device: where a fit trains (``RewardLearner.fit``); the model is loaded, and returned, on the CPU.
    """
    from irlbench.methods.registry import get_learner, load_model

    folder = model_folder(fit, cache)
    if (folder / "model.json").exists():
        return load_model(folder, method=fit.method)
    learner = get_learner(fit.method)
    config = learner.make_config(dict(fit.config))
    t0 = time.perf_counter()
    curve: list[dict] = []
    if fit.demos is None:  # a method that learns nothing (env_reward)
        model = learner.model_cls(config, {})
        demo_key = None
    else:
        demos = fit.demos.load(Path(cache) / "demos")
        model = learner.fit(demos, config, seed=fit.fit_seed, log=lambda step, v: curve.append({"step": step, **v}),
                            device=device)
        if device != "cpu":
            model.meta["fit_device"] = device
        demo_key = demos.key
    fit_s = time.perf_counter() - t0
    model.meta["fit_seconds"] = fit_s
    if fit.demos is not None and speed is not None:  # an empty "fit" has no time to scale
        model.meta["fit_speed_ref"] = speed()
    if fit.preset:
        model.meta["preset"] = fit.preset
    tmp = folder.with_name(f"{folder.name}.tmp{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    model.save(tmp)
    (tmp / "fit.json").write_text(json.dumps({"fit": fit.to_json(), "curve": curve, "fit_s": fit_s,
                                              "demo_key": demo_key, "versions": _versions()}, indent=1, default=str))
    try:
        os.replace(tmp, folder)
    except OSError:  # another worker finished the same model first: identical by construction
        shutil.rmtree(tmp, ignore_errors=True)
    return model
