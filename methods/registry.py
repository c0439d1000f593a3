"""Learners by name: the built-ins, plus outside packages through the ``irlbench.methods`` entry points.

An outside package declares, in its pyproject.toml::

    [project.entry-points."irlbench.methods"]
    my_method = "my_package.my_method:MyLearner"
"""

from __future__ import annotations

from importlib.metadata import entry_points
from pathlib import Path

from methods.base import RewardLearner, RewardModel
from tasks.registry import Registry

ENTRY_POINT_GROUP = "irlbench.methods"

registry: Registry[type[RewardLearner]] = Registry("method")
registry.register("env_reward", "methods.env_reward:EnvRewardLearner")
registry.register("graphirl", "methods.graphirl:GraphIRLLearner")

_plugins_loaded = False


def _load_plugins() -> None:
    global _plugins_loaded
    if _plugins_loaded:
        return
    _plugins_loaded = True
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name not in registry:
            registry.register(ep.name, ep.value)


def names() -> list[str]:
    _load_plugins()
    return registry.names()


def get_learner(name: str) -> RewardLearner:
    """A learner instance by name; an unknown name lists the known ones."""
    _load_plugins()
    return registry.get(name)()


def load_model(folder: Path) -> RewardModel:
    """Load any saved reward model; the method is read from its ``model.json``."""
    return RewardModel.load(folder)
