"""A broken plugin is reported by name while every other method keeps working; a plugin that takes a
built-in's name is ignored with a warning that says the built-in wins (issue 18).

The plugins are a ``.dist-info`` folder with an ``entry_points.txt``, put on ``sys.path``: what pip
leaves behind for an installed package, without building one.
"""

from __future__ import annotations

import re
import sys
import warnings

import pytest

from irlbench.cli import main
from irlbench.methods.graphirl import GraphIRLLearner
from irlbench.methods.registry import PluginError, PluginWarning, get_learner, names, rescan_plugins

ENTRY_POINTS = """\
[irlbench.methods]
broken = irlbench_no_such_module:Learner
notalearner = json:dumps
graphirl = irlbench_no_such_module:Impostor
"""


@pytest.fixture
def bad_plugins(tmp_path):
    dist = tmp_path / "irlbench_bad_plugins-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: irlbench-bad-plugins\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(ENTRY_POINTS)
    sys.path.insert(0, str(tmp_path))
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            rescan_plugins()
        yield caught
    finally:
        sys.path.remove(str(tmp_path))
        rescan_plugins()
    assert "broken" not in names()


def test_a_plugin_that_fails_to_import_is_an_error_naming_it(bad_plugins):
    assert {"broken", "notalearner"} <= set(names())  # listed without importing anything
    with pytest.raises(PluginError, match=re.escape("method plugin 'broken' (entry point broken = "
                                                    "'irlbench_no_such_module:Learner', package "
                                                    "irlbench-bad-plugins 0.1) cannot be imported: "
                                                    "ModuleNotFoundError")):
        get_learner("broken")
    with pytest.raises(PluginError, match="cannot be imported"):  # again, not a half-registered name
        get_learner("broken")
    with pytest.raises(PluginError, match="'notalearner'.*is not a RewardLearner subclass"):
        get_learner("notalearner")
    with pytest.raises(PluginError, match="is not a RewardLearner subclass"):
        get_learner("notalearner")
    assert isinstance(get_learner("xirl"), type(get_learner("xirl")))  # the rest keep working


def test_a_plugin_with_a_builtins_name_is_ignored_with_a_warning(bad_plugins):
    clash = [w for w in bad_plugins if issubclass(w.category, PluginWarning)]
    assert len(clash) == 1, [str(w.message) for w in bad_plugins]
    message = str(clash[0].message)
    assert "graphirl = 'irlbench_no_such_module:Impostor'" in message and "the built-in wins" in message
    assert "rename the entry point" in message
    assert type(get_learner("graphirl")) is GraphIRLLearner


def test_list_methods_lists_the_rest_and_reports_the_broken_plugin(bad_plugins, capsys):
    code = main(["list", "methods"])
    out, err = capsys.readouterr()
    assert [line.split()[0] for line in out.splitlines()] == ["env_reward", "graphirl", "lifs", "tcn", "xirl"]
    assert "irlbench: error: method plugin 'broken'" in err and "ModuleNotFoundError" in err
    assert "irlbench: error: method plugin 'notalearner'" in err and "Traceback" not in err
    assert code == 1  # scripts notice the broken install


def test_a_protocol_without_the_broken_plugin_is_unaffected(bad_plugins, tmp_path):
    from irlbench.protocols.protocol import load_protocol
    from tests.toy_task import toy_protocol

    path = tmp_path / "ok.toml"
    path.write_text(toy_protocol("ok", ["env_reward", "graphirl"]))
    assert [r.method for r in load_protocol(path).expand("smoke")] == ["env_reward", "graphirl"]
    path.write_text(toy_protocol("bad", ["broken"]))
    with pytest.raises(PluginError, match="method plugin 'broken'"):
        load_protocol(path).expand("smoke")
