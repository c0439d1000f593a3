"""Learners by name: the built-ins, plus outside packages through the ``irlbench.methods`` entry points.

An outside package declares, in its pyproject.toml::

    [project.entry-points."irlbench.methods"]
    my_method = "my_package.my_method:MyLearner"

Entry points are read once, at the first lookup. A package installed into an already running
process (a notebook, a test) becomes visible after ``rescan_plugins()``; ``registered(name, value)``
registers a learner for the duration of a ``with`` block (e.g. to run the conformance kit on a
method before it has its registry line). See ``methods/README.md``.

A plugin is imported when it is first looked up (``get_learner``), never when the names are listed: a
plugin that fails to import is a ``PluginError`` naming it, its entry point and the import error, and every
other method keeps working. A plugin that takes a built-in's name is ignored with a ``PluginWarning``
(the built-in wins), as is a second plugin of a name already taken by another one (the first wins).
"""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path

from irlbench.methods.base import RewardLearner, RewardModel, read_model_json
from irlbench.tasks.errors import CorruptFileError, IrlbenchError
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
_plugin_entry_points: dict[str, EntryPoint] = {}


class PluginError(IrlbenchError):
    """An ``irlbench.methods`` entry point that cannot be loaded (its package fails to import, or it names
    something that is not a RewardLearner)."""


class PluginWarning(UserWarning):
    """An ``irlbench.methods`` entry point that is ignored: its name is a built-in's or another plugin's."""


def _source(ep: EntryPoint) -> str:
    dist = getattr(ep, "dist", None)
    return f"package {dist.name} {dist.version}" if dist is not None else "an installed package"


def _load_plugins() -> None:
    global _plugins_loaded
    if _plugins_loaded:
        return
    _plugins_loaded = True
    seen: dict[str, EntryPoint] = {}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name in BUILTINS:
            warnings.warn(f"ignoring the irlbench.methods entry point {ep.name} = {ep.value!r} ({_source(ep)}): "
                          f"{ep.name!r} is a built-in method, and the built-in wins; rename the entry point (and "
                          "the learner's name and its model's method) in that package's pyproject.toml",
                          PluginWarning, stacklevel=3)
            continue
        if ep.name in seen and seen[ep.name].value != ep.value:
            warnings.warn(f"ignoring the irlbench.methods entry point {ep.name} = {ep.value!r} ({_source(ep)}): "
                          f"{ep.name!r} is already the plugin {seen[ep.name].value!r} "
                          f"({_source(seen[ep.name])}), which wins; rename one of them, or uninstall one",
                          PluginWarning, stacklevel=3)
            continue
        seen[ep.name] = ep
        if ep.name not in registry:
            registry.register(ep.name, ep.value)
            _plugin_names.add(ep.name)
            _plugin_entry_points[ep.name] = ep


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
        _plugin_entry_points.pop(name, None)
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
    """Every registered method: the built-ins and the plugins, imported or not (nothing is imported here)."""
    _load_plugins()
    return registry.names()


def plugin_names() -> list[str]:
    """The methods that come from ``irlbench.methods`` entry points."""
    _load_plugins()
    return sorted(_plugin_names)


def get_learner(name: str) -> RewardLearner:
    """A learner instance by name; an unknown name lists the known ones.

    Raises:
        UnknownNameError: no method of that name.
        PluginError: the name is a plugin whose package fails to import or whose entry point is not a
            RewardLearner; the message names the plugin, its entry point and the error.
    """
    _load_plugins()
    if name not in _plugin_names:
        return registry.get(name)()
    value = registry.entry(name)
    ep = _plugin_entry_points.get(name)
    shown = ep.value if ep is not None else value
    where = f"method plugin {name!r} (entry point {name} = {shown!r}" + (f", {_source(ep)})" if ep else ")")
    try:
        cls = registry.get(name)
    except Exception as e:  # noqa: BLE001 - whatever the plugin's import raises, name the plugin
        raise PluginError(f"{where} cannot be imported: {type(e).__name__}: {e}; fix or reinstall that package, "
                          "or uninstall it (the other methods are unaffected)") from e
    if not (isinstance(cls, type) and issubclass(cls, RewardLearner)):
        registry.register(name, value, replace=True)  # left unimported: the next lookup reports it again
        raise PluginError(f"{where} gives {cls!r}, which is not a RewardLearner subclass; point the entry point "
                          "at the learner class")
    try:
        return cls()
    except Exception as e:  # noqa: BLE001 - e.g. an abstract method left unimplemented
        raise PluginError(f"{where}: {cls.__name__}() fails: {type(e).__name__}: {e}") from e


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
