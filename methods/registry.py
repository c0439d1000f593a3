"""Learners by name: the built-ins, plus outside packages through the ``irlbench.methods`` entry points.

An outside package declares, in its pyproject.toml::

    [project.entry-points."irlbench.methods"]
    my_method = "my_package.my_method:MyLearner"

Entry points are read once, at the first lookup. A package installed into an already running
process (a notebook, a test) becomes visible after ``rescan_plugins()``; ``registered(name, value)``
registers a learner for the duration of a ``with`` block (e.g. to run the conformance kit on a
method before it has its registry line). See ``methods/README.md``.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator
from contextlib import contextmanager
from importlib.metadata import entry_points
from pathlib import Path

from irlbench.methods.base import RewardLearner, RewardModel, read_model_json
from irlbench.tasks.errors import CorruptFileError
from irlbench.tasks.registry import Registry

ENTRY_POINT_GROUP = "irlbench.methods"

registry: Registry[type[RewardLearner]] = Registry("method")
registry.register("env_reward", "irlbench.methods.env_reward:EnvRewardLearner")
registry.register("graphirl", "irlbench.methods.graphirl:GraphIRLLearner")
registry.register("lifs", "irlbench.methods.lifs:LIFSLearner")
registry.register("tcn", "irlbench.methods.tcn:TCNLearner")
registry.register("xirl", "irlbench.methods.xirl:XIRLLearner")

BUILTINS = tuple(registry.names())
"""The methods that ship with irlbench (``env_reward``, ``graphirl``, ``lifs``, ``tcn``, ``xirl``)."""

_plugins_loaded = False
_plugin_names: set[str] = set()


def _load_plugins() -> None:
    global _plugins_loaded
    if _plugins_loaded:
        return
    _plugins_loaded = True
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name not in registry:
            registry.register(ep.name, ep.value)
            _plugin_names.add(ep.name)


def rescan_plugins() -> list[str]:
    """Read the ``irlbench.methods`` entry points again; returns the plugin names now registered.

    For a package installed (or put on ``sys.path``) after the first lookup in this process.
    Plugins whose entry point has disappeared are dropped; built-ins are never touched.
    """
    global _plugins_loaded
    importlib.invalidate_caches()
    current = {ep.name for ep in entry_points(group=ENTRY_POINT_GROUP)}
    for name in sorted(_plugin_names - current):  # only plugin names are dropped, never built-ins
        registry.remove(name)
        _plugin_names.discard(name)
    _plugins_loaded = False
    _load_plugins()
    return sorted(_plugin_names)


@contextmanager
def registered(name: str, value: type[RewardLearner] | str) -> Iterator[None]:
    """Register a learner under ``name`` inside a ``with`` block, then restore the registry as it was."""
    _load_plugins()
    with registry.override(name, value):
        yield


def names() -> list[str]:
    _load_plugins()
    return registry.names()


def get_learner(name: str) -> RewardLearner:
    """A learner instance by name; an unknown name lists the known ones."""
    _load_plugins()
    return registry.get(name)()


def load_model(folder: Path, method: str | None = None) -> RewardModel:
    """Load a saved reward model; its method is read from its ``model.json``.

    With ``method``, a checkpoint saved by another method is refused (a folder published under the wrong
    name must not report one method's numbers as another's).
    """
    folder = Path(folder)
    doc = read_model_json(folder)
    if method is not None and doc["method"] != method:
        raise CorruptFileError(f"checkpoint {folder} holds a {doc['method']!r} model, not {method!r}; "
                               f"give a folder saved by {method!r}, or fit {method!r} again")
    learner = get_learner(doc["method"])
    config = learner.make_config(doc.get("config", {}))
    return learner.model_cls(config, doc.get("meta", {})).load_tensors_from(folder)
