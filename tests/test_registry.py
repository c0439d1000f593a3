"""The registry's public API (tasks and methods both use it): register, remove, scoped override, lazy entries."""

from __future__ import annotations

import pytest

from irlbench.methods.registry import get_learner, names, registered
from irlbench.tasks.errors import ConfigError, UnknownNameError
from irlbench.tasks.registry import Registry


def test_register_get_remove_and_lazy_entries():
    reg: Registry[object] = Registry("widget")
    reg.register("path", "os.path:join")
    assert reg.entry("path") == "os.path:join"  # not imported until asked for
    import os.path

    assert reg.get("path") is os.path.join and reg.entry("path") is os.path.join
    with pytest.raises(ConfigError, match="widget 'path' is already registered; pass replace=True"):
        reg.register("path", "os:getcwd")
    reg.register("path", "os:getcwd", replace=True)
    assert reg.get("path") is os.getcwd
    reg.remove("path")
    assert "path" not in reg and reg.names() == []
    with pytest.raises(UnknownNameError, match="unknown widget 'path'"):
        reg.remove("path")


def test_override_restores_what_was_there():
    reg: Registry[int] = Registry("number")
    reg.register("one", 1)
    with reg.override("one", 11), reg.override("two", 2):
        assert reg.get("one") == 11 and reg.get("two") == 2
    assert reg.get("one") == 1 and "two" not in reg
    with pytest.raises(RuntimeError), reg.override("one", 111):
        raise RuntimeError("restored even when the block fails")
    assert reg.get("one") == 1


def test_methods_registered_block_is_scoped():
    assert "scoped_env" not in names()
    with registered("scoped_env", "irlbench.methods.env_reward:EnvRewardLearner"):
        assert "scoped_env" in names() and get_learner("scoped_env").name == "env_reward"
    assert "scoped_env" not in names()
    with pytest.raises(UnknownNameError, match="unknown method 'scoped_env'"):
        get_learner("scoped_env")
